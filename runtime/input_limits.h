#pragma once
// What a planning cycle accepts as ego status (docs/SCENE_FORMAT.md "Plausible values"): one set
// of limits for the scene reader, which names the JSON field, and for the planner, which checks the
// bound input before every cycle and fails the cycle instead of planning from it.
//
// ego_status f32 [32]: for t, t-1, t-2, t-3: command one-hot (left, straight, right, unknown),
// vx, vy (m/s), ax, ay (m/s^2).
#include <cstddef>
#include <cmath>
#include <cstdio>
#include <string>

namespace dvr {

constexpr int kEgoStatusValues = 32;
constexpr int kEgoFrameValues = 8;
constexpr float kEgoMaxSpeedMps = 100.0f;    // |vx|, |vy|: 360 km/h
constexpr float kEgoMaxAccelMps2 = 50.0f;    // |ax|, |ay|: about 5 g

// Null when value `v` of a frame's field `field` (0 vx, 1 vy, 2 ax, 3 ay) is within the limits;
// otherwise why not, without the field and value (e.g. "is outside [-100, 100] m/s"), written into
// buf (n bytes) or a static text, so that the scene reader can name the JSON field and the number
// as written. No allocation.
inline const char* ego_field_problem(int field, float v, char* buf, size_t n) {
  const float limit = field < 2 ? kEgoMaxSpeedMps : kEgoMaxAccelMps2;
  if (!std::isfinite(v)) return "is not finite";
  if (!(std::fabs(v) <= limit)) {
    std::snprintf(buf, n, "is outside [-%g, %g] %s", static_cast<double>(limit), static_cast<double>(limit),
                  field < 2 ? "m/s" : "m/s^2");
    return buf;
  }
  return nullptr;
}

inline std::string check_ego_field(int field, float v) {
  char buf[96];
  const char* why = ego_field_problem(field, v, buf, sizeof buf);
  return why ? why : "";
}

// False when `ego` (kEgoStatusValues floats) is within the limits; otherwise true, with what is
// wrong, naming the frame and the field (e.g. "t-2 vx = inf is not finite"), written into buf (n
// bytes). No allocation: a cycle refused for its ego status still allocates nothing.
inline bool ego_status_problem(const float* ego, char* buf, size_t n) {
  static const char* kFrames[4] = {"t", "t-1", "t-2", "t-3"};
  static const char* kFields[4] = {"vx", "vy", "ax", "ay"};
  for (int f = 0; f < 4; ++f) {
    const float* o = ego + f * kEgoFrameValues;
    int ones = 0;
    for (int c = 0; c < 4; ++c) {
      if (o[c] == 1.0f) {
        ++ones;
      } else if (o[c] != 0.0f) {
        std::snprintf(buf, n, "%s command one-hot value %d is %g, not 0 or 1", kFrames[f], c,
                      static_cast<double>(o[c]));
        return true;
      }
    }
    if (ones != 1) {
      std::snprintf(buf, n, "%s command one-hot has %d ones, not exactly 1", kFrames[f], ones);
      return true;
    }
    for (int j = 0; j < 4; ++j) {
      const float v = o[4 + j];
      char field[96];
      if (const char* why = ego_field_problem(j, v, field, sizeof field)) {
        std::snprintf(buf, n, "%s %s = %g %s", kFrames[f], kFields[j], static_cast<double>(v), why);
        return true;
      }
    }
  }
  return false;
}

// Empty when `ego` is within the limits; otherwise ego_status_problem's text.
inline std::string check_ego_status(const float* ego) {
  char buf[160];
  return ego_status_problem(ego, buf, sizeof buf) ? std::string(buf) : std::string();
}

}  // namespace dvr
