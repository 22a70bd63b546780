#pragma once
// What the golden tests (runtime against the PyTorch reference) share: reading the scene's PNGs
// into the plan's image inputs and comparing tensors, printing how close each one came.
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "runtime/session.h"

namespace dvr::test {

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
