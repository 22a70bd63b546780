#include "runtime/viz.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "kernels/core/error.h"

#if DVR_WITH_OPENCV

#include <cctype>
#include <cerrno>
#include <csetjmp>
#include <cstring>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "runtime/codec_errors.h"
#include "runtime/planning_result.h"
#include "runtime/scene.h"
#include "runtime/session.h"
#endif

namespace dvr {

#if DVR_WITH_OPENCV

namespace {

constexpr int kPanel = 512;

// Blue (low) -> green -> red (high).
cv::Scalar ramp(float t) {
  t = std::min(1.0f, std::max(0.0f, t));
  const double r = 255.0 * std::min(1.0f, 2.0f * t);
  const double b = 255.0 * std::min(1.0f, 2.0f * (1.0f - t));
  const double g = 255.0 * (1.0 - std::fabs(2.0 * t - 1.0));
  return cv::Scalar(b, g, r);  // OpenCV images are BGR
}

struct BevView {
  double extent_m;
  cv::Point map(float x, float y) const {
    const double s = kPanel / (2.0 * extent_m);
    return {static_cast<int>(std::lround(kPanel / 2.0 - y * s)), static_cast<int>(std::lround(kPanel / 2.0 - x * s))};
  }
};

// Projects an ego point into a camera; false when behind it.
bool project(const CameraCalibration& c, float x, float y, float z, double* u, double* v) {
  const double p[3] = {x - c.t_c2e[0], y - c.t_c2e[1], z - c.t_c2e[2]};
  double q[3];
  for (int i = 0; i < 3; ++i) q[i] = c.R_c2e[0 * 3 + i] * p[0] + c.R_c2e[1 * 3 + i] * p[1] + c.R_c2e[2 * 3 + i] * p[2];
  if (q[2] <= 1e-5) return false;
  *u = (c.K[0] * q[0] + c.K[1] * q[1] + c.K[2] * q[2]) / q[2];
  *v = (c.K[3] * q[0] + c.K[4] * q[1] + c.K[5] * q[2]) / q[2];
  return true;
}

void draw_bev(cv::Mat& img, const Session& s, const PlanningResult& r) {
  const ModelFile& m = s.model();
  BevView view{m.get_float("diffvla_pp.e2e.bev.extent_m")};
  img.setTo(cv::Scalar(24, 24, 24));
  for (int g = -32; g <= 32; g += 8) {
    const cv::Scalar c = g == 0 ? cv::Scalar(70, 70, 70) : cv::Scalar(44, 44, 44);
    cv::line(img, view.map(static_cast<float>(g), -32), view.map(static_cast<float>(g), 32), c, 1);
    cv::line(img, view.map(-32, static_cast<float>(g)), view.map(32, static_cast<float>(g)), c, 1);
  }
  const TensorRef pred = s.output("traj_pred");
  const TensorRef rank = s.output("rank_score");
  const uint8_t* keep = static_cast<const uint8_t*>(s.output("filter.keep").data);
  const int64_t V = pred.desc->shape[0], P = pred.desc->shape[1];
  const float* rs = rank.f32();
  const float lo = *std::min_element(rs, rs + V), hi = *std::max_element(rs, rs + V);
  std::vector<int64_t> order(static_cast<size_t>(V));
  for (int64_t i = 0; i < V; ++i) order[static_cast<size_t>(i)] = i;
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return rs[a] < rs[b]; });
  for (int64_t i : order) {  // best drawn last, on top
    std::vector<cv::Point> pts = {view.map(0, 0)};
    for (int64_t p = 0; p < P; ++p) pts.push_back(view.map(pred.f32()[(i * P + p) * 3], pred.f32()[(i * P + p) * 3 + 1]));
    const cv::Scalar c = keep[i] ? ramp(hi > lo ? (rs[i] - lo) / (hi - lo) : 1.0f) : cv::Scalar(90, 90, 90);
    cv::polylines(img, pts, false, c, 1, cv::LINE_AA);
  }
  for (const Candidate& c : r.topk) {
    std::vector<cv::Point> pts = {view.map(0, 0)};
    for (const auto& q : c.trajectory) pts.push_back(view.map(q[0], q[1]));
    cv::polylines(img, pts, false, ramp(hi > lo ? (c.rank_score - lo) / (hi - lo) : 1.0f), 2, cv::LINE_AA);
  }
  if (r.vla.available && !r.vla.trajectory.empty()) {  // the VLA trajectory the arbiter saw
    std::vector<cv::Point> vp = {view.map(0, 0)};
    for (const auto& q : r.vla.trajectory) vp.push_back(view.map(q[0], q[1]));
    cv::polylines(img, vp, false, cv::Scalar(255, 0, 255), 2, cv::LINE_AA);
  }
  std::vector<cv::Point> chosen = {view.map(0, 0)};
  for (const auto& q : r.trajectory) chosen.push_back(view.map(q[0], q[1]));
  cv::polylines(img, chosen, false, cv::Scalar(255, 255, 255), 3, cv::LINE_AA);
  for (const cv::Point& p : chosen) cv::circle(img, p, 3, cv::Scalar(255, 255, 255), cv::FILLED, cv::LINE_AA);
  // Ego footprint (about 4.9 m x 1.9 m, rear axle about 1 m ahead of the rear bumper).
  cv::rectangle(img, view.map(3.9f, 0.95f), view.map(-1.0f, -0.95f), cv::Scalar(255, 200, 0), 2);
  char text[160];
  std::snprintf(text, sizeof text, "BEV %g m | %lld cand., %d kept | chosen #%d (%s) %.4f%s",
                2 * view.extent_m, static_cast<long long>(V), r.kept, r.chosen_index, r.source.c_str(), r.chosen_score,
                r.vla.available ? " | VLA: magenta" : "");
  cv::putText(img, text, {8, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
}

void draw_camera(cv::Mat& panel, const Session& s, const Scene& scene, const PlanningResult& r) {
  const ModelFile& m = s.model();
  const std::string cam = m.get_string("diffvla_pp.e2e.drivable.camera");
  const CameraCalibration* cc = scene.calibration.find(cam);
  auto it = scene.images.find(cam);
  panel.setTo(cv::Scalar(0, 0, 0));
  if (!cc || it == scene.images.end()) return;
  const SceneImage& im = it->second;
  cv::Mat rgb(static_cast<int>(im.height), static_cast<int>(im.width), CV_8UC3, const_cast<uint8_t*>(im.pixels.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  const double scale = static_cast<double>(kPanel) / static_cast<double>(im.width);
  const int ph = std::min(kPanel, static_cast<int>(std::lround(im.height * scale)));
  cv::Mat shown;
  cv::resize(bgr, shown, cv::Size(kPanel, ph), 0, 0, cv::INTER_AREA);

  // Drivable mask: the network's (logit > 0) or the one the scene supplied.
  cv::Mat mask;
  bool have_mask = false;
  for (const std::string& name : s.output_names()) {
    if (name != "drivable_logits") continue;
    const TensorRef t = s.output(name);
    const std::vector<int64_t> hw = m.get_int_array("diffvla_pp.e2e.drivable.input_size");
    const int h = static_cast<int>(hw.at(0)), w = static_cast<int>(hw.at(1));
    if (static_cast<int64_t>(h) * w != t.numel()) continue;
    cv::Mat logits(h, w, CV_32F, const_cast<float*>(t.f32()));
    mask = logits > 0;
    have_mask = true;
  }
  if (!have_mask) {
    auto mi = scene.drivable_masks.find(cam);
    if (mi != scene.drivable_masks.end()) {
      cv::Mat m01(static_cast<int>(mi->second.height), static_cast<int>(mi->second.width), CV_8U,
                  const_cast<uint8_t*>(mi->second.pixels.data()));
      mask = m01 > 0;
      have_mask = true;
    }
  }
  if (have_mask) {
    cv::Mat big;
    cv::resize(mask, big, shown.size(), 0, 0, cv::INTER_NEAREST);
    cv::Mat tint(shown.size(), CV_8UC3, cv::Scalar(0, 200, 0));
    cv::Mat blended;
    cv::addWeighted(shown, 0.7, tint, 0.3, 0, blended);
    blended.copyTo(shown, big);
  }
  const float z = static_cast<float>(m.get_float("diffvla_pp.e2e.filter.ground_z_m", 0.0));
  auto draw_traj = [&](const std::vector<std::array<float, 3>>& traj, const cv::Scalar& c, int thick) {
    std::vector<cv::Point> pts;
    for (const auto& q : traj) {
      double u, v;
      if (!project(*cc, q[0], q[1], z, &u, &v)) continue;
      pts.emplace_back(static_cast<int>(std::lround(u * scale)), static_cast<int>(std::lround(v * scale)));
    }
    if (pts.size() > 1) cv::polylines(shown, pts, false, c, thick, cv::LINE_AA);
    for (const cv::Point& p : pts) cv::circle(shown, p, thick + 1, c, cv::FILLED, cv::LINE_AA);
  };
  for (const Candidate& c : r.topk) draw_traj(c.trajectory, cv::Scalar(0, 200, 255), 1);
  const bool vla = r.vla.available && !r.vla.trajectory.empty();
  if (vla) draw_traj(r.vla.trajectory, cv::Scalar(255, 0, 255), 2);
  draw_traj(r.trajectory, cv::Scalar(255, 255, 255), 2);
  shown.copyTo(panel(cv::Rect(0, 0, shown.cols, shown.rows)));
  cv::putText(panel, cam + ": drivable (green), top-k (orange), " + (vla ? "VLA (magenta), " : "") + "chosen (white)", {8, ph + 18},
              cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
}

// The picture file, written with libpng (.png) or libjpeg (.jpg, .jpeg; quality 95) from BGR rows;
// OpenCV only draws. A library error comes back through longjmp to the writer that started it
// (which holds no C++ object with a destructor) with its message in a CodecError
// (runtime/codec_errors.h).
using codec::CodecError;

bool write_png(std::FILE* f, const std::vector<uint8_t*>& rows, int w, int h, CodecError* error) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, error, codec::png_on_error, codec::png_on_warning);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_init_io(png, f);
  png_set_IHDR(png, info, static_cast<png_uint_32>(w), static_cast<png_uint_32>(h), 8, PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_set_bgr(png);
  png_write_image(png, const_cast<png_bytepp>(rows.data()));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

bool write_jpeg(std::FILE* f, const std::vector<uint8_t*>& rows, int w, int h, CodecError* error) {
  jpeg_compress_struct c;
  codec::JpegErrors jerr;
  c.err = codec::jpeg_errors(&jerr, error);
  if (setjmp(jerr.jump)) {
    jpeg_destroy_compress(&c);
    return false;
  }
  jpeg_create_compress(&c);
  jpeg_stdio_dest(&c, f);
  c.image_width = static_cast<JDIMENSION>(w);
  c.image_height = static_cast<JDIMENSION>(h);
  c.input_components = 3;
  c.in_color_space = JCS_EXT_BGR;
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, 95, TRUE);
  jpeg_start_compress(&c, TRUE);
  for (int y = 0; y < h; ++y) {
    JSAMPROW r[1] = {rows[static_cast<size_t>(y)]};
    jpeg_write_scanlines(&c, r, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  return true;
}

void write_picture(const std::string& path, cv::Mat& bgr) {
  std::string ext = path.substr(std::min(path.size(), path.rfind('.')));
  for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  const bool png = ext == ".png";
  if (!png && ext != ".jpg" && ext != ".jpeg") throw Error("cannot write " + path + ": not a .png, .jpg or .jpeg name");
  std::vector<uint8_t*> rows(static_cast<size_t>(bgr.rows));
  for (int y = 0; y < bgr.rows; ++y) rows[static_cast<size_t>(y)] = bgr.ptr<uint8_t>(y);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw Error("cannot write " + path + " (" + std::strerror(errno) + ")");
  CodecError error;
  const bool ok =
      png ? write_png(f, rows, bgr.cols, bgr.rows, &error) : write_jpeg(f, rows, bgr.cols, bgr.rows, &error);
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) {
    std::remove(path.c_str());
    throw Error("cannot write " + path + (error.message[0] ? std::string(" (") + error.message + ")" : std::string()));
  }
}

}  // namespace

void write_visualization(const std::string& path, const Session& s, const Scene& scene, const PlanningResult& r) {
  cv::Mat canvas(kPanel, 2 * kPanel, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::Mat bev = canvas(cv::Rect(0, 0, kPanel, kPanel));
  cv::Mat cam = canvas(cv::Rect(kPanel, 0, kPanel, kPanel));
  draw_bev(bev, s, r);
  draw_camera(cam, s, scene, r);
  write_picture(path, canvas);
}

bool pictures_available() { return true; }

#else

void write_visualization(const std::string&, const Session&, const Scene&, const PlanningResult&) {
  throw Error(kNoPicturesMessage);
}

bool pictures_available() { return false; }

#endif

}  // namespace dvr
