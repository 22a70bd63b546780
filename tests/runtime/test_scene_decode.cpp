// Scene image decoding against images with known pixels: PNG files written here byte by byte
// (stored deflate blocks, so no image or compression library makes them) in every colour type the
// reader accepts, and flat JPEG images written with libjpeg's encoder whose colour must come back
// exactly. The comparison with OpenCV's decoder is test_scene's (built with OpenCV).
#include <gtest/gtest.h>
#include <jpeglib.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "kernels/core/error.h"
#include "runtime/scene.h"

namespace dvr {
namespace {

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/dvr_scene_decode_XXXXXX";
    const char* d = mkdtemp(tmpl);
    if (!d) std::abort();
    path_ = d;
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(f.good()) << path;
}

uint32_t crc32(const std::string& s) {
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : s) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  return c ^ 0xFFFFFFFFu;
}

void put32(std::string* out, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out->push_back(static_cast<char>((v >> s) & 0xFF));
}

void chunk(std::string* png, const char* type, const std::string& data) {
  put32(png, static_cast<uint32_t>(data.size()));
  const std::string body = std::string(type, 4) + data;
  *png += body;
  put32(png, crc32(body));
}

// A zlib stream (RFC 1950) of stored deflate blocks (RFC 1951 3.2.4) holding `raw`.
std::string zlib_stored(const std::string& raw) {
  std::string z = "\x78\x01";
  size_t pos = 0;
  do {
    const size_t n = std::min<size_t>(raw.size() - pos, 65535);
    z.push_back(pos + n == raw.size() ? 1 : 0);
    z.push_back(static_cast<char>(n & 0xFF));
    z.push_back(static_cast<char>(n >> 8));
    z.push_back(static_cast<char>(~n & 0xFF));
    z.push_back(static_cast<char>((~n >> 8) & 0xFF));
    z.append(raw, pos, n);
    pos += n;
  } while (pos < raw.size());
  uint32_t a = 1, b = 0;
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  put32(&z, (b << 16) | a);
  return z;
}

// An 8-bit PNG of colour type `colour` with the samples `samples` (row-major, interleaved), rows
// filtered alternately with filter 0 (none) and 1 (sub); `palette` is the PLTE data for type 3.
std::string make_png(int w, int h, int colour, const std::vector<uint8_t>& samples,
                     const std::string& palette = "") {
  const int ch = colour == 2 ? 3 : colour == 4 ? 2 : colour == 6 ? 4 : 1;
  std::string png = "\x89PNG\r\n\x1a\n";
  std::string ihdr;
  put32(&ihdr, static_cast<uint32_t>(w));
  put32(&ihdr, static_cast<uint32_t>(h));
  ihdr += std::string{8, static_cast<char>(colour), 0, 0, 0};
  chunk(&png, "IHDR", ihdr);
  if (!palette.empty()) chunk(&png, "PLTE", palette);
  std::string raw;
  const size_t stride = static_cast<size_t>(w * ch);
  for (int y = 0; y < h; ++y) {
    const uint8_t* row = samples.data() + static_cast<size_t>(y) * stride;
    const bool sub = y % 2 == 1;
    raw.push_back(sub ? 1 : 0);
    for (size_t i = 0; i < stride; ++i)
      raw.push_back(
          static_cast<char>(sub && i >= static_cast<size_t>(ch) ? row[i] - row[i - ch] : row[i]));
  }
  chunk(&png, "IDAT", zlib_stored(raw));
  chunk(&png, "IEND", "");
  return png;
}

constexpr int kW = 13, kH = 7;

std::vector<uint8_t> samples(int ch, uint32_t seed) {
  std::vector<uint8_t> s(static_cast<size_t>(kW * kH * ch));
  for (size_t i = 0; i < s.size(); ++i)
    s[i] = static_cast<uint8_t>((i * 37 + seed * 101 + (i >> 3)) & 0xFF);
  return s;
}

TEST(SceneDecode, PngRgbExact) {
  TempDir dir;
  const std::vector<uint8_t> rgb = samples(3, 1);
  write_file(dir.file("a.png"), make_png(kW, kH, 2, rgb));
  const SceneImage img = read_scene_image(dir.file("a.png"), SceneImageKind::camera, kW, kH);
  EXPECT_EQ(img.channels, 3);
  EXPECT_EQ(img.pixels, rgb);
}

TEST(SceneDecode, PngGreyIsReplicated) {
  TempDir dir;
  const std::vector<uint8_t> g = samples(1, 2);
  write_file(dir.file("a.png"), make_png(kW, kH, 0, g));
  const SceneImage img = read_scene_image(dir.file("a.png"), SceneImageKind::camera, kW, kH);
  ASSERT_EQ(img.pixels.size(), g.size() * 3);
  for (size_t i = 0; i < g.size(); ++i)
    for (size_t c = 0; c < 3; ++c) ASSERT_EQ(img.pixels[3 * i + c], g[i]) << "pixel " << i;
}

TEST(SceneDecode, PngAlphaIsDropped) {
  TempDir dir;
  const std::vector<uint8_t> rgba = samples(4, 3), ga = samples(2, 4);
  write_file(dir.file("rgba.png"), make_png(kW, kH, 6, rgba));
  write_file(dir.file("ga.png"), make_png(kW, kH, 4, ga));
  const SceneImage a = read_scene_image(dir.file("rgba.png"), SceneImageKind::camera, kW, kH);
  const SceneImage b = read_scene_image(dir.file("ga.png"), SceneImageKind::camera, kW, kH);
  ASSERT_EQ(a.pixels.size(), static_cast<size_t>(kW * kH * 3));
  ASSERT_EQ(b.pixels.size(), static_cast<size_t>(kW * kH * 3));
  for (size_t i = 0; i < static_cast<size_t>(kW * kH); ++i)
    for (size_t c = 0; c < 3; ++c) {
      ASSERT_EQ(a.pixels[3 * i + c], rgba[4 * i + c]) << "pixel " << i;
      ASSERT_EQ(b.pixels[3 * i + c], ga[2 * i]) << "pixel " << i;
    }
}

TEST(SceneDecode, PngPaletteIsExpanded) {
  TempDir dir;
  std::string palette;
  for (int i = 0; i < 20; ++i)
    palette += std::string{static_cast<char>(i * 12), static_cast<char>(255 - i),
                           static_cast<char>(i * 7 + 3)};
  std::vector<uint8_t> idx(static_cast<size_t>(kW * kH));
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<uint8_t>((i * 7) % 20);
  // Sub filtering of indices is still byte-wise: make_png applies it to the index bytes.
  write_file(dir.file("p.png"), make_png(kW, kH, 3, idx, palette));
  const SceneImage img = read_scene_image(dir.file("p.png"), SceneImageKind::camera, kW, kH);
  ASSERT_EQ(img.pixels.size(), idx.size() * 3);
  for (size_t i = 0; i < idx.size(); ++i)
    for (size_t c = 0; c < 3; ++c)
      ASSERT_EQ(img.pixels[3 * i + c], static_cast<uint8_t>(palette[3 * idx[i] + c]))
          << "pixel " << i;
}

TEST(SceneDecode, MaskFromTheFirstChannel) {
  TempDir dir;
  std::vector<uint8_t> g(static_cast<size_t>(kW * kH)), rgb(g.size() * 3);
  for (size_t i = 0; i < g.size(); ++i) {
    g[i] = static_cast<uint8_t>((i * 29) & 0xFF);
    rgb[3 * i] = g[i];
    rgb[3 * i + 1] = static_cast<uint8_t>(255 - g[i]);
    rgb[3 * i + 2] = 255;
  }
  write_file(dir.file("g.png"), make_png(kW, kH, 0, g));
  write_file(dir.file("rgb.png"), make_png(kW, kH, 2, rgb));
  for (const char* name : {"g.png", "rgb.png"}) {
    const SceneImage m = read_scene_image(dir.file(name), SceneImageKind::mask);
    EXPECT_EQ(m.channels, 1);
    EXPECT_EQ(m.width, kW);
    EXPECT_EQ(m.height, kH);
    ASSERT_EQ(m.pixels.size(), g.size()) << name;
    for (size_t i = 0; i < g.size(); ++i)
      ASSERT_EQ(m.pixels[i], g[i] > 127 ? 1 : 0) << name << " pixel " << i;
  }
}

// A baseline JPEG of w x h pixels all of grey level `v`, with `components` (1 or 3) at quality 100:
// every block is DC only, so the decoder must give `v` back exactly.
std::string flat_jpeg(int w, int h, int components, uint8_t v) {
  jpeg_compress_struct c;
  jpeg_error_mgr err;
  c.err = jpeg_std_error(&err);
  jpeg_create_compress(&c);
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&c, &buf, &size);
  c.image_width = static_cast<JDIMENSION>(w);
  c.image_height = static_cast<JDIMENSION>(h);
  c.input_components = components;
  c.in_color_space = components == 3 ? JCS_RGB : JCS_GRAYSCALE;
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, 100, TRUE);
  jpeg_start_compress(&c, TRUE);
  std::vector<uint8_t> row(static_cast<size_t>(w * components), v);
  while (c.next_scanline < c.image_height) {
    JSAMPROW r[1] = {row.data()};
    jpeg_write_scanlines(&c, r, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  std::string out(reinterpret_cast<const char*>(buf), size);
  std::free(buf);
  return out;
}

TEST(SceneDecode, JpegFlatGreyExact) {
  TempDir dir;
  for (int comps : {1, 3})
    for (int v : {0, 37, 128, 200, 255}) {
      const std::string name =
          dir.file("f" + std::to_string(comps) + "_" + std::to_string(v) + ".jpg");
      write_file(name, flat_jpeg(21, 10, comps, static_cast<uint8_t>(v)));
      const SceneImage img = read_scene_image(name, SceneImageKind::camera, 21, 10);
      ASSERT_EQ(img.pixels.size(), static_cast<size_t>(21 * 10 * 3));
      for (size_t i = 0; i < img.pixels.size(); ++i)
        ASSERT_EQ(img.pixels[i], v) << comps << " components, level " << v << ", byte " << i;
    }
}

TEST(SceneDecode, ErrorsNameTheFile) {
  TempDir dir;
  std::string png = make_png(kW, kH, 2, samples(3, 5));
  png[png.size() - 20] = static_cast<char>(png[png.size() - 20] ^ 1);  // the Adler-32 or data
  write_file(dir.file("bad.png"), png);
  try {
    read_scene_image(dir.file("bad.png"), SceneImageKind::camera, kW, kH);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.png"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
  }
}

// A file whose structure passes the checks but that libjpeg refuses (a component's quantisation
// table is never defined): the library's error comes back as a one-line dvr::Error.
TEST(SceneDecode, LibraryErrorBecomesError) {
  TempDir dir;
  std::string jpg = flat_jpeg(16, 8, 3, 90);
  const size_t sof = jpg.find("\xFF\xC0");
  ASSERT_NE(sof, std::string::npos);
  jpg[sof + 12] = 3;  // the first component's Tq
  write_file(dir.file("q.jpg"), jpg);
  std::string msg;
  try {
    read_scene_image(dir.file("q.jpg"), SceneImageKind::camera, 16, 8);
  } catch (const Error& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("q.jpg: cannot decode the image (libjpeg: "), std::string::npos) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
}

}  // namespace
}  // namespace dvr
