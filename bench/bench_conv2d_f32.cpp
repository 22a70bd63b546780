// conv2d_f32 (NHWC, bias + ReLU), ours beside oneDNN's convolution on the backbone's shapes, one
// image: GFLOP/s and % of the measured FMA peak of the ISA each uses. As in bench_gemm_f32, compare
// conv2d_f32_avx2 with oneDNN from a run with DNNL_MAX_CPU_ISA=AVX2 and conv2d_f32_avx512 with an
// unrestricted oneDNN. oneDNN gets NHWC activations too and its preferred weight layout.
#include <omp.h>

#include <cstdint>
#include <string>
#include <vector>

#include "bench/bench_onednn.h"
#include "bench/bench_util.h"
#include "kernels/conv/conv2d_f32.h"
#include "kernels/core/cpu_features.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

struct ConvShape {
  const char* name;
  int64_t H, W, C_in, C_out, K, stride, pad, groups;
};

struct ConvData {
  std::vector<float> x, w_oihw, w_packed, bias, y;
  Conv2dF32Args args;
};

void fill(std::vector<float>& v, uint32_t seed) {
  uint32_t s = seed * 2654435761u + 1;
  for (float& f : v) {
    s = s * 1664525u + 1013904223u;
    f = static_cast<float>(static_cast<int32_t>(s >> 8) - (1 << 23)) * (1.0f / (1 << 23));
  }
}

ConvData make_data(const ConvShape& s) {
  ConvData d;
  Conv2dF32Args& a = d.args;
  a.H = s.H;
  a.W = s.W;
  a.C_in = s.C_in;
  a.C_out = s.C_out;
  a.KH = a.KW = s.K;
  a.stride_h = a.stride_w = s.stride;
  a.pad_h = a.pad_w = s.pad;
  a.groups = s.groups;
  a.act = GemmAct::relu;
  d.x.resize(s.H * s.W * s.C_in);
  d.w_oihw.resize(s.C_out * (s.C_in / s.groups) * s.K * s.K);
  d.bias.resize(s.C_out);
  d.y.resize(conv2d_f32_out_h(a) * conv2d_f32_out_w(a) * s.C_out);
  fill(d.x, 1);
  fill(d.w_oihw, 2);
  fill(d.bias, 3);
  d.w_packed.resize(conv2d_f32_packed_size(s.C_in, s.C_out, s.K, s.K, s.groups));
  conv2d_f32_pack_weights(d.w_oihw.data(), s.C_in, s.C_out, s.K, s.K, s.groups, d.w_packed.data());
  a.input = d.x.data();
  a.weights = d.w_packed.data();
  a.bias = d.bias.data();
  a.output = d.y.data();
  return d;
}

double conv_flops(const ConvShape& s, const Conv2dF32Args& a) {
  return 2.0 * conv2d_f32_out_h(a) * conv2d_f32_out_w(a) * s.C_out * (s.C_in / s.groups) * s.K *
         s.K;
}

void BM_conv2d_f32(benchmark::State& state, const KernelVariant* kv, ConvShape s, int threads) {
  ConvData d = make_data(s);
  const Peak peak = kv->level == Level::avx512 ? Peak::fp32_avx512 : Peak::fp32_avx2;
  measured_peak(peak, threads);
  std::vector<float> scratch(conv2d_f32_scratch_bytes(d.args, threads) / sizeof(float) + 16);
  d.args.scratch = scratch.data();
  const Conv2dF32Fn fn = kv->as<Conv2dF32Fn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(d.args, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, conv_flops(s, d.args), "GFLOP/s", peak, threads);
}

#if defined(DVR_WITH_ONEDNN)
void BM_onednn_conv(benchmark::State& state, ConvShape s, int threads) {
  ConvData d = make_data(s);
  measured_peak(onednn_fp32_peak(), threads);
  omp_set_num_threads(threads);
  OnednnConv conv(s.H, s.W, s.C_in, s.C_out, s.K, s.stride, s.pad, s.groups, true, d.x.data(),
                  d.w_oihw.data(), d.bias.data(), d.y.data());
  for (auto _ : state) conv.run();
  set_rate_counters(state, conv_flops(s, d.args), "GFLOP/s", onednn_fp32_peak(), threads);
  state.SetLabel(onednn_label());
}
#endif

const bool registered = [] {
  const std::vector<ConvShape> shapes = {
      {"3x3_256to256_64x176", 64, 176, 256, 256, 3, 1, 1, 1},
      {"vovnet_s3_osa_3x3_160to160_32x88", 32, 88, 160, 160, 3, 1, 1, 1},
      {"vovnet_s3_concat_1x1_1056to512_32x88", 32, 88, 1056, 512, 1, 1, 0, 1},
      {"vovnet_stem_3x3s2_64to128_128x352", 128, 352, 64, 128, 3, 2, 1, 1},
      {"depthwise_3x3_256_64x176", 64, 176, 256, 256, 3, 1, 1, 256}};
  for (const ConvShape& s : shapes) {
    for (int threads : {1, 2}) {
      const std::string suffix = std::string("/") + s.name + "/threads:" + std::to_string(threads);
      for (const KernelVariant& kv : all_kernel_variants()) {
        if (std::string(kv.op) != "conv2d_f32" || level_is_scalar(kv.level) ||
            kv.profile != Profile::exact || !supports_level(host_cpu_features(), kv.level)) {
          continue;
        }
        benchmark::RegisterBenchmark((std::string("BM_") + kv.name + suffix).c_str(), BM_conv2d_f32,
                                     &kv, s, threads)
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      }
#if defined(DVR_WITH_ONEDNN)
      benchmark::RegisterBenchmark(("BM_onednn_conv" + suffix).c_str(), BM_onednn_conv, s, threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
#endif
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
