#pragma once
// The camera rig's calibration: what the E2E branch's compile-time tables (projected pillar
// anchors, the projection filter's camera) and its image inputs (native sizes) depend on. A model
// file stores a default rig (`diffvla_pp.cameras.*`); a scene's own calibration replaces it when
// the plan is compiled.
#include <cstdint>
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

// Refuses a rig that would make the projections degenerate (docs/SCENE_FORMAT.md "Plausible
// values"): per camera a name of [A-Za-z0-9_], unique; width, height in 1..32768; K upper
// triangular with fx, fy in [1, 1e6] px, |skew| <= 1e6, the principal point within
// [-width, 2 width] x [-height, 2 height] and the last row exactly 0 0 1; R_c2e a proper rotation
// (R^T R = I within 1e-3 per entry, det within 1e-2 of +1); |t_c2e| <= 100 m; every value finite.
// Throws dvr::Error "<source>: camera <name>: <field> ..." naming the first offending value.
void validate_calibration(const Calibration& cal, const std::string& source);

// The rig stored in the model file (`diffvla_pp.cameras.*`); throws dvr::Error naming a missing or
// inconsistent key, or the validate_calibration problem.
Calibration calibration_from_model(const ModelFile& model);

}  // namespace dvr
