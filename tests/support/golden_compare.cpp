#include "tests/support/golden_compare.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "kernels/core/error.h"

namespace dvr::test {

cv::Mat read_rgb(const std::string& path) {
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw Error("cannot read " + path);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

void copy_rgb(const cv::Mat& rgb, TensorRef input, const std::string& name) {
  ASSERT_EQ(static_cast<int64_t>(rgb.rows), input.desc->shape[0]) << name;
  ASSERT_EQ(static_cast<int64_t>(rgb.cols), input.desc->shape[1]) << name;
  for (int y = 0; y < rgb.rows; ++y)
    std::memcpy(static_cast<uint8_t*>(input.data) + static_cast<size_t>(y) * rgb.cols * 3,
                rgb.ptr(y), static_cast<size_t>(rgb.cols) * 3);
}

bool golden_paths(const std::string& prefix, const char* default_scene, GoldenPaths* p) {
  const char* m = std::getenv(("DVR_" + prefix + "_MODEL").c_str());
  const char* g = std::getenv(("DVR_" + prefix + "_GOLDEN_DIR").c_str());
  const char* s = std::getenv(("DVR_" + prefix + "_SCENE_DIR").c_str());
  if (!m || !g || (!s && !default_scene)) return false;
  p->model = m;
  p->golden = g;
  p->scene = s ? std::string(s) : p->golden + "/" + default_scene;
  return true;
}

bool bind_image_or_ego(const std::string& name, TensorRef input, const std::string& scene,
                       const ModelFile& golden) {
  if (name.rfind("image.", 0) == 0) {
    copy_rgb(read_rgb(scene + "/cameras/" + name.substr(6) + ".png"), input, name);
    return true;
  }
  if (name == "ego_status") {
    const TensorInfo& ego = golden.tensor("ego_status");
    EXPECT_EQ(ego.nbytes, input.nbytes()) << name;
    if (ego.nbytes == input.nbytes()) std::memcpy(input.data, ego.data, ego.nbytes);
    return true;
  }
  return false;
}

void expect_close(const std::string& name, const float* got, const float* want, int64_t n,
                  double atol, double rtol) {
  double worst = 0, worst_abs = 0, rms = 0;
  int64_t at = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double d = std::fabs(static_cast<double>(got[i]) - want[i]);
    const double excess = d / (atol + rtol * std::fabs(want[i]));
    rms += static_cast<double>(want[i]) * want[i];
    worst_abs = std::max(worst_abs, d);
    if (excess > worst || !(d == d)) {
      worst = d == d ? excess : 1e30;
      at = i;
    }
  }
  std::printf("  %-24s %8lld values, rms %.3g, max |error| %.3g (%.2f of the tolerance)\n",
              name.c_str(), static_cast<long long>(n),
              n ? std::sqrt(rms / static_cast<double>(n)) : 0.0, worst_abs, worst);
  EXPECT_LE(worst, 1.0) << name << "[" << at << "]: runtime " << got[at] << ", reference "
                        << want[at];
}

void expect_relative_rms(const std::string& name, const float* got, const float* want, int64_t n,
                         double limit) {
  double num = 0, den = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(got[i]) - want[i];
    num += d * d;
    den += static_cast<double>(want[i]) * want[i];
  }
  const double rel = std::sqrt(num / std::max(den, 1e-300));
  std::printf("  %-24s %8lld values, relative rms %.3g (limit %.3g)\n", name.c_str(),
              static_cast<long long>(n), rel, limit);
  EXPECT_LE(rel, limit) << name;
}

}  // namespace dvr::test
