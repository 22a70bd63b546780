#pragma once
// What the golden tests (runtime against the PyTorch reference) share: finding their files,
// reading the scene's PNGs into the plan's image inputs and comparing tensors, printing how close
// each one came.
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "runtime/session.h"
#include "weights/model_file.h"

namespace dvr::test {

struct GoldenPaths {
  std::string model, golden, scene;
};
// DVR_<prefix>_MODEL, DVR_<prefix>_GOLDEN_DIR and DVR_<prefix>_SCENE_DIR (ctest sets them); without
// the last, the golden folder's `default_scene` subfolder when one is given. False when a path is
// missing.
bool golden_paths(const std::string& prefix, const char* default_scene, GoldenPaths* p);

// The inputs every golden test binds the same way: image.<CAM> from <scene>/cameras/<CAM>.png, and
// ego_status from the golden's ego_status tensor (the reference's vector of the scene's ego.json,
// docs/SCENE_FORMAT.md).
// Returns false, binding nothing, for any other input.
bool bind_image_or_ego(const std::string& name, TensorRef input, const std::string& scene,
                       const ModelFile& golden);

// RGB u8 pixels of a PNG (throws dvr::Error when it cannot be read).
cv::Mat read_rgb(const std::string& path);
// Copies an RGB image of the input's [h, w, 3] shape into `input`; adds a test failure (and copies
// nothing) when the sizes differ.
void copy_rgb(const cv::Mat& rgb, TensorRef input, const std::string& name);

// Element-wise |got - want| <= atol + rtol |want| over n values, reporting the worst element.
void expect_close(const std::string& name, const float* got, const float* want, int64_t n,
                  double atol, double rtol);
// sqrt(sum (got - want)^2 / sum want^2) <= limit.
void expect_relative_rms(const std::string& name, const float* got, const float* want, int64_t n,
                         double limit);

}  // namespace dvr::test
