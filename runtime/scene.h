#pragma once
// Scene folders (docs/SCENE_FORMAT.md): camera images, calibration, ego status and optional
// drivable-area masks, loaded and validated before a plan is compiled against them.
#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "graph/calibration.h"

namespace dvr {

class Session;

struct SceneImage {
  int64_t width = 0, height = 0, channels = 0;  // channels: 3 (RGB) for images, 1 for masks
  std::vector<uint8_t> pixels;                  // row-major, channels interleaved
  std::string path;
};

struct Scene {
  std::string dir;
  Calibration calibration;
  std::array<float, 32> ego_status{};  // docs/SCENE_FORMAT.md: t, t-1, t-2, t-3 x (cmd[4], v[2], a[2])
  std::string command;                 // the current frame's command
  std::map<std::string, SceneImage> images;          // camera name -> RGB image
  std::map<std::string, SceneImage> drivable_masks;  // camera name -> 0/1 mask
};

class ModelFile;

// The cameras a plan over `model` reads, for load_scene: with `e2e`, the E2E branch's views and its
// drivable-area camera; with `vla`, the VLA branch's views not already among them (branches the
// file lacks add nothing).
std::vector<std::string> model_cameras(const ModelFile& model, bool e2e = true, bool vla = true);

enum class SceneImageKind : uint8_t { camera, mask };

// Limits on what a scene folder brings in (docs/SCENE_FORMAT.md "Files" and "Images").
constexpr size_t kSceneJsonMaxBytes = size_t{1} << 20;    // calibration.json, ego.json: 1 MiB
constexpr size_t kSceneImageMaxBytes = size_t{64} << 20;  // an image or mask file: 64 MiB
constexpr int64_t kSceneImageMaxSide = 32768;             // width, height of any image
constexpr int64_t kSceneMaskMaxPixels = int64_t{1} << 25;  // a mask's width x height (33.5 Mpx)

// The whole content of a scene file: it must be a regular file (after following links; a dangling
// link or a loop is named as such) of at most `max_bytes`. Opened without blocking and checked
// again on the open descriptor, so a FIFO or device never blocks or streams. Throws dvr::Error
// naming the file and the problem.
std::string read_scene_file(const std::string& path, size_t max_bytes);

// Reads one image file of a scene: a camera image (.png, .jpg or .jpeg, decoded to RGB; it must be
// exactly width x height, both in 1..32768) or a drivable mask (.png of any size up to
// kSceneMaskMaxPixels; width and height are ignored; 0/1 from the first channel). The file rules
// of read_scene_file apply; the content must match the extension, and the whole PNG chunk
// structure (CRCs, IEND) or JPEG marker structure (baseline SOF, EOI) is checked, size included,
// before any pixel is decoded; the bytes are read once. Throws dvr::Error naming the file and the
// problem; meant to be safe on any bytes.
SceneImage read_scene_image(const std::string& path, SceneImageKind kind, int64_t width = 0,
                            int64_t height = 0);

// Reads calibration.json, ego.json and, for each camera in `cameras`, its image (PNG preferred
// over JPEG) and, with `read_masks`, its optional drivable mask (otherwise drivable/ is not looked
// at). Throws dvr::Error naming the file and the problem (missing camera, wrong image size,
// malformed JSON, implausible calibration or ego status, ...).
Scene load_scene(const std::string& dir, const std::vector<std::string>& cameras, bool read_masks = false);

// The ego_status vector of docs/SCENE_FORMAT.md for an ego.json text (exposed for tests): every
// value finite as float32 and within runtime/input_limits.h, else an error naming the JSON field.
// parse_calibration applies validate_calibration (graph/calibration.h).
std::array<float, 32> parse_ego_status(const std::string& json_text, const std::string& source,
                                       std::string* command = nullptr);
Calibration parse_calibration(const std::string& json_text, const std::string& source);

// Copies the scene into the session's inputs: image.<CAM>, ego_status and, when the plan takes
// one, drivable_mask (the asynchronous cycle plan's vla.trajectory and vla.available are the
// planner's and left alone). Throws when the scene lacks something the plan needs.
void bind_scene(Session& session, const Scene& scene);

}  // namespace dvr
