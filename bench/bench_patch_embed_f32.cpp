// patch_embed_f32 at CLIP ViT-L/14, 336 px (576 patches, K = 588, D = 1024): GFLOP/s and % of the
// measured FMA peak, beside oneDNN's 14 x 14 stride-14 convolution producing the same patch
// features (without the class row and position add, which cost under 0.1 % of the FLOPs). Compare
// the AVX2 variant with oneDNN from a run with DNNL_MAX_CPU_ISA=AVX2.
#include <omp.h>

#include <cstdint>
#include <string>
#include <vector>

#include "bench/bench_onednn.h"
#include "bench/bench_util.h"
#include "kernels/core/cpu_features.h"
#include "kernels/patch/patch_embed_f32.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

constexpr int64_t kSide = 336, kC = 3, kP = 14, kD = 1024;

void fill(std::vector<float>& v, uint32_t seed) {
  uint32_t s = seed * 2654435761u + 1;
  for (float& f : v) {
    s = s * 1664525u + 1013904223u;
    f = static_cast<float>(static_cast<int32_t>(s >> 8) - (1 << 23)) * (1.0f / (1 << 23));
  }
}

struct PatchData {
  std::vector<float> image, w, w_packed, cls, pos, out;
  PatchData() {
    image.resize(kSide * kSide * kC);
    w.resize(kD * kC * kP * kP);
    cls.resize(kD);
    const int64_t rows = 1 + (kSide / kP) * (kSide / kP);
    pos.resize(rows * kD);
    out.resize(rows * kD);
    fill(image, 1);
    fill(w, 2);
    fill(cls, 3);
    fill(pos, 4);
    w_packed.resize(patch_embed_f32_packed_size(kC, kP, kD));
    patch_embed_f32_pack_weights(w.data(), kC, kP, kD, w_packed.data());
  }
};

constexpr double kFlops = 2.0 * (kSide / kP) * (kSide / kP) * (kP * kP * kC) * kD;

void BM_patch_embed_f32(benchmark::State& state, const KernelVariant* kv, int threads) {
  PatchData d;
  const Peak peak = kv->level == Level::avx512 ? Peak::fp32_avx512 : Peak::fp32_avx2;
  measured_peak(peak, threads);
  PatchEmbedF32Args a;
  a.H = a.W = kSide;
  a.C = kC;
  a.patch = kP;
  a.D = kD;
  a.image = d.image.data();
  a.W_packed = d.w_packed.data();
  a.class_embedding = d.cls.data();
  a.position_embedding = d.pos.data();
  a.out = d.out.data();
  std::vector<float> scratch(patch_embed_f32_scratch_bytes(a, threads) / sizeof(float) + 16);
  a.scratch = scratch.data();
  const PatchEmbedF32Fn fn = kv->as<PatchEmbedF32Fn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, kFlops, "GFLOP/s", peak, threads);
}

#if defined(DVR_WITH_ONEDNN)
void BM_onednn_patch_conv(benchmark::State& state, int threads) {
  PatchData d;
  std::vector<float> zero_bias(kD, 0.0f);
  measured_peak(onednn_fp32_peak(), threads);
  omp_set_num_threads(threads);
  OnednnConv conv(kSide, kSide, kC, kD, kP, kP, 0, 1, false, d.image.data(), d.w.data(),
                  zero_bias.data(), d.out.data());
  for (auto _ : state) conv.run();
  set_rate_counters(state, kFlops, "GFLOP/s", onednn_fp32_peak(), threads);
  state.SetLabel(onednn_label());
}
#endif

const bool registered = [] {
  for (int threads : {1, 2}) {
    const std::string suffix = "/clip_l14_336/threads:" + std::to_string(threads);
    for (const KernelVariant& kv : all_kernel_variants()) {
      if (std::string(kv.op) != "patch_embed_f32" || level_is_scalar(kv.level) ||
          kv.profile != Profile::exact || !supports_level(host_cpu_features(), kv.level)) {
        continue;
      }
      benchmark::RegisterBenchmark((std::string("BM_") + kv.name + suffix).c_str(),
                                   BM_patch_embed_f32, &kv, threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    }
#if defined(DVR_WITH_ONEDNN)
    benchmark::RegisterBenchmark(("BM_onednn_patch_conv" + suffix).c_str(), BM_onednn_patch_conv,
                                 threads)
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
#endif
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
