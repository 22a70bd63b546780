// libFuzzer target: what a scene folder feeds the runtime. The first byte picks the reader:
//   0  JsonValue::parse, then a walk over the document with every accessor
//   1  parse_calibration        2  parse_ego_status
//   3  a camera image (.png)    4  a camera image (.jpg)   (bytes 1 and 2: the expected width and
//   5  a drivable mask (.png)   6  a drivable mask (.jpg)   height; the rest: the file)
// The rest of the input is the text or the file. dvr::Error is the expected outcome of bad input.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "kernels/core/error.h"
#include "runtime/json_value.h"
#include "runtime/scene.h"

namespace {

template <class F>
void expect_error_or_value(F&& f) {
  try {
    f();
  } catch (const dvr::Error&) {
  }
}

volatile size_t g_sink = 0;

void walk(const dvr::JsonValue& v, int depth) {
  using T = dvr::JsonValue::Type;
  expect_error_or_value([&] { g_sink = g_sink + static_cast<size_t>(v.number("v") != 0); });
  expect_error_or_value([&] { g_sink = g_sink + v.str("v").size(); });
  expect_error_or_value([&] { g_sink = g_sink + v.numbers(3, "v").size(); });
  expect_error_or_value([&] { g_sink = g_sink + (v.find("name", "v") != nullptr); });
  expect_error_or_value([&] { g_sink = g_sink + static_cast<size_t>(v.at("cameras", "v").type()); });
  if (depth > 64) return;  // deep enough; the parser's own depth limit is what is under test
  if (v.is(T::array)) {
    for (const dvr::JsonValue& item : v.array("v")) walk(item, depth + 1);
  }
}

// The image goes through a real file: read_scene_image takes a path and looks at its name.
std::string temp_path(const char* ext) {
  static const std::string dir = [] {
    const char* t = std::getenv("TMPDIR");
    std::string d = std::string(t && *t ? t : "/tmp") + "/fuzz_scene.XXXXXX";
    if (mkdtemp(d.data()) == nullptr) std::abort();
    return d;
  }();
  return dir + "/image" + ext;
}

void write_file(const std::string& path, const uint8_t* data, size_t size) {
  FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) std::abort();
  if (size > 0 && std::fwrite(data, 1, size, f) != size) std::abort();
  if (std::fclose(f) != 0) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const int mode = data[0] % 7;
  if (mode <= 2) {
    const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
    try {
      if (mode == 0) {
        walk(dvr::JsonValue::parse(text, "fuzz.json"), 0);
      } else if (mode == 1) {
        const dvr::Calibration cal = dvr::parse_calibration(text, "calibration.json");
        g_sink = g_sink + cal.cameras.size();
      } else {
        std::string command;
        const std::array<float, 32> ego = dvr::parse_ego_status(text, "ego.json", &command);
        g_sink = g_sink + command.size() + static_cast<size_t>(ego[0] != 0);
      }
    } catch (const dvr::Error&) {
    }
    return 0;
  }
  if (size < 3) return 0;
  const bool png = mode == 3 || mode == 5;
  const dvr::SceneImageKind kind = mode <= 4 ? dvr::SceneImageKind::camera : dvr::SceneImageKind::mask;
  const std::string path = temp_path(png ? ".png" : ".jpg");
  write_file(path, data + 3, size - 3);
  try {
    const dvr::SceneImage img = dvr::read_scene_image(path, kind, data[1], data[2]);
    g_sink = g_sink + img.pixels.size() + static_cast<size_t>(img.width * img.height * img.channels);
  } catch (const dvr::Error&) {
  }
  return 0;
}
