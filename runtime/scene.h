#pragma once
// Scene folders (docs/SCENE_FORMAT.md): camera images, calibration, ego status and optional
// drivable-area masks, loaded and validated before a plan is compiled against them.
#include <array>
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

// Reads one image file of a scene: a camera image (decoded to RGB; it must be exactly width x
// height) or a drivable mask (any size; width and height are ignored). The file and its header are
// validated before any pixel is decoded. Throws dvr::Error naming the file and the problem.
SceneImage read_scene_image(const std::string& path, SceneImageKind kind, int64_t width = 0,
                            int64_t height = 0);

// Reads calibration.json, ego.json and, for each camera in `cameras`, its image (PNG preferred
// over JPEG) and optional drivable mask. Throws dvr::Error naming the file and the problem (missing
// camera, wrong image size, malformed JSON, ...).
Scene load_scene(const std::string& dir, const std::vector<std::string>& cameras);

// The ego_status vector of docs/SCENE_FORMAT.md for a parsed ego.json text (exposed for tests).
std::array<float, 32> parse_ego_status(const std::string& json_text, const std::string& source,
                                       std::string* command = nullptr);
Calibration parse_calibration(const std::string& json_text, const std::string& source);

// Copies the scene into the session's inputs: image.<CAM>, ego_status and, when the plan takes
// one, drivable_mask (the asynchronous cycle plan's vla.trajectory and vla.available are the
// planner's and left alone). Throws when the scene lacks something the plan needs.
void bind_scene(Session& session, const Scene& scene);

}  // namespace dvr
