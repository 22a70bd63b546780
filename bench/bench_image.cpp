// Camera preprocessing by pixel format: resize_normalize (one thread) over a full-size camera
// image of the rig (1920 x 1080) to 704 x 256, from the packed RGB arena image and from bound views
// (rgb with a padded stride, bgr, nv12; bgr and nv12 rows converted on the fly), per variant; and
// image_to_rgb, the whole-image conversion, per format and variant. The ratio of a format's time
// to the packed RGB time of the same variant is the cost of reading the camera's buffer in place.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <string>
#include <vector>

#include "kernels/image/pixel_format.h"
#include "kernels/image/resize_normalize.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

constexpr int32_t kInH = 1080, kInW = 1920, kOutH = 256, kOutW = 704;

// The source: "packed" (args.image, no view) or a view of the given format.
enum class Source { packed, rgb, bgr, nv12 };

const char* source_name(Source s) {
  switch (s) {
    case Source::packed:
      return "rgb_packed";
    case Source::rgb:
      return "rgb_strided";
    case Source::bgr:
      return "bgr";
    case Source::nv12:
      return "nv12";
  }
  return "?";
}

struct Camera {
  std::vector<uint8_t> packed, plane, chroma;
  ImageView view;
  explicit Camera(Source s) {
    packed.resize(static_cast<size_t>(kInH) * kInW * 3);
    for (size_t i = 0; i < packed.size(); ++i)
      packed[i] = static_cast<uint8_t>(i * 131 + (i >> 10));
    if (s == Source::packed) return;
    const int64_t pad = 64;
    if (s == Source::nv12) {
      view.format = PixelFormat::nv12;
      view.stride = kInW + pad;
      view.uv_stride = kInW + pad;
      plane.resize(static_cast<size_t>(view.stride * kInH));
      chroma.resize(static_cast<size_t>(view.uv_stride * ((kInH + 1) / 2)));
    } else {
      view.format = s == Source::bgr ? PixelFormat::bgr : PixelFormat::rgb;
      view.stride = 3 * kInW + pad;
      plane.resize(static_cast<size_t>(view.stride * kInH));
    }
    for (size_t i = 0; i < plane.size(); ++i) plane[i] = static_cast<uint8_t>(i * 131 + (i >> 10));
    for (size_t i = 0; i < chroma.size(); ++i) chroma[i] = static_cast<uint8_t>(i * 37 + (i >> 9));
    view.data = plane.data();
    view.uv = chroma.empty() ? nullptr : chroma.data();
  }
};

void BM_resize_normalize(benchmark::State& state, const KernelVariant* v, Source s) {
  const Camera cam(s);
  const float mean[3] = {123.675f, 116.28f, 103.53f}, stddev[3] = {58.395f, 57.12f, 57.375f};
  std::vector<float> out(static_cast<size_t>(kOutH) * kOutW * 3);
  std::vector<float> scratch(resize_normalize_scratch_bytes(kInW, kOutW, 1) / sizeof(float));
  ResizeNormalizeArgs a;
  a.image = cam.packed.data();
  a.in_h = kInH;
  a.in_w = kInW;
  a.out_h = kOutH;
  a.out_w = kOutW;
  a.mean = mean;
  a.stddev = stddev;
  a.out = out.data();
  a.scratch = scratch.data();
  a.view = s == Source::packed ? nullptr : &cam.view;
  for (auto _ : state) {
    v->as<ResizeNormalizeFn>()(a, {0, 1});
    benchmark::ClobberMemory();
  }
  state.counters["Gvalue/s"] = benchmark::Counter(
      static_cast<double>(out.size()) * static_cast<double>(state.iterations()) * 1e-9,
      benchmark::Counter::kIsRate);
}

void BM_image_to_rgb(benchmark::State& state, const KernelVariant* v, Source s) {
  const Camera cam(s);
  std::vector<uint8_t> out(static_cast<size_t>(kInH) * kInW * 3);
  for (auto _ : state) {
    v->as<ImageToRgbFn>()(cam.view, kInH, kInW, out.data());
    benchmark::ClobberMemory();
  }
  state.counters["Mpixel/s"] = benchmark::Counter(
      static_cast<double>(kInH) * kInW * static_cast<double>(state.iterations()) * 1e-6,
      benchmark::Counter::kIsRate);
}

const bool registered = [] {
  static const std::vector<KernelVariant> resizes = host_exact_variants("resize_normalize");
  for (const KernelVariant& v : resizes)
    for (Source s : {Source::packed, Source::rgb, Source::bgr, Source::nv12})
      benchmark::RegisterBenchmark(
          (std::string("BM_resize_normalize/") + source_name(s) + "/" + v.name).c_str(),
          BM_resize_normalize, &v, s)
          ->Unit(benchmark::kMillisecond);
  static const std::vector<KernelVariant> converts = host_exact_variants("image_to_rgb");
  for (const KernelVariant& v : converts)
    for (Source s : {Source::rgb, Source::bgr, Source::nv12})
      benchmark::RegisterBenchmark(
          (std::string("BM_image_to_rgb/") + source_name(s) + "/" + v.name).c_str(),
          BM_image_to_rgb, &v, s)
          ->Unit(benchmark::kMillisecond);
  return true;
}();

}  // namespace
}  // namespace dvr

BENCHMARK_MAIN();
