#pragma once
// The camera rig's calibration: what the E2E branch's compile-time tables (projected pillar
// anchors, the projection filter's camera) and its image inputs (native sizes) depend on. A model
// file stores a default rig (`diffvla_pp.cameras.*`); a scene's own calibration replaces it when
// the plan is compiled.
#include <string>
#include <vector>

namespace dvr {

class ModelFile;

struct CameraCalibration {
  std::string name;               // NAVSIM name, e.g. "CAM_F0"
  int64_t width = 0, height = 0;  // native image size, pixels
  float K[9] = {};                // intrinsics, row-major 3 x 3, pixels of the native image
  float R_c2e[9] = {};            // camera-to-ego rotation, row-major (columns: camera axes in ego)
  float t_c2e[3] = {};            // camera position in the ego frame, m
};

struct Calibration {
  std::vector<CameraCalibration> cameras;
  // nullptr when the rig has no camera of that name.
  const CameraCalibration* find(const std::string& name) const {
    for (const CameraCalibration& c : cameras)
      if (c.name == name) return &c;
    return nullptr;
  }
};

// The rig stored in the model file (`diffvla_pp.cameras.*`); throws dvr::Error naming a missing or
// inconsistent key.
Calibration calibration_from_model(const ModelFile& model);

}  // namespace dvr
