#include "runtime/scene.h"

#include <algorithm>
#include <fstream>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "runtime/json_value.h"
#include "runtime/session.h"

namespace dvr {

namespace {

std::string read_text(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(path + ": cannot open");
  std::ostringstream ss;
  ss << f.rdbuf();
  if (f.bad()) throw Error(path + ": read error");
  return ss.str();
}

bool file_exists(const std::string& path) {
  std::ifstream f(path);
  return static_cast<bool>(f);
}

// The first of <base>.png, <base>.jpg, <base>.jpeg that exists, or "".
std::string find_image(const std::string& base) {
  for (const char* ext : {".png", ".jpg", ".jpeg"}) {
    if (file_exists(base + ext)) return base + ext;
  }
  return "";
}

SceneImage read_image(const std::string& path, bool mask) {
  cv::Mat m = cv::imread(path, mask ? cv::IMREAD_UNCHANGED : cv::IMREAD_COLOR);
  if (m.empty()) throw Error(path + ": cannot decode the image (PNG or JPEG expected)");
  if (m.depth() != CV_8U) throw Error(path + ": only 8-bit images are supported");
  SceneImage img;
  img.path = path;
  img.width = m.cols;
  img.height = m.rows;
  if (mask) {
    std::vector<cv::Mat> planes;
    cv::split(m, planes);
    cv::Mat first = planes[0];
    if (m.channels() >= 3) first = planes[2];  // OpenCV stores BGR(A): the red plane is channel 0 in RGB
    img.channels = 1;
    img.pixels.resize(static_cast<size_t>(img.width * img.height));
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x)
        img.pixels[static_cast<size_t>(y * m.cols + x)] = first.at<uint8_t>(y, x) > 127 ? 1 : 0;
  } else {
    cv::Mat rgb;
    cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
    img.channels = 3;
    img.pixels.assign(rgb.data, rgb.data + rgb.total() * 3);
  }
  return img;
}

}  // namespace

SceneImage read_scene_image(const std::string& path, SceneImageKind kind, int64_t width,
                            int64_t height) {
  SceneImage img = read_image(path, kind == SceneImageKind::mask);
  if (kind == SceneImageKind::camera && (img.width != width || img.height != height))
    throw Error(path + ": image is " + std::to_string(img.width) + " x " + std::to_string(img.height) +
                ", the calibration says " + std::to_string(width) + " x " + std::to_string(height));
  return img;
}

Calibration parse_calibration(const std::string& text, const std::string& source) {
  const JsonValue doc = JsonValue::parse(text, source);
  Calibration cal;
  for (const JsonValue& c : doc.at("cameras", source).array(source + ": cameras")) {
    CameraCalibration cc;
    cc.name = c.at("name", source + ": a camera").str(source + ": camera name");
    const std::string what = source + ": camera " + cc.name;
    if (cal.find(cc.name)) throw Error(what + " appears twice");
    const double w = c.at("width", what).number(what + " width");
    const double h = c.at("height", what).number(what + " height");
    if (w < 1 || h < 1 || w > 32768 || h > 32768 || w != static_cast<int64_t>(w) || h != static_cast<int64_t>(h))
      throw Error(what + " has an invalid image size");
    cc.width = static_cast<int64_t>(w);
    cc.height = static_cast<int64_t>(h);
    const std::vector<JsonValue>& K = c.at("intrinsics", what).array(what + " intrinsics");
    const std::vector<JsonValue>& R = c.at("rotation_c2e", what).array(what + " rotation_c2e");
    if (K.size() != 3 || R.size() != 3) throw Error(what + ": intrinsics and rotation_c2e must be 3 x 3");
    for (int r = 0; r < 3; ++r) {
      const std::vector<double> kr = K[static_cast<size_t>(r)].numbers(3, what + " intrinsics row");
      const std::vector<double> rr = R[static_cast<size_t>(r)].numbers(3, what + " rotation_c2e row");
      for (int j = 0; j < 3; ++j) {
        cc.K[r * 3 + j] = static_cast<float>(kr[static_cast<size_t>(j)]);
        cc.R_c2e[r * 3 + j] = static_cast<float>(rr[static_cast<size_t>(j)]);
      }
    }
    const std::vector<double> t = c.at("translation_c2e", what).numbers(3, what + " translation_c2e");
    for (int j = 0; j < 3; ++j) cc.t_c2e[j] = static_cast<float>(t[static_cast<size_t>(j)]);
    cal.cameras.push_back(cc);
  }
  if (cal.cameras.empty()) throw Error(source + ": no cameras");
  return cal;
}

std::array<float, 32> parse_ego_status(const std::string& text, const std::string& source,
                                       std::string* command) {
  const JsonValue doc = JsonValue::parse(text, source);
  std::vector<const JsonValue*> frames = {&doc.at("current", source)};
  const std::vector<JsonValue>& history = doc.at("history", source).array(source + ": history");
  if (history.size() != 3)
    throw Error(source + ": history must have exactly 3 frames, not " + std::to_string(history.size()));
  for (const JsonValue& h : history) frames.push_back(&h);
  std::array<float, 32> ego{};
  for (size_t f = 0; f < 4; ++f) {
    const std::string what = source + (f == 0 ? ": current" : ": history[" + std::to_string(f - 1) + "]");
    const std::string& cmd = frames[f]->at("command", what).str(what + " command");
    int ci = -1;
    for (int i = 0; i < kNavigationCommands; ++i)
      if (cmd == kNavigationCommandNames[i]) ci = i;
    if (ci < 0) throw Error(what + ": unknown command '" + cmd + "' (left, straight, right or unknown)");
    if (f == 0 && command) *command = cmd;
    const std::vector<double> v = frames[f]->at("velocity", what).numbers(2, what + " velocity");
    const std::vector<double> a = frames[f]->at("acceleration", what).numbers(2, what + " acceleration");
    float* o = ego.data() + f * 8;
    o[ci] = 1.0f;
    o[4] = static_cast<float>(v[0]);
    o[5] = static_cast<float>(v[1]);
    o[6] = static_cast<float>(a[0]);
    o[7] = static_cast<float>(a[1]);
  }
  return ego;
}

Scene load_scene(const std::string& dir, const std::vector<std::string>& cameras) {
  Scene s;
  s.dir = dir;
  s.calibration = parse_calibration(read_text(dir + "/calibration.json"), dir + "/calibration.json");
  s.ego_status = parse_ego_status(read_text(dir + "/ego.json"), dir + "/ego.json", &s.command);
  for (const std::string& cam : cameras) {
    const CameraCalibration* cc = s.calibration.find(cam);
    if (!cc) throw Error(dir + "/calibration.json: no camera '" + cam + "' (the model uses it)");
    const std::string path = find_image(dir + "/cameras/" + cam);
    if (path.empty()) throw Error(dir + "/cameras: no image for camera '" + cam + "' (" + cam + ".png or .jpg)");
    s.images[cam] = read_scene_image(path, SceneImageKind::camera, cc->width, cc->height);
    const std::string mask = dir + "/drivable/" + cam + ".png";
    if (file_exists(mask)) s.drivable_masks[cam] = read_scene_image(mask, SceneImageKind::mask);
  }
  return s;
}

std::vector<std::string> model_cameras(const ModelFile& model, bool e2e, bool vla) {
  std::vector<std::string> cams;
  auto add = [&](const std::string& c) {
    if (std::find(cams.begin(), cams.end(), c) == cams.end()) cams.push_back(c);
  };
  const bool diffvla = model.get_string("diffvla_pp.graph") == "diffvla_pp";
  if (diffvla && e2e && model_has_branch(model, "e2e")) {
    for (const std::string& c : model.get_string_array("diffvla_pp.e2e.cameras")) add(c);
    add(model.get_string("diffvla_pp.e2e.drivable.camera"));
  }
  if (diffvla && vla && model_has_branch(model, "vla"))
    for (const std::string& c : model.get_string_array("diffvla_pp.vla.cameras")) add(c);
  return cams;
}

void bind_scene(Session& session, const Scene& scene) {
  for (const std::string& name : session.input_names()) {
    TensorRef in = session.input(name);
    if (name == "ego_status") {
      if (in.nbytes() != sizeof(float) * scene.ego_status.size())
        throw Error("the plan's ego_status has " + std::to_string(in.numel()) + " values, a scene gives 32");
      std::copy(scene.ego_status.begin(), scene.ego_status.end(), in.f32());
    } else if (name.rfind("image.", 0) == 0) {
      const std::string cam = name.substr(6);
      auto it = scene.images.find(cam);
      if (it == scene.images.end()) throw Error("scene " + scene.dir + " has no image for camera " + cam);
      if (it->second.pixels.size() != in.nbytes())
        throw Error(it->second.path + ": " + std::to_string(it->second.pixels.size()) +
                    " bytes, the plan's input " + name + " takes " + std::to_string(in.nbytes()));
      std::copy(it->second.pixels.begin(), it->second.pixels.end(), static_cast<uint8_t*>(in.data));
    } else if (name == "drivable_mask") {
      const std::string cam = session.model().get_string("diffvla_pp.e2e.drivable.camera");
      auto it = scene.drivable_masks.find(cam);
      if (it == scene.drivable_masks.end())
        throw Error("the plan takes a drivable mask but scene " + scene.dir + " has no drivable/" + cam + ".png");
      const SceneImage& m = it->second;
      if (m.pixels.size() != in.nbytes())
        throw Error(m.path + ": mask size differs from the plan's drivable_mask input");
      std::copy(m.pixels.begin(), m.pixels.end(), static_cast<uint8_t*>(in.data));
    } else if (name == "vla.trajectory" || name == "vla.available") {
      continue;  // the asynchronous planner binds these (runtime/planner.h)
    } else {
      throw Error("the plan has an input '" + name + "' that a scene does not provide");
    }
  }
}

}  // namespace dvr
