// Everything a scene folder brings in is validated (docs/SCENE_FORMAT.md): the calibration's
// plausible ranges, the ego status as float32 within runtime/input_limits.h, the file rules
// (regular files below a size cap, opened without blocking), the image rules (PNG / JPEG structure
// and size checked before decoding) and strict JSON. Each test writes a small scene folder into a
// temporary directory and mutates one thing.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "graph/calibration.h"
#include "kernels/core/error.h"
#include "runtime/json_value.h"
#include "runtime/scene.h"

namespace dvr {
namespace {

constexpr int kW = 32, kH = 16;

// The message of the dvr::Error `f` throws ("" and a test failure when it does not throw).
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not a dvr::Error: " << e.what();
    return e.what();
  }
  ADD_FAILURE() << "no error thrown";
  return "";
}

#define EXPECT_ERROR_HAS(call, ...)                                                   \
  do {                                                                                \
    const std::string msg_ = error_of([&] { (void)(call); });                         \
    for (const std::string& part_ : std::vector<std::string>{__VA_ARGS__})            \
      EXPECT_NE(msg_.find(part_), std::string::npos) << "'" << msg_ << "' lacks '" << part_ << "'"; \
  } while (0)

std::string calibration_json(const std::string& K = "[[40.0, 0.0, 16.0], [0.0, 40.0, 8.0], [0.0, 0.0, 1.0]]",
                             const std::string& R = "[[0.0, -0.026176948100328445, 0.9996573328971863], "
                                                    "[-1.0, 0.0, 0.0], [0.0, -0.9996573328971863, -0.026176948100328445]]",
                             const std::string& t = "[1.8, 0.0, 1.75]", const std::string& w = "32",
                             const std::string& h = "16") {
  return "{\"cameras\": [{\"name\": \"CAM_F0\", \"width\": " + w + ", \"height\": " + h +
         ", \"intrinsics\": " + K + ", \"rotation_c2e\": " + R + ", \"translation_c2e\": " + t + "}]}";
}

std::string ego_frame(const std::string& v, const std::string& a = "[0.3, -0.02]") {
  return "{\"velocity\": " + v + ", \"acceleration\": " + a + ", \"command\": \"straight\"}";
}

std::string ego_json(const std::string& current = ego_frame("[8.0, 0.05]"),
                     const std::string& h1 = ego_frame("[7.7, 0.02]")) {
  return "{\"current\": " + current + ", \"history\": [" + ego_frame("[7.85, 0.04]") + ", " + h1 + ", " +
         ego_frame("[7.58, 0.0]") + "]}";
}

std::string encode(const cv::Mat& m, const char* ext, const std::vector<int>& params = {}) {
  std::vector<uint8_t> buf;
  EXPECT_TRUE(cv::imencode(ext, m, buf, params));
  return std::string(buf.begin(), buf.end());
}

cv::Mat test_image(int type = CV_8UC3, int w = kW, int h = kH) {
  cv::Mat m(h, w, type);
  cv::randu(m, 0, 255);
  return m;
}

uint32_t crc32_ref(const uint8_t* p, size_t n) {
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  return c ^ 0xFFFFFFFFu;
}

void put_be32(std::string& s, uint32_t v) {
  for (int i = 3; i >= 0; --i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
}

std::string png_chunk(const std::string& type, const std::string& data) {
  std::string c;
  put_be32(c, static_cast<uint32_t>(data.size()));
  std::string body = type + data;
  c += body;
  put_be32(c, crc32_ref(reinterpret_cast<const uint8_t*>(body.data()), body.size()));
  return c;
}

// Rewrites the IHDR chunk (always bytes 8..32 of a PNG) with one byte changed and a valid CRC.
std::string patch_ihdr(std::string png, size_t offset_in_data, uint8_t value) {
  png[16 + offset_in_data] = static_cast<char>(value);
  const uint32_t crc = crc32_ref(reinterpret_cast<const uint8_t*>(png.data()) + 12, 17);
  std::string c;
  put_be32(c, crc);
  png.replace(29, 4, c);
  return png;
}

// A greyscale PNG of w x h zero pixels that really decodes: a zlib stream of one fixed-Huffman
// block, a literal `first` followed by length-258 distance-1 copies. 20000 x 20000 is about
// 2.4 MB. `extra` bytes more (or fewer) than the image needs; `first`: the first row's filter type.
std::string zero_png(uint32_t w, uint32_t h, int64_t extra = 0, uint8_t first = 0) {
  const uint64_t n = uint64_t{h} * (uint64_t{w} + 1) + static_cast<uint64_t>(extra);  // a filter byte per row
  std::string z = "\x78\x01";
  uint64_t acc = 0;
  int bits = 0;
  auto put = [&](uint32_t v, int count) {  // LSB first
    acc |= uint64_t{v} << bits;
    bits += count;
    while (bits >= 8) {
      z += static_cast<char>(acc & 0xFF);
      acc >>= 8;
      bits -= 8;
    }
  };
  auto huff = [&](uint32_t code, int len) {  // Huffman codes go MSB first
    for (int i = len - 1; i >= 0; --i) put((code >> i) & 1, 1);
  };
  put(1, 1);  // BFINAL
  put(1, 2);  // BTYPE 01: fixed codes
  huff(0x30u + first, 8);  // literal `first` (codes 0..143 are 8 bits from 0x30)
  uint64_t left = n - 1;
  while (left >= 258) {
    huff(0xC5, 8);  // length code 285: 258 bytes
    huff(0, 5);     // distance code 0: 1 byte back
    left -= 258;
  }
  for (; left > 0; --left) huff(0x30, 8);
  huff(0, 7);  // end of block
  if (bits) put(0, 8 - bits);
  const uint32_t adler = (static_cast<uint32_t>((n % 65521) * (1u + first) % 65521) << 16) | (1u + first);
  put_be32(z, adler);
  std::string ihdr;
  put_be32(ihdr, w);
  put_be32(ihdr, h);
  ihdr += std::string("\x08\x00\x00\x00\x00", 5);
  return std::string("\x89PNG\r\n\x1a\n", 8) + png_chunk("IHDR", ihdr) + png_chunk("IDAT", z) +
         png_chunk("IEND", "");
}

// The IHDR data and the concatenated IDAT data of a PNG.
std::pair<std::string, std::string> png_parts(const std::string& png) {
  std::string ihdr, idat;
  for (size_t pos = 8; pos + 12 <= png.size();) {
    const uint8_t* p = reinterpret_cast<const uint8_t*>(png.data()) + pos;
    const size_t len = (size_t{p[0]} << 24) | (size_t{p[1]} << 16) | (size_t{p[2]} << 8) | p[3];
    const std::string type = png.substr(pos + 4, 4), data = png.substr(pos + 8, len);
    if (type == "IHDR") ihdr = data;
    if (type == "IDAT") idat += data;
    pos += 12 + len;
  }
  return {ihdr, idat};
}

// A PNG of that IHDR and zlib stream (in IDAT chunks of `split` bytes), with `before` chunks
// between IHDR and IDAT and `after` chunks between IDAT and IEND.
std::string make_png(const std::string& ihdr, const std::string& idat, size_t split = 1 << 30,
                     const std::string& before = "", const std::string& after = "") {
  std::string out = std::string("\x89PNG\r\n\x1a\n", 8) + png_chunk("IHDR", ihdr) + before;
  for (size_t i = 0; i < idat.size(); i += split) out += png_chunk("IDAT", idat.substr(i, split));
  return out + after + png_chunk("IEND", "");
}

long max_rss_kib() {
  struct rusage u {};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

// Runs f with stderr sent to a file; returns what was written there.
std::string stderr_of(const std::function<void()>& f) {
  std::fflush(stderr);
  char tmpl[] = "/tmp/dvr_test_stderr_XXXXXX";
  const int fd = mkstemp(tmpl);
  const int saved = dup(2);
  dup2(fd, 2);
  f();
  std::fflush(stderr);
  dup2(saved, 2);
  close(saved);
  std::ifstream in(tmpl, std::ios::binary);
  std::string out((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  close(fd);
  unlink(tmpl);
  return out;
}

class SceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/dvr_test_scene_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    std::filesystem::create_directories(dir_ + "/cameras");
    std::filesystem::create_directories(dir_ + "/drivable");
    write("calibration.json", calibration_json());
    write("ego.json", ego_json());
    write("cameras/CAM_F0.png", encode(test_image(), ".png"));
    write("drivable/CAM_F0.png", encode(test_image(CV_8UC1), ".png"));
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  void write(const std::string& rel, const std::string& bytes) {
    const std::string p = dir_ + "/" + rel;
    std::filesystem::remove(p);
    std::ofstream f(p, std::ios::binary);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    ASSERT_TRUE(f.good()) << p;
  }
  void link(const std::string& rel, const std::string& target) {
    const std::string p = dir_ + "/" + rel;
    std::filesystem::remove(p);
    ASSERT_EQ(symlink(target.c_str(), p.c_str()), 0) << p;
  }
  Scene load(bool masks = false) { return load_scene(dir_, {"CAM_F0"}, masks); }
  SceneImage camera(const std::string& rel) {
    return read_scene_image(dir_ + "/" + rel, SceneImageKind::camera, kW, kH);
  }

  std::string dir_;
};

// --- the valid scene ------------------------------------------------------------------------

TEST_F(SceneTest, ValidSceneLoadsWithoutMasksByDefault) {
  const Scene s = load();
  ASSERT_EQ(s.images.count("CAM_F0"), 1u);
  EXPECT_EQ(s.images.at("CAM_F0").pixels.size(), size_t{kW * kH * 3});
  EXPECT_TRUE(s.drivable_masks.empty());
  EXPECT_FLOAT_EQ(s.ego_status[4], 8.0f);
  EXPECT_EQ(s.command, "straight");
}

TEST_F(SceneTest, MaskReadAsZeroOneWhenAsked) {
  cv::Mat m(kH, kW, CV_8UC1, cv::Scalar(0));
  m.at<uint8_t>(3, 5) = 200;
  m.at<uint8_t>(4, 5) = 127;
  write("drivable/CAM_F0.png", encode(m, ".png"));
  const Scene s = load(true);
  ASSERT_EQ(s.drivable_masks.count("CAM_F0"), 1u);
  const SceneImage& mask = s.drivable_masks.at("CAM_F0");
  EXPECT_EQ(mask.channels, 1);
  EXPECT_EQ(mask.pixels[3 * kW + 5], 1);
  EXPECT_EQ(mask.pixels[4 * kW + 5], 0);
}

TEST_F(SceneTest, GoldenSampleSceneCalibrationAccepted) {
  // The sample scenes store float32 rotations: R^T R = I only to about 1e-7.
  const std::string golden = std::string(DVR_SOURCE_DIR) + "/tests/golden/e2e_tiny/scene";
  const Calibration cal = parse_calibration(read_scene_file(golden + "/calibration.json", kSceneJsonMaxBytes),
                                            "calibration.json");
  EXPECT_EQ(cal.cameras.size(), 2u);
}

// --- calibration ------------------------------------------------------------------------------

TEST_F(SceneTest, CalibrationZeroIntrinsicsRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[0, 0, 0], [0, 0, 0], [0, 0, 1]]"), "cal.json"),
                   "cal.json", "CAM_F0", "intrinsics[0][0] (fx) = 0");
}

TEST_F(SceneTest, CalibrationNegativeFocalLengthRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, -40, 8], [0, 0, 1]]"), "cal.json"),
                   "intrinsics[1][1] (fy) = -40");
}

TEST_F(SceneTest, CalibrationImplausibleFocalLengthRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[2e6, 0, 16], [0, 40, 8], [0, 0, 1]]"), "cal.json"),
                   "(fx)", "outside [1, 1e6]");
}

TEST_F(SceneTest, CalibrationInfAsFloat32IntrinsicsRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[1e39, 0, 16], [0, 40, 8], [0, 0, 1]]"), "cal.json"),
                   "cal.json: camera CAM_F0: intrinsics[0][0] = 1e39 is not finite as float32");
}

TEST_F(SceneTest, CalibrationInfAsFloat32TranslationRefused) {
  EXPECT_NO_THROW(parse_calibration(calibration_json(), "c"));  // the baseline parses
  EXPECT_ERROR_HAS(
      parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 1]]",
                                         "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "[0, -1e39, 0]"),
                        "cal.json"),
      "translation_c2e[1] = -1e39 is not finite as float32");
}

TEST_F(SceneTest, CalibrationAllZeroRotationRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 1]]",
                                                      "[[0, 0, 0], [0, 0, 0], [0, 0, 0]]"),
                                     "cal.json"),
                   "cal.json: camera CAM_F0: rotation_c2e is not a rotation");
}

TEST_F(SceneTest, CalibrationReflectionRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 1]]",
                                                      "[[1, 0, 0], [0, 1, 0], [0, 0, -1]]"),
                                     "cal.json"),
                   "rotation_c2e has determinant -1");
}

TEST_F(SceneTest, CalibrationScaledRotationRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 1]]",
                                                      "[[1.01, 0, 0], [0, 1, 0], [0, 0, 1]]"),
                                     "cal.json"),
                   "(R^T R)[0][0]");
}

TEST_F(SceneTest, CalibrationFarTranslationRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 1]]",
                                                      "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "[150, 0, 0]"),
                                     "cal.json"),
                   "translation_c2e", "more than 100 m");
}

TEST_F(SceneTest, CalibrationLastRowOfIntrinsicsMustBe001) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, 8], [0, 0, 2]]"), "cal.json"),
                   "intrinsics last row", "not exactly 0 0 1");
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0.5, 40, 8], [0, 0, 1]]"), "cal.json"),
                   "intrinsics[1][0]");
}

TEST_F(SceneTest, CalibrationPrincipalPointOutOfRangeRefused) {
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 100], [0, 40, 8], [0, 0, 1]]"), "cal.json"),
                   "intrinsics[0][2] (cx) = 100");
  EXPECT_ERROR_HAS(parse_calibration(calibration_json("[[40, 0, 16], [0, 40, -17], [0, 0, 1]]"), "cal.json"),
                   "intrinsics[1][2] (cy) = -17");
}

TEST_F(SceneTest, CalibrationImageSizeOutOfRangeRefused) {
  const std::string K = "[[40, 0, 16], [0, 40, 8], [0, 0, 1]]", R = "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]",
                    t = "[0, 0, 0]";
  EXPECT_ERROR_HAS(parse_calibration(calibration_json(K, R, t, "0"), "cal.json"), "width = 0");
  EXPECT_ERROR_HAS(parse_calibration(calibration_json(K, R, t, "32", "40000"), "cal.json"), "height = 40000");
  EXPECT_ERROR_HAS(parse_calibration(calibration_json(K, R, t, "32.5"), "cal.json"), "width = 32.5");
}

TEST_F(SceneTest, ValidateCalibrationRefusesDegenerateRigDirectly) {
  // The entry point the model's rig and a session's calibration go through.
  Calibration cal = parse_calibration(calibration_json(), "cal.json");
  EXPECT_NO_THROW(validate_calibration(cal, "rig"));
  Calibration bad = cal;
  bad.cameras[0].K[0] = 0;
  EXPECT_ERROR_HAS(validate_calibration(bad, "model.dvr: diffvla_pp.cameras"),
                   "model.dvr: diffvla_pp.cameras: camera CAM_F0: intrinsics[0][0] (fx) = 0");
  bad = cal;
  bad.cameras[0].K[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_ERROR_HAS(validate_calibration(bad, "rig"), "intrinsics[0][2] = nan is not finite");
  bad = cal;
  bad.cameras.push_back(cal.cameras[0]);
  EXPECT_ERROR_HAS(validate_calibration(bad, "rig"), "camera CAM_F0 appears twice");
  bad = cal;
  bad.cameras[0].name = "../CAM";
  EXPECT_ERROR_HAS(validate_calibration(bad, "rig"), "camera name '../CAM'");
  EXPECT_ERROR_HAS(validate_calibration(Calibration{}, "rig"), "rig: no cameras");
}

// --- ego status ---------------------------------------------------------------------------------

TEST_F(SceneTest, EgoVelocityInfAsFloat32Refused) {
  for (const char* v : {"1e39", "-1e39", "1e300"}) {
    SCOPED_TRACE(v);
    EXPECT_ERROR_HAS(parse_ego_status(ego_json(ego_frame(std::string("[") + v + ", 0.05]")), "ego.json"),
                     (std::string("ego.json: current.velocity[0] = ") + v + " is not finite as float32").c_str());
  }
}

TEST_F(SceneTest, EgoHistoryInfAsFloat32Refused) {
  for (const char* v : {"1e39", "-1e39", "1e300"}) {
    SCOPED_TRACE(v);
    EXPECT_ERROR_HAS(
        parse_ego_status(ego_json(ego_frame("[8.0, 0.05]"), ego_frame(std::string("[") + v + ", 0.05]")), "ego.json"),
        (std::string("ego.json: history[1].velocity[0] = ") + v + " is not finite as float32").c_str());
    EXPECT_ERROR_HAS(parse_ego_status(ego_json(ego_frame("[8.0, 0.05]"),
                                               ego_frame("[7.7, 0.0]", std::string("[0.1, ") + v + "]")),
                                      "ego.json"),
                     (std::string("ego.json: history[1].acceleration[1] = ") + v).c_str());
  }
}

TEST_F(SceneTest, EgoBeyondInputLimitsRefusedWithFieldName) {
  EXPECT_ERROR_HAS(parse_ego_status(ego_json(ego_frame("[150, 0.05]")), "ego.json"),
                   "ego.json: current.velocity[0] = 150 is outside [-100, 100] m/s");
  EXPECT_ERROR_HAS(parse_ego_status(ego_json(ego_frame("[8, 0.05]", "[0, -60]")), "ego.json"),
                   "ego.json: current.acceleration[1] = -60 is outside [-50, 50] m/s^2");
}

TEST_F(SceneTest, EgoStatusVectorLayout) {
  std::string cmd;
  const std::array<float, 32> e = parse_ego_status(ego_json(), "ego.json", &cmd);
  EXPECT_EQ(cmd, "straight");
  const float t[8] = {0, 1, 0, 0, 8.0f, 0.05f, 0.3f, -0.02f};
  for (int i = 0; i < 8; ++i) EXPECT_EQ(e[static_cast<size_t>(i)], t[i]) << i;
  EXPECT_EQ(e[16 + 4], 7.7f);
}

// --- scene files ------------------------------------------------------------------------------

TEST_F(SceneTest, CalibrationLinkedToDevZeroRefused) {
  link("calibration.json", "/dev/zero");
  EXPECT_ERROR_HAS(load(), "calibration.json: is a character device, not a regular file");
}

TEST_F(SceneTest, CalibrationLinkedToDevNullRefused) {
  link("calibration.json", "/dev/null");
  EXPECT_ERROR_HAS(load(), "calibration.json: is a character device, not a regular file");
}

TEST_F(SceneTest, EgoFifoRefusedWithoutBlocking) {
  const std::string fifo = dir_ + "/ego.json";
  std::filesystem::remove(fifo);
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  auto result = std::async(std::launch::async, [&] { return error_of([&] { load(); }); });
  if (result.wait_for(std::chrono::seconds(10)) != std::future_status::ready) {
    ADD_FAILURE() << "load_scene blocked on a FIFO";
    const int w = ::open(fifo.c_str(), O_WRONLY);  // unblocks the reader so the test can end
    if (w >= 0) ::close(w);
  }
  EXPECT_NE(result.get().find("ego.json: is a FIFO, not a regular file"), std::string::npos);
}

TEST_F(SceneTest, EgoDirectoryRefused) {
  std::filesystem::remove(dir_ + "/ego.json");
  std::filesystem::create_directory(dir_ + "/ego.json");
  EXPECT_ERROR_HAS(load(), "ego.json: is a directory, not a regular file");
}

TEST_F(SceneTest, ImageSymlinkLoopRefused) {
  link("cameras/CAM_F0.png", dir_ + "/cameras/CAM_F0.png");
  EXPECT_ERROR_HAS(load(), "cameras/CAM_F0.png: symbolic link loop");
}

TEST_F(SceneTest, DanglingSymlinkRefused) {
  link("ego.json", dir_ + "/missing.json");
  EXPECT_ERROR_HAS(load(), "ego.json: dangling symbolic link");
}

TEST_F(SceneTest, SymlinkToRegularFileAccepted) {
  std::filesystem::rename(dir_ + "/ego.json", dir_ + "/ego_real.json");
  link("ego.json", dir_ + "/ego_real.json");
  EXPECT_NO_THROW(load());
}

TEST_F(SceneTest, OversizedJsonRefused) {
  write("ego.json", ego_json() + std::string(kSceneJsonMaxBytes, ' '));
  EXPECT_ERROR_HAS(load(), "ego.json: is ", "more than the limit of 1048576 bytes");
}

TEST_F(SceneTest, OversizedImageRefusedBeforeReading) {
  // A sparse file: its size is refused from stat, nothing is read.
  write("cameras/CAM_F0.png", "");
  ASSERT_EQ(truncate((dir_ + "/cameras/CAM_F0.png").c_str(), static_cast<off_t>(kSceneImageMaxBytes + 1)), 0);
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: is 67108865 bytes, more than the limit");
}

TEST_F(SceneTest, MissingCameraImageNamed) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  EXPECT_ERROR_HAS(load(), "no image for camera 'CAM_F0'");
}

// --- images -----------------------------------------------------------------------------------

TEST_F(SceneTest, Png16BitRefused) {
  cv::Mat m(kH, kW, CV_16UC3, cv::Scalar(1000, 2000, 3000));
  write("cameras/CAM_F0.png", encode(m, ".png"));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: bit depth 16: only 8-bit PNG images are supported");
}

TEST_F(SceneTest, InterlacedPngRefused) {
  write("cameras/CAM_F0.png", patch_ihdr(encode(test_image(), ".png"), 12, 1));
  EXPECT_ERROR_HAS(load(), "interlaced PNG");
}

TEST_F(SceneTest, TruncatedPngRefused) {
  const std::string png = encode(test_image(), ".png");
  for (size_t cut : {size_t{1}, size_t{12}, size_t{13}, png.size() / 2, png.size() - 40}) {
    SCOPED_TRACE(cut);
    write("cameras/CAM_F0.png", png.substr(0, png.size() - cut));
    EXPECT_ERROR_HAS(load(), "CAM_F0.png: truncated");
  }
}

TEST_F(SceneTest, PngChunkCrcMismatchRefused) {
  std::string png = encode(test_image(), ".png");
  png[45] = static_cast<char>(png[45] ^ 0x10);  // inside the first IDAT's data
  write("cameras/CAM_F0.png", png);
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: chunk IDAT at byte 33 fails its CRC check");
}

TEST_F(SceneTest, BytesAfterPngIendRefused) {
  write("cameras/CAM_F0.png", encode(test_image(), ".png") + "junk");
  EXPECT_ERROR_HAS(load(), "4 bytes after the IEND chunk");
}

TEST_F(SceneTest, PngCorruptDeflateDataRefusedBeforeDecoding) {
  // Every CRC is right: only inflating the stream finds the damage.
  const auto [ihdr, idat] = png_parts(encode(test_image(), ".png"));
  std::string bad = idat;
  bad[bad.size() / 2] = static_cast<char>(bad[bad.size() / 2] ^ 0x04);
  write("cameras/CAM_F0.png", make_png(ihdr, bad));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: the image data");
  write("cameras/CAM_F0.png", make_png(ihdr, idat.substr(0, idat.size() - 8)));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: truncated image data");
  write("cameras/CAM_F0.png", make_png(ihdr, idat + "xx"));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: 2 bytes after the end of the image data's zlib stream");
}

TEST_F(SceneTest, PngWithTooMuchImageDataRefused) {
  // libpng itself only warns and decodes the first rows.
  write("cameras/CAM_F0.png", zero_png(kW, kH, 100));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: the image data inflates to more than the size in IHDR");
}

TEST_F(SceneTest, PngWithTooLittleImageDataRefused) {
  write("cameras/CAM_F0.png", zero_png(kW, kH, -100));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: the image data inflates to 428 bytes, less than the 528");
}

TEST_F(SceneTest, PngInvalidFilterTypeRefused) {
  write("cameras/CAM_F0.png", zero_png(kW, kH, 0, 9));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: the image data has an invalid filter type 9 at row 0");
}

TEST_F(SceneTest, PngOfEveryDeflateBlockTypeAccepted) {
  // Stored (level 0), fixed and dynamic Huffman blocks, split over many IDAT chunks.
  const cv::Mat img = test_image();
  const std::vector<std::vector<int>> params = {
      {cv::IMWRITE_PNG_COMPRESSION, 0},
      {cv::IMWRITE_PNG_COMPRESSION, 9, cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_FIXED},
      {cv::IMWRITE_PNG_COMPRESSION, 9, cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY},
      {cv::IMWRITE_PNG_COMPRESSION, 9, cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_RLE},
      {cv::IMWRITE_PNG_COMPRESSION, 9}};
  std::vector<uint8_t> want(size_t{kW * kH * 3});
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x)
      for (int c = 0; c < 3; ++c) want[static_cast<size_t>((y * kW + x) * 3 + c)] = img.at<cv::Vec3b>(y, x)[2 - c];
  for (const auto& p : params) {
    SCOPED_TRACE(p.size() > 2 ? p[3] : -1);
    const auto [ihdr, idat] = png_parts(encode(img, ".png", p));
    write("cameras/CAM_F0.png", make_png(ihdr, idat, 37));
    EXPECT_EQ(load().images.at("CAM_F0").pixels, want);
  }
}

TEST_F(SceneTest, PngsOfManySizesLevelsAndStrategiesAcceptedWithTheirPixels) {
  // The inflate check must accept every valid stream: sizes where the last code ends anywhere in
  // a byte, stored, fixed and dynamic blocks, every channel count.
  const int strategies[] = {cv::IMWRITE_PNG_STRATEGY_DEFAULT, cv::IMWRITE_PNG_STRATEGY_FILTERED,
                            cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY, cv::IMWRITE_PNG_STRATEGY_RLE,
                            cv::IMWRITE_PNG_STRATEGY_FIXED};
  const int types[] = {CV_8UC1, CV_8UC3, CV_8UC4};
  std::mt19937 rng(7);
  for (int it = 0; it < 120; ++it) {
    const int w = 1 + static_cast<int>(rng() % 70), h = 1 + static_cast<int>(rng() % 30);
    cv::Mat img = test_image(types[it % 3], w, h);
    if (it % 4 == 0) img.setTo(cv::Scalar::all(static_cast<double>(rng() % 256)));  // long matches
    const std::vector<int> p = {cv::IMWRITE_PNG_COMPRESSION, static_cast<int>(rng() % 10), cv::IMWRITE_PNG_STRATEGY,
                                strategies[rng() % 5]};
    SCOPED_TRACE(std::to_string(w) + " x " + std::to_string(h) + " type " + std::to_string(types[it % 3]) +
                 " level " + std::to_string(p[1]) + " strategy " + std::to_string(p[3]));
    write("cameras/x.png", encode(img, ".png", p));
    const SceneImage got = read_scene_image(dir_ + "/cameras/x.png", SceneImageKind::camera, w, h);
    cv::Mat rgb;
    cv::cvtColor(img, rgb, img.channels() == 1 ? cv::COLOR_GRAY2RGB : img.channels() == 3 ? cv::COLOR_BGR2RGB : cv::COLOR_BGRA2RGB);
    ASSERT_EQ(got.pixels, std::vector<uint8_t>(rgb.data, rgb.data + rgb.total() * 3));
  }
}

TEST_F(SceneTest, PngAncillaryChunksNotInterpreted) {
  // A malformed gAMA, a tRNS an RGBA image may not have and a text chunk: CRCs right, contents
  // ignored, so the pixels are the same and libpng has nothing to warn about.
  const cv::Mat img = test_image(CV_8UC4);
  const std::string plain = encode(img, ".png");
  const auto [ihdr, idat] = png_parts(plain);
  write("cameras/CAM_F0.png", plain);
  const std::vector<uint8_t> want = load().images.at("CAM_F0").pixels;
  write("cameras/CAM_F0.png", make_png(ihdr, idat, 1 << 30,
                                       png_chunk("gAMA", "\x01") + png_chunk("tRNS", std::string(6, '\x01')),
                                       png_chunk("tEXt", std::string("Comment\0x", 9))));
  std::vector<uint8_t> got;
  const std::string err = stderr_of([&] { got = load().images.at("CAM_F0").pixels; });
  EXPECT_EQ(got, want);
  EXPECT_EQ(err, "");
}

TEST_F(SceneTest, JpegBytesNamedPngRefused) {
  write("cameras/CAM_F0.png", encode(test_image(), ".jpg"));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: holds JPEG data, but its name says PNG");
}

TEST_F(SceneTest, PngBytesNamedJpegRefused) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  write("cameras/CAM_F0.jpg", encode(test_image(), ".png"));
  EXPECT_ERROR_HAS(load(), "CAM_F0.jpg: holds PNG data, but its name says JPEG");
}

TEST_F(SceneTest, BaselineJpegAccepted) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  const cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(10, 20, 200));  // BGR
  write("cameras/CAM_F0.jpeg", encode(img, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 100}));
  const Scene s = load();
  const SceneImage& i = s.images.at("CAM_F0");
  ASSERT_EQ(i.pixels.size(), size_t{kW * kH * 3});
  EXPECT_NEAR(i.pixels[0], 200, 3);  // RGB order
  EXPECT_NEAR(i.pixels[2], 10, 3);
}

TEST_F(SceneTest, TruncatedJpegRefused) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  const std::string jpg = encode(test_image(), ".jpg");
  for (size_t cut : {size_t{1}, size_t{2}, jpg.size() / 2, jpg.size() - 10}) {
    SCOPED_TRACE(cut);
    write("cameras/CAM_F0.jpg", jpg.substr(0, jpg.size() - cut));
    EXPECT_ERROR_HAS(load(), "CAM_F0.jpg: truncated");
  }
}

// Where the entropy-coded data of a JPEG's (first) scan starts.
size_t jpeg_scan_data(const std::string& jpg) {
  const size_t sos = jpg.find("\xFF\xDA");
  return sos + 2 + ((static_cast<size_t>(static_cast<uint8_t>(jpg[sos + 2])) << 8) | static_cast<uint8_t>(jpg[sos + 3]));
}

TEST_F(SceneTest, JpegsOfManySizesQualitiesAndOptionsAcceptedWithTheirPixels) {
  // The scan check must accept every valid file: edge MCUs, 4:2:0 colour and greyscale,
  // optimised Huffman tables, restart intervals.
  std::mt19937 rng(11);
  for (int it = 0; it < 120; ++it) {
    const int w = 1 + static_cast<int>(rng() % 70), h = 1 + static_cast<int>(rng() % 40);
    cv::Mat img = test_image(it % 3 == 0 ? CV_8UC1 : CV_8UC3, w, h);
    if (it % 5 == 0) img.setTo(cv::Scalar::all(static_cast<double>(rng() % 256)));
    const std::vector<int> p = {cv::IMWRITE_JPEG_QUALITY, 5 + static_cast<int>(rng() % 96), cv::IMWRITE_JPEG_OPTIMIZE,
                                static_cast<int>(rng() % 2), cv::IMWRITE_JPEG_RST_INTERVAL, static_cast<int>(rng() % 4)};
    SCOPED_TRACE(std::to_string(w) + " x " + std::to_string(h) + " channels " + std::to_string(img.channels()) +
                 " quality " + std::to_string(p[1]) + " optimize " + std::to_string(p[3]) + " restart " +
                 std::to_string(p[5]));
    const std::string jpg = encode(img, ".jpg", p);
    write("cameras/x.jpg", jpg);
    const SceneImage got = read_scene_image(dir_ + "/cameras/x.jpg", SceneImageKind::camera, w, h);
    cv::Mat bgr = cv::imdecode(std::vector<uint8_t>(jpg.begin(), jpg.end()), cv::IMREAD_COLOR), rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    ASSERT_EQ(got.pixels, std::vector<uint8_t>(rgb.data, rgb.data + rgb.total() * 3));
  }
}

TEST_F(SceneTest, JpegDamagedImageDataRefused) {
  // libjpeg decodes these with a warning on stderr; the scan check refuses them.
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  const std::string jpg = encode(test_image(), ".jpg");
  const size_t data = jpeg_scan_data(jpg);
  write("cameras/CAM_F0.jpg", jpg.substr(0, jpg.size() - 2) + "\x12\x34\xFF\xD9");
  EXPECT_ERROR_HAS(load(), "CAM_F0.jpg: extraneous bytes in the image data after the last block of a scan");
  write("cameras/CAM_F0.jpg", jpg.substr(0, data + 20) + jpg.substr(data + 120));
  EXPECT_ERROR_HAS(load(), "CAM_F0.jpg: ", "image data");
}

TEST_F(SceneTest, JpegRestartMarkersOutOfOrderRefused) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  std::string jpg = encode(test_image(), ".jpg", {cv::IMWRITE_JPEG_RST_INTERVAL, 1});
  const size_t rst0 = jpg.find("\xFF\xD0", jpeg_scan_data(jpg));  // 2 MCUs: one restart marker
  ASSERT_NE(rst0, std::string::npos);
  jpg[rst0 + 1] = '\xD1';
  write("cameras/CAM_F0.jpg", jpg);
  EXPECT_ERROR_HAS(load(), "CAM_F0.jpg: a restart marker is missing or out of order");
}

TEST_F(SceneTest, ProgressiveJpegRefused) {
  std::filesystem::remove(dir_ + "/cameras/CAM_F0.png");
  write("cameras/CAM_F0.jpg", encode(test_image(), ".jpg", {cv::IMWRITE_JPEG_PROGRESSIVE, 1}));
  EXPECT_ERROR_HAS(load(), "progressive JPEG");
}

TEST_F(SceneTest, CameraImageSizeMustMatchCalibration) {
  write("cameras/CAM_F0.png", encode(test_image(CV_8UC3, kW, kH + 1), ".png"));
  EXPECT_ERROR_HAS(load(), "CAM_F0.png: image is 32 x 17, the calibration says 32 x 16");
}

TEST_F(SceneTest, PngOfAny8BitColourTypeAccepted) {
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4}) {
    SCOPED_TRACE(type);
    write("cameras/CAM_F0.png", encode(test_image(type), ".png"));
    EXPECT_EQ(load().images.at("CAM_F0").pixels.size(), size_t{kW * kH * 3});
  }
}

TEST_F(SceneTest, HugePngRefusedFromItsHeaderBeforeDecoding) {
  // 20000 x 20000 zero pixels in about 2.4 MB that libpng would decode (1.2 GB as BGR).
  write("cameras/CAM_F0.png", zero_png(20000, 20000));
  write("drivable/CAM_F0.png", zero_png(20000, 20000));
  const long rss_before = max_rss_kib();
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_ERROR_HAS(camera("cameras/CAM_F0.png"), "image is 20000 x 20000, the calibration says 32 x 16");
  EXPECT_ERROR_HAS(read_scene_image(dir_ + "/drivable/CAM_F0.png", SceneImageKind::mask),
                   "mask is 20000 x 20000, more than the limit");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 2.0);
  EXPECT_LT(max_rss_kib() - rss_before, 64 * 1024) << "KiB of peak RSS growth";
}

TEST_F(SceneTest, ZeroPngHelperDecodes) {
  // The huge-PNG test's file is a real image: the same construction at the camera's size loads.
  write("cameras/CAM_F0.png", zero_png(kW, kH));
  const Scene s = load();
  EXPECT_EQ(s.images.at("CAM_F0").pixels, std::vector<uint8_t>(size_t{kW * kH * 3}, 0));
}

TEST_F(SceneTest, CorruptOptionalMaskIgnoredWithoutReadMasks) {
  write("drivable/CAM_F0.png", "not a png at all");
  EXPECT_NO_THROW(load(false));
  EXPECT_ERROR_HAS(load(true), "drivable/CAM_F0.png: is not a PNG file");
}

TEST_F(SceneTest, MaskFifoNotOpenedWithoutReadMasks) {
  const std::string fifo = dir_ + "/drivable/CAM_F0.png";
  std::filesystem::remove(fifo);
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_NO_THROW(load(false));
  EXPECT_ERROR_HAS(load(true), "drivable/CAM_F0.png: is a FIFO");
}

TEST_F(SceneTest, JpegMaskRefused) {
  write("drivable/CAM_F0.jpg", encode(test_image(), ".jpg"));
  EXPECT_ERROR_HAS(read_scene_image(dir_ + "/drivable/CAM_F0.jpg", SceneImageKind::mask),
                   "a drivable mask must be a .png file");
}

TEST_F(SceneTest, MalformedImagesRefusedWithoutLibraryMessages) {
  const std::string png = encode(test_image(), ".png");
  const std::string jpg = encode(test_image(), ".jpg");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"cameras/CAM_F0.png", png.substr(0, png.size() - 30)},
      {"cameras/CAM_F0.png", patch_ihdr(png, 8, 16)},
      {"cameras/CAM_F0.png", std::string(png).replace(40, 1, "\x01")},
      {"cameras/CAM_F0.png", make_png(png_parts(png).first, png_parts(png).second + "x")},
      {"cameras/CAM_F0.png", zero_png(kW, kH, 1)},
      {"cameras/CAM_F0.jpg", jpg.substr(0, jpg.size() - 2)},
      {"cameras/CAM_F0.jpg", jpg.substr(0, jpg.size() / 2)},
      {"cameras/CAM_F0.jpg", jpg.substr(0, jpg.size() - 2) + "\x12\x34\xFF\xD9"},
      {"cameras/CAM_F0.jpg", jpg.substr(0, jpeg_scan_data(jpg) + 20) + jpg.substr(jpeg_scan_data(jpg) + 120)},
  };
  for (const auto& c : cases) {
    const std::string& rel = c.first;  // a named reference: lambdas cannot capture a binding
    write(rel, c.second);
    const std::string err = stderr_of([&] { error_of([&] { camera(rel); }); });
    EXPECT_EQ(err, "") << rel;
  }
}

// Random byte flips, insertions and cuts of valid files: read_scene_image either returns an image
// of the asked size or throws dvr::Error; never crashes or throws anything else.
TEST_F(SceneTest, MutatedImagesNeverCrash) {
  std::mt19937 rng(12345);
  const std::string seeds[2] = {encode(test_image(), ".png"), encode(test_image(), ".jpg")};
  const char* names[2] = {"cameras/m.png", "cameras/m.jpg"};
  int refused = 0, loaded = 0;
  const std::string err = stderr_of([&] {
    for (int it = 0; it < 600; ++it) {
      const int k = it % 2;
      std::string b = seeds[k];
      const int edits = 1 + static_cast<int>(rng() % 4);
      for (int e = 0; e < edits; ++e) {
        const size_t at = rng() % b.size();
        switch (rng() % 3) {
          case 0: b[at] = static_cast<char>(rng()); break;
          case 1: b.insert(at, 1, static_cast<char>(rng())); break;
          default: b.resize(std::max<size_t>(at, 1)); break;
        }
      }
      write(names[k], b);
      try {
        const SceneImage img = camera(names[k]);
        EXPECT_EQ(img.pixels.size(), size_t{kW * kH * 3});
        ++loaded;
      } catch (const Error&) {
        ++refused;
      }
    }
  });
  EXPECT_GT(refused, 0);
  EXPECT_EQ(err, "") << "the decoders complained about a file the checks accepted";
  std::printf("  %d mutated files refused, %d decoded\n", refused, loaded);
}

// --- strict JSON ------------------------------------------------------------------------------

std::string json_error(const std::string& text) {
  return error_of([&] { JsonValue::parse(text, "f.json"); });
}

double json_number(const std::string& text) { return JsonValue::parse(text, "f.json").number("n"); }

TEST(StrictJson, NumbersOutsideTheRfcGrammarRefused) {
  for (const char* t : {"0x8", "008.0", "01", "+1", ".5", "5.", "1e", "1e+", "-", "-.5", "1.e3", "Infinity",
                        "NaN", "1.5.2", "--1", "0e", "1ee2"}) {
    SCOPED_TRACE(t);
    const std::string e = json_error(std::string("[") + t + "]");
    EXPECT_NE(e.find("f.json:1:"), std::string::npos) << e;
  }
  EXPECT_NE(json_error("[008.0]").find("leading zero"), std::string::npos);
  EXPECT_NE(json_error("[0x8]").find("f.json:1:2: malformed number"), std::string::npos);
}

TEST(StrictJson, NumbersOfTheRfcGrammarRead) {
  EXPECT_EQ(json_number("0"), 0.0);
  EXPECT_EQ(json_number("-0"), 0.0);
  EXPECT_EQ(json_number("12.5"), 12.5);
  EXPECT_EQ(json_number("-1.25e-2"), -0.0125);
  EXPECT_EQ(json_number("1E+2"), 100.0);
  EXPECT_EQ(json_number("0.1"), 0.1);
  EXPECT_EQ(JsonValue::parse("1e39", "f").number_text("n"), "1e39");
}

TEST(StrictJson, NumberBeyondDoubleRefused) {
  EXPECT_NE(json_error("[1e400]").find("out of the range of a double"), std::string::npos);
}

TEST(StrictJson, EscapesExactlyTheRfcs) {
  EXPECT_EQ(JsonValue::parse("\"a\\u0041\\n\\/\"", "f").str("s"), "aA\n/");
  EXPECT_EQ(JsonValue::parse("\"\\u00e9\"", "f").str("s"), "\xC3\xA9");
  for (const char* t : {"\"\\uZZZZ\"", "\"\\u12\"", "\"\\u12G4\"", "\"\\x41\"", "\"\\a\"", "\"\\U0041\""}) {
    SCOPED_TRACE(t);
    EXPECT_NE(json_error(t).find("f.json:1:"), std::string::npos);
  }
}

TEST(StrictJson, SurrogatePairCombinedLoneSurrogateRefused) {
  EXPECT_EQ(JsonValue::parse("\"\\ud83d\\ude00\"", "f").str("s"), "\xF0\x9F\x98\x80");
  EXPECT_NE(json_error("\"\\ud83d\"").find("lone high surrogate"), std::string::npos);
  EXPECT_NE(json_error("\"\\ud83dx\"").find("lone high surrogate"), std::string::npos);
  EXPECT_NE(json_error("\"\\ude00\"").find("lone low surrogate"), std::string::npos);
  EXPECT_NE(json_error("\"\\ud83d\\u0041\"").find("not followed by a low one"), std::string::npos);
}

TEST(StrictJson, ControlCharacterInStringRefused) {
  EXPECT_NE(json_error("\"a\tb\"").find("control character"), std::string::npos);
  EXPECT_NE(json_error(std::string("\"a\0b\"", 5)).find("control character"), std::string::npos);
}

TEST(StrictJson, InvalidUtf8Refused) {
  for (const char* t : {"\"\xC3\"", "\"\xC0\xAF\"", "\"\xED\xA0\x80\"", "\"\xF5\x80\x80\x80\"", "\"\x80\""}) {
    EXPECT_NE(json_error(t).find("UTF-8"), std::string::npos) << t;
  }
  EXPECT_EQ(JsonValue::parse("\"\xE2\x82\xAC\"", "f").str("s"), "\xE2\x82\xAC");
  EXPECT_NE(json_error("\xEF\xBB\xBF{}").find("byte order mark"), std::string::npos);
}

TEST(StrictJson, DuplicateKeyRefused) {
  EXPECT_NE(json_error("{\"a\": 1,\n \"a\": 2}").find("f.json:2:2: member 'a' appears twice"), std::string::npos);
}

TEST(StrictJson, NestingDepthCapped) {
  EXPECT_NO_THROW(JsonValue::parse(std::string(64, '[') + std::string(64, ']'), "f"));
  EXPECT_NE(json_error(std::string(66, '[') + std::string(66, ']')).find("nesting is deeper than 64"),
            std::string::npos);
  // Far deeper than any stack would take by recursion.
  EXPECT_NE(json_error(std::string(1000000, '[')).find("nesting"), std::string::npos);
}

TEST(StrictJson, TrailingContentRefused) {
  EXPECT_NE(json_error("{} x").find("f.json:1:4: unexpected text after the JSON value"), std::string::npos);
  EXPECT_NE(json_error("{}{}").find("unexpected text after"), std::string::npos);
  EXPECT_NE(json_error("[1] 2").find("unexpected text after"), std::string::npos);
  EXPECT_NO_THROW(JsonValue::parse(" {}\r\n\t ", "f"));
}

TEST(StrictJson, LiteralsAndEmptyInput) {
  EXPECT_NE(json_error("").find("unexpected end of file"), std::string::npos);
  EXPECT_NE(json_error("[tru]").find("f.json:1:2:"), std::string::npos);
  EXPECT_NE(json_error("[truex]").find("f.json:1:"), std::string::npos);
  EXPECT_NE(json_error("[1,]").find("f.json:1:4:"), std::string::npos);
}

TEST_F(SceneTest, MalformedSceneJsonNamesFileLineAndColumn) {
  write("ego.json", "{\n  \"current\": 0x8\n}");
  EXPECT_ERROR_HAS(load(), "ego.json:2:14: malformed number");
}

}  // namespace
}  // namespace dvr
