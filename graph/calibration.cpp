#include "graph/calibration.h"

#include <cmath>
#include <cstdio>

#include "kernels/core/error.h"

namespace dvr {

namespace {

// Limits of docs/SCENE_FORMAT.md "Plausible values". They are far outside any real rig and only
// keep out values that make the projection filter and the pillar anchors degenerate (zero or
// negative focal lengths, reflections, infinities) without any error downstream.
constexpr int64_t kMaxImageSide = 32768;
constexpr double kMinFocalPx = 1.0, kMaxFocalPx = 1e6, kMaxSkewPx = 1e6;
constexpr double kRotationTolerance = 1e-3;  // per entry of R^T R - I: float32 rotations pass
constexpr double kDeterminantTolerance = 1e-2;
constexpr double kMaxTranslationM = 100.0;

std::string num(double v) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

bool valid_name(const std::string& n) {
  if (n.empty() || n.size() > 64) return false;
  for (const char c : n)
    if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_'))
      return false;
  return true;
}

void validate_camera(const CameraCalibration& c, const std::string& source) {
  const std::string what = source + ": camera " + c.name + ": ";
  auto fail = [&](const std::string& msg) { throw Error(what + msg); };
  if (c.width < 1 || c.width > kMaxImageSide || c.height < 1 || c.height > kMaxImageSide)
    fail("image size " + std::to_string(c.width) + " x " + std::to_string(c.height) + " is outside 1..32768");
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(c.K[i]))
      fail("intrinsics[" + std::to_string(i / 3) + "][" + std::to_string(i % 3) + "] = " + num(c.K[i]) +
           " is not finite as float32");
    if (!std::isfinite(c.R_c2e[i]))
      fail("rotation_c2e[" + std::to_string(i / 3) + "][" + std::to_string(i % 3) + "] = " + num(c.R_c2e[i]) +
           " is not finite as float32");
  }
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(c.t_c2e[i]))
      fail("translation_c2e[" + std::to_string(i) + "] = " + num(c.t_c2e[i]) + " is not finite as float32");

  const double fx = c.K[0], skew = c.K[1], cx = c.K[2], fy = c.K[4], cy = c.K[5];
  if (!(fx >= kMinFocalPx && fx <= kMaxFocalPx))
    fail("intrinsics[0][0] (fx) = " + num(fx) + " is outside [1, 1e6] px");
  if (!(fy >= kMinFocalPx && fy <= kMaxFocalPx))
    fail("intrinsics[1][1] (fy) = " + num(fy) + " is outside [1, 1e6] px");
  if (!(std::fabs(skew) <= kMaxSkewPx)) fail("intrinsics[0][1] (skew) = " + num(skew) + " is outside [-1e6, 1e6] px");
  const double w = static_cast<double>(c.width), h = static_cast<double>(c.height);
  if (!(cx >= -w && cx <= 2 * w))
    fail("intrinsics[0][2] (cx) = " + num(cx) + " is outside [-width, 2 width] = [" + num(-w) + ", " + num(2 * w) + "]");
  if (!(cy >= -h && cy <= 2 * h))
    fail("intrinsics[1][2] (cy) = " + num(cy) + " is outside [-height, 2 height] = [" + num(-h) + ", " + num(2 * h) + "]");
  if (c.K[3] != 0.0f) fail("intrinsics[1][0] = " + num(c.K[3]) + " is not 0 (K is upper triangular)");
  if (c.K[6] != 0.0f || c.K[7] != 0.0f || c.K[8] != 1.0f)
    fail("intrinsics last row is " + num(c.K[6]) + " " + num(c.K[7]) + " " + num(c.K[8]) + ", not exactly 0 0 1");

  // R^T R = I: the columns (the camera axes in the ego frame) are orthonormal.
  const float* R = c.R_c2e;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double d = 0;
      for (int k = 0; k < 3; ++k) d += static_cast<double>(R[k * 3 + i]) * R[k * 3 + j];
      const double want = i == j ? 1.0 : 0.0;
      if (!(std::fabs(d - want) <= kRotationTolerance))
        fail("rotation_c2e is not a rotation: (R^T R)[" + std::to_string(i) + "][" + std::to_string(j) +
             "] = " + num(d) + ", not " + num(want) + " within 1e-3");
    }
  const double det = static_cast<double>(R[0]) * (static_cast<double>(R[4]) * R[8] - static_cast<double>(R[5]) * R[7]) -
                     static_cast<double>(R[1]) * (static_cast<double>(R[3]) * R[8] - static_cast<double>(R[5]) * R[6]) +
                     static_cast<double>(R[2]) * (static_cast<double>(R[3]) * R[7] - static_cast<double>(R[4]) * R[6]);
  if (!(std::fabs(det - 1.0) <= kDeterminantTolerance))
    fail("rotation_c2e has determinant " + num(det) + ", not +1 (a reflection is not a camera pose)");

  const double t2 = static_cast<double>(c.t_c2e[0]) * c.t_c2e[0] + static_cast<double>(c.t_c2e[1]) * c.t_c2e[1] +
                    static_cast<double>(c.t_c2e[2]) * c.t_c2e[2];
  if (!(std::sqrt(t2) <= kMaxTranslationM))
    fail("translation_c2e (" + num(c.t_c2e[0]) + ", " + num(c.t_c2e[1]) + ", " + num(c.t_c2e[2]) + ") is " +
         num(std::sqrt(t2)) + " m from the ego origin, more than 100 m");
}

}  // namespace

void validate_calibration(const Calibration& cal, const std::string& source) {
  if (cal.cameras.empty()) throw Error(source + ": no cameras");
  for (size_t i = 0; i < cal.cameras.size(); ++i) {
    const CameraCalibration& c = cal.cameras[i];
    // Names end up in file paths (cameras/<CAM>.png): no separators, dots or spaces.
    if (!valid_name(c.name))
      throw Error(source + ": camera name '" + c.name + "' is not 1 to 64 characters of A-Z, a-z, 0-9, _");
    for (size_t j = 0; j < i; ++j)
      if (cal.cameras[j].name == c.name) throw Error(source + ": camera " + c.name + " appears twice");
    validate_camera(c, source);
  }
}

}  // namespace dvr
