// Camera pixel formats: the scalar NV12 converter follows the BT.601 formula (known pixels worked
// out by hand), every SIMD row converter and image_to_rgb variant equals the scalar reference bit
// for bit, image_view_error refuses every malformed view, and resize_normalize over a bound view
// equals resize_normalize over the packed RGB image the view converts to, for every variant and
// thread count.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "kernels/core/cpu_features.h"
#include "kernels/image/pixel_format.h"
#include "kernels/image/resize_normalize.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct RowVariant {
  const char* name;
  Level level;
  Nv12RowFn nv12;
  BgrRowFn bgr;
};

// The SIMD row converters this machine can run (they are not registry ops: each resize_normalize
// and image_to_rgb variant calls its own ISA's).
std::vector<RowVariant> simd_row_variants() {
  std::vector<RowVariant> all = {
#if defined(__x86_64__)
    {"avx2", Level::avx2, nv12_row_to_rgb_avx2, bgr_row_to_rgb_avx2},
#else
    {"neon", Level::neon, nv12_row_to_rgb_neon, bgr_row_to_rgb_neon},
#endif
  };
  std::vector<RowVariant> out;
  for (const RowVariant& v : all)
    if (supports_level(host_cpu_features(), v.level)) out.push_back(v);
  return out;
}

std::vector<int32_t> row_widths() {
  std::vector<int32_t> w;
  for (int32_t i = 1; i <= 70; ++i) w.push_back(i);
  for (int32_t i : {127, 128, 129, 255, 704, 1600, 1921}) w.push_back(i);
  return w;
}

// Byte patterns: random, the extremes and the limited-range ends.
enum class Fill { random, zeros, ones, y16, y235, uv0, uv255 };
const Fill kFills[] = {Fill::random, Fill::zeros, Fill::ones, Fill::y16,
                       Fill::y235,   Fill::uv0,   Fill::uv255};

void fill(std::vector<uint8_t>& b, Fill f, bool chroma, std::mt19937& rng) {
  for (size_t i = 0; i < b.size(); ++i) {
    uint8_t v = static_cast<uint8_t>(rng() & 0xff);
    switch (f) {
      case Fill::random:
        break;
      case Fill::zeros:
        v = 0;
        break;
      case Fill::ones:
        v = 255;
        break;
      case Fill::y16:
        v = chroma ? v : 16;
        break;
      case Fill::y235:
        v = chroma ? v : 235;
        break;
      case Fill::uv0:
        v = chroma ? 0 : v;
        break;
      case Fill::uv255:
        v = chroma ? 255 : v;
        break;
    }
    b[i] = v;
  }
}

// The output of a row converter with guard bytes on both sides, which must stay untouched.
constexpr size_t kGuard = 64;
constexpr uint8_t kGuardByte = 0xa5;

void expect_guards(const std::vector<uint8_t>& out, size_t n, const std::string& what) {
  for (size_t i = 0; i < kGuard; ++i) {
    ASSERT_EQ(out[i], kGuardByte) << what << ": written before the row";
    ASSERT_EQ(out[kGuard + n + i], kGuardByte) << what << ": written past the row";
  }
}

TEST(PixelFormat, Nv12ScalarMatchesHandComputedPixels) {
  struct Case {
    uint8_t y, u, v, r, g, b;
  };
  // c = Y - 16, d = U - 128, e = V - 128; each value worked out from the formula by hand:
  //   Y 235, U = V = 128: 298 * 219 + 128 = 65390, >> 8 = 255             -> 255, 255, 255
  //   Y 16:               128 >> 8 = 0                                    -> 0, 0, 0
  //   Y 0:                (-4768 + 128) >> 8 = -19, clamped               -> 0, 0, 0
  //   Y 126:              298 * 110 + 128 = 32908, >> 8 = 128             -> 128, 128, 128
  //   Y 81, U 90, V 240:  c 65, d -38, e 112; 298 c = 19370
  //                       R (19370 + 45808 + 128) >> 8 = 255; G (19370 + 3800 - 23296 + 128) >> 8
  //                       = 0; B (19370 - 19608 + 128) >> 8 = -1 -> 0  -> 255, 0, 0
  //   Y 145, U 54, V 34:  c 129, d -74, e -94; 298 c = 38442
  //                       R (38442 - 38446 + 128) >> 8 = 0; G (38442 + 7400 + 19552 + 128) >> 8
  //                       = 255; B (38442 - 38184 + 128) >> 8 = 1     -> 0, 255, 1
  //   Y 100, U 150, V 100: c 84, d 22, e -28; 298 c = 25032
  //                       R (25032 - 11452 + 128) >> 8 = 13708 >> 8 = 53
  //                       G (25032 - 2200 + 5824 + 128) >> 8 = 28784 >> 8 = 112
  //                       B (25032 + 11352 + 128) >> 8 = 36512 >> 8 = 142 -> 53, 112, 142
  const Case cases[] = {{235, 128, 128, 255, 255, 255}, {16, 128, 128, 0, 0, 0},
                        {0, 128, 128, 0, 0, 0},         {126, 128, 128, 128, 128, 128},
                        {81, 90, 240, 255, 0, 0},       {145, 54, 34, 0, 255, 1},
                        {100, 150, 100, 53, 112, 142}};
  for (const Case& k : cases) {
    const uint8_t y[1] = {k.y}, uv[2] = {k.u, k.v};
    uint8_t out[3] = {7, 7, 7};
    nv12_row_to_rgb_scalar(y, uv, 1, out);
    EXPECT_EQ(out[0], k.r) << "Y=" << int(k.y) << " U=" << int(k.u) << " V=" << int(k.v);
    EXPECT_EQ(out[1], k.g) << "Y=" << int(k.y) << " U=" << int(k.u) << " V=" << int(k.v);
    EXPECT_EQ(out[2], k.b) << "Y=" << int(k.y) << " U=" << int(k.u) << " V=" << int(k.v);
  }
  // Chroma addressing: pixels 0 and 1 share pair 0, pixel 2 (the odd width's last) uses pair 1.
  // Y 81 with U = V = 128: (298 * 65 + 128) >> 8 = 19498 >> 8 = 76.
  const uint8_t y[3] = {235, 81, 81}, uv[4] = {128, 128, 90, 240};
  uint8_t out[9] = {};
  nv12_row_to_rgb_scalar(y, uv, 3, out);
  const uint8_t want[9] = {255, 255, 255, 76, 76, 76, 255, 0, 0};
  for (int i = 0; i < 9; ++i) EXPECT_EQ(out[i], want[i]) << i;
}

TEST(PixelFormat, BgrScalarSwapsTheOuterBytes) {
  const uint8_t bgr[6] = {1, 2, 3, 4, 5, 6};
  uint8_t out[6] = {};
  bgr_row_to_rgb_scalar(bgr, 2, out);
  const uint8_t want[6] = {3, 2, 1, 6, 5, 4};
  for (int i = 0; i < 6; ++i) EXPECT_EQ(out[i], want[i]) << i;
}

TEST(PixelFormat, SimdRowConvertersMatchScalarBitForBit) {
  const std::vector<RowVariant> variants = simd_row_variants();
  ASSERT_FALSE(variants.empty());  // the baseline of both targets includes a SIMD level
  std::mt19937 rng(11);
  for (const RowVariant& v : variants) {
    for (int32_t w : row_widths()) {
      for (Fill f : kFills) {
        const size_t n = static_cast<size_t>(w) * 3;
        // Inputs sized exactly (a sanitizer build catches reads past them).
        std::vector<uint8_t> y(static_cast<size_t>(w)), uv(static_cast<size_t>((w + 1) / 2 * 2));
        std::vector<uint8_t> bgr(n);
        fill(y, f, false, rng);
        fill(uv, f, true, rng);
        fill(bgr, f, false, rng);
        std::vector<uint8_t> want(n + 2 * kGuard, kGuardByte), got(want);
        const std::string what = std::string(v.name) + " w=" + std::to_string(w) +
                                 " fill=" + std::to_string(static_cast<int>(f));
        nv12_row_to_rgb_scalar(y.data(), uv.data(), w, want.data() + kGuard);
        v.nv12(y.data(), uv.data(), w, got.data() + kGuard);
        expect_guards(got, n, "nv12 " + what);
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size()), 0) << "nv12 " << what;
        bgr_row_to_rgb_scalar(bgr.data(), w, want.data() + kGuard);
        v.bgr(bgr.data(), w, got.data() + kGuard);
        expect_guards(got, n, "bgr " + what);
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size()), 0) << "bgr " << what;
      }
    }
  }
}

// Every (Y, U, V) byte triple (under emulation every fifth U, 0 and 255 included): the SIMD
// converters against the scalar one, rows of 256 chroma pairs (V = 0 .. 255) of two Y values each.
TEST(PixelFormat, SimdNv12MatchesScalarOnEveryByteTriple) {
#if defined(DVR_TEST_EMULATED)
  const int u_step = 5;
#else
  const int u_step = 1;
#endif
  const int32_t w = 512;
  std::vector<uint8_t> y(w), uv(w), want(3 * w), got(3 * w);
  for (const RowVariant& v : simd_row_variants()) {
    for (int yy = 0; yy < 256; yy += 2) {
      for (int u = 0; u < 256; u += u_step) {
        for (int x = 0; x < w; ++x) y[x] = static_cast<uint8_t>(yy + (x & 1));
        for (int k = 0; k < w / 2; ++k) {
          uv[2 * k] = static_cast<uint8_t>(u);
          uv[2 * k + 1] = static_cast<uint8_t>(k);
        }
        nv12_row_to_rgb_scalar(y.data(), uv.data(), w, want.data());
        v.nv12(y.data(), uv.data(), w, got.data());
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size()), 0)
            << v.name << " Y=" << yy << " U=" << u;
      }
    }
  }
}

// A view with every row padded: stride and uv_stride larger than needed, the padding garbage.
struct ViewImage {
  PixelFormat format;
  int32_t h, w;
  std::vector<uint8_t> plane, chroma;
  ImageView view;
  ViewImage(PixelFormat f, int32_t h_, int32_t w_, int32_t pad, std::mt19937& rng)
      : format(f), h(h_), w(w_) {
    if (f == PixelFormat::nv12) {
      view.stride = w + pad;
      view.uv_stride = (w + 1) / 2 * 2 + pad + 2;
      plane.resize(static_cast<size_t>(view.stride * h));
      chroma.resize(static_cast<size_t>(view.uv_stride * ((h + 1) / 2)));
    } else {
      view.stride = 3 * w + pad;
      plane.resize(static_cast<size_t>(view.stride * h));
    }
    for (uint8_t& b : plane) b = static_cast<uint8_t>(rng() & 0xff);
    for (uint8_t& b : chroma) b = static_cast<uint8_t>(rng() & 0xff);
    view.format = f;
    view.data = plane.data();
    view.uv = chroma.empty() ? nullptr : chroma.data();
  }
};

// The test's own conversion, pixel by pixel from the planes: the formula with floor division
// (the arithmetic shift of the header) and the byte swap.
std::vector<uint8_t> to_rgb_by_hand(const ViewImage& im) {
  std::vector<uint8_t> out(static_cast<size_t>(im.h) * im.w * 3);
  auto clamp = [](double v) { return static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v)); };
  for (int32_t yy = 0; yy < im.h; ++yy) {
    for (int32_t x = 0; x < im.w; ++x) {
      uint8_t* o = &out[(static_cast<size_t>(yy) * im.w + x) * 3];
      const uint8_t* row = im.view.data + yy * im.view.stride;
      if (im.format == PixelFormat::rgb) {
        for (int c = 0; c < 3; ++c) o[c] = row[3 * x + c];
      } else if (im.format == PixelFormat::bgr) {
        for (int c = 0; c < 3; ++c) o[c] = row[3 * x + 2 - c];
      } else {
        const double c = row[x] - 16.0;
        const uint8_t* p = im.view.uv + (yy / 2) * im.view.uv_stride + (x / 2) * 2;
        const double d = p[0] - 128.0, e = p[1] - 128.0;
        o[0] = clamp(std::floor((298 * c + 409 * e + 128) / 256));
        o[1] = clamp(std::floor((298 * c - 100 * d - 208 * e + 128) / 256));
        o[2] = clamp(std::floor((298 * c + 516 * d + 128) / 256));
      }
    }
  }
  return out;
}

std::vector<uint8_t> to_rgb(ImageToRgbFn fn, const ViewImage& im) {
  std::vector<uint8_t> out(static_cast<size_t>(im.h) * im.w * 3 + kGuard, kGuardByte);
  fn(im.view, im.h, im.w, out.data());
  for (size_t i = out.size() - kGuard; i < out.size(); ++i) EXPECT_EQ(out[i], kGuardByte);
  out.resize(out.size() - kGuard);
  return out;
}

const PixelFormat kFormats[] = {PixelFormat::rgb, PixelFormat::bgr, PixelFormat::nv12};

std::string format_name(PixelFormat f) {
  return f == PixelFormat::rgb ? "rgb" : (f == PixelFormat::bgr ? "bgr" : "nv12");
}

TEST(PixelFormat, ImageToRgbScalarFollowsTheFormula) {
  std::mt19937 rng(3);
  for (PixelFormat f : kFormats) {
    for (auto [h, w] : {std::pair{1, 1}, {2, 2}, {3, 5}, {4, 7}, {7, 4}, {9, 33}}) {
      const ViewImage im(f, h, w, 5, rng);
      ASSERT_EQ(to_rgb(image_to_rgb_scalar, im), to_rgb_by_hand(im))
          << format_name(f) << " " << h << "x" << w;
    }
  }
}

TEST(PixelFormat, ImageToRgbEveryVariantMatchesScalar) {
  const std::vector<KernelVariant> variants = host_exact_variants("image_to_rgb");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  ASSERT_GE(variants.size(), 2u);
  std::mt19937 rng(4);
  for (PixelFormat f : kFormats) {
    for (auto [h, w] : {std::pair{1, 1}, {2, 17}, {3, 31}, {5, 64}, {6, 70}, {11, 129}}) {
      const ViewImage im(f, h, w, 7, rng);
      const std::vector<uint8_t> want = to_rgb(image_to_rgb_scalar, im);
      for (const KernelVariant& v : variants)
        ASSERT_EQ(to_rgb(v.as<ImageToRgbFn>(), im), want)
            << v.name << " " << format_name(f) << " " << h << "x" << w;
    }
  }
}

TEST(PixelFormat, ImageViewErrorRefusesEachProblem) {
  const uint8_t bytes[64] = {};
  ImageView rgb;
  rgb.data = bytes;
  rgb.stride = 12;
  EXPECT_EQ(image_view_error(rgb, 2, 4), nullptr);
  ImageView bgr = rgb;
  bgr.format = PixelFormat::bgr;
  EXPECT_EQ(image_view_error(bgr, 2, 4), nullptr);
  ImageView nv12;
  nv12.format = PixelFormat::nv12;
  nv12.data = bytes;
  nv12.stride = 5;
  nv12.uv = bytes;
  nv12.uv_stride = 6;  // 2 * ceil(5 / 2)
  EXPECT_EQ(image_view_error(nv12, 3, 5), nullptr);

  auto refused = [](const ImageView& v, int64_t h, int64_t w, const char* word) {
    const char* e = image_view_error(v, h, w);
    ASSERT_NE(e, nullptr) << word;
    EXPECT_NE(std::string(e).find(word), std::string::npos) << e;
    EXPECT_EQ(std::string(e).find('\n'), std::string::npos) << e;
  };
  refused(rgb, 0, 4, "size");
  refused(rgb, 2, -1, "size");
  ImageView v = rgb;
  v.data = nullptr;
  refused(v, 2, 4, "data");
  v = rgb;
  v.stride = 11;
  refused(v, 2, 4, "stride");
  v = bgr;
  v.stride = -12;
  refused(v, 2, 4, "stride");
  v = rgb;
  v.format = static_cast<PixelFormat>(3);
  refused(v, 2, 4, "format");
  v = nv12;
  v.data = nullptr;
  refused(v, 3, 5, "data");
  v = nv12;
  v.stride = 4;
  refused(v, 3, 5, "Y plane stride");
  v = nv12;
  v.uv = nullptr;
  refused(v, 3, 5, "chroma");
  v = nv12;
  v.uv_stride = 5;
  refused(v, 3, 5, "UV plane stride");
}

struct Size {
  int32_t in_h, in_w, out_h, out_w;
};

const float kMean[3] = {123.675f, 116.28f, 103.53f};
const float kStd[3] = {58.395f, 57.12f, 57.375f};

std::vector<float> resize(ResizeNormalizeFn fn, const Size& s, const uint8_t* image,
                          const ImageView* view, int nth) {
  std::vector<float> out(static_cast<size_t>(s.out_h) * s.out_w * 3, -7.25f);
  std::vector<float> scratch(resize_normalize_scratch_bytes(s.in_w, s.out_w, nth) / sizeof(float));
  ResizeNormalizeArgs a;
  a.image = image;
  a.in_h = s.in_h;
  a.in_w = s.in_w;
  a.out_h = s.out_h;
  a.out_w = s.out_w;
  a.mean = kMean;
  a.stddev = kStd;
  a.out = out.data();
  a.scratch = scratch.data();
  a.view = view;
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
  return out;
}

TEST(PixelFormat, ResizeOverAViewEqualsResizeOverItsRgbImage) {
  const std::vector<KernelVariant> variants = host_exact_variants("resize_normalize");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  std::vector<Size> sizes = {{1, 1, 1, 1},   {2, 2, 3, 9},   {5, 7, 13, 17},  {9, 3, 4, 11},
                             {17, 29, 7, 5}, {6, 10, 6, 10}, {32, 64, 16, 40}};
#if !defined(DVR_TEST_EMULATED)
  sizes.push_back({90, 161, 26, 71});
#endif
  std::mt19937 rng(21);
  for (PixelFormat f : kFormats) {
    for (const Size& s : sizes) {
      const ViewImage im(f, s.in_h, s.in_w, 9, rng);
      const std::vector<uint8_t> rgb = to_rgb(image_to_rgb_scalar, im);
      const std::vector<float> want = resize(resize_normalize_scalar, s, rgb.data(), nullptr, 1);
      // args.image holds another image: a kernel that read it instead of the view would differ.
      std::vector<uint8_t> decoy(rgb.size());
      for (size_t i = 0; i < decoy.size(); ++i) decoy[i] = static_cast<uint8_t>(rgb[i] ^ 0x5a);
      for (const KernelVariant& v : variants) {
        for (int nth : {1, 2, 3}) {
          const std::vector<float> got =
              resize(v.as<ResizeNormalizeFn>(), s, decoy.data(), &im.view, nth);
          ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0)
              << v.name << " " << format_name(f) << " " << s.in_h << "x" << s.in_w << " -> "
              << s.out_h << "x" << s.out_w << " threads=" << nth;
        }
      }
    }
  }
}

TEST(PixelFormat, ResizeReadsArgsImageWhenTheViewIsUnbound) {
  const Size s = {5, 7, 13, 17};
  std::vector<uint8_t> image(static_cast<size_t>(s.in_h) * s.in_w * 3);
  std::mt19937 rng(8);
  for (uint8_t& b : image) b = static_cast<uint8_t>(rng() & 0xff);
  const std::vector<float> want = resize(resize_normalize_scalar, s, image.data(), nullptr, 1);
  ImageView unbound;
  unbound.format = PixelFormat::nv12;  // ignored: data is null
  for (const KernelVariant& v : host_exact_variants("resize_normalize")) {
    const std::vector<float> got = resize(v.as<ResizeNormalizeFn>(), s, image.data(), &unbound, 2);
    ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0) << v.name;
  }
}

}  // namespace
}  // namespace dvr
