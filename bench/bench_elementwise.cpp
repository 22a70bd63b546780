// Element-wise kernels and row normalisations.
//
// Transcendentals: every activation of kernels/elementwise (one thread) in Gelem/s beside a plain
// FMA loop y = fma(x, a, b) of the same length and vector width (BM_fma_loop_<isa>), at a length
// that stays in L1 (4096) and one that streams from L2/L3 (1 Mi floats); the ratio of the two rates
// from one run is the cost of the approximation. Norms, softmax, SwiGLU and RoPE: GB/s of the bytes
// they must move (read x, write y) at the model's shapes, and % of the measured bandwidth.
#if defined(__x86_64__)
#include <immintrin.h>
#else
#include <arm_neon.h>
#endif

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "kernels/core/cpu_features.h"
#include "kernels/elementwise/elementwise.h"
#include "kernels/elementwise/rope.h"
#include "kernels/norm/norm.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

std::vector<float> values(size_t n, uint32_t seed, float spread) {
  std::vector<float> v(n);
  uint32_t x = seed * 2654435761u + 1;
  for (float& f : v) {
    x = x * 1664525u + 1013904223u;
    f = spread * (static_cast<float>(static_cast<int32_t>(x >> 8) - (1 << 23)) / (1 << 23));
  }
  return v;
}

void set_elements_rate(benchmark::State& state, double elements_per_iter) {
  state.counters["Gelem/s"] =
      benchmark::Counter(elements_per_iter * static_cast<double>(state.iterations()) * 1e-9,
                         benchmark::Counter::kIsRate);
}

#if defined(__x86_64__)
void fma_loop_narrow(const float* x, float* y, int64_t n) {
  const __m256 a = _mm256_set1_ps(1.0001f), b = _mm256_set1_ps(0.5f);
  for (int64_t i = 0; i + 16 <= n; i += 16) {
    _mm256_storeu_ps(y + i, _mm256_fmadd_ps(_mm256_loadu_ps(x + i), a, b));
    _mm256_storeu_ps(y + i + 8, _mm256_fmadd_ps(_mm256_loadu_ps(x + i + 8), a, b));
  }
}

__attribute__((target("avx512f"))) void fma_loop_wide(const float* x, float* y, int64_t n) {
  const __m512 a = _mm512_set1_ps(1.0001f), b = _mm512_set1_ps(0.5f);
  for (int64_t i = 0; i + 32 <= n; i += 32) {
    _mm512_storeu_ps(y + i, _mm512_fmadd_ps(_mm512_loadu_ps(x + i), a, b));
    _mm512_storeu_ps(y + i + 16, _mm512_fmadd_ps(_mm512_loadu_ps(x + i + 16), a, b));
  }
}
#else
void fma_loop_narrow(const float* x, float* y, int64_t n) {
  const float32x4_t a = vdupq_n_f32(1.0001f), b = vdupq_n_f32(0.5f);
  for (int64_t i = 0; i + 8 <= n; i += 8) {
    vst1q_f32(y + i, vfmaq_f32(b, vld1q_f32(x + i), a));
    vst1q_f32(y + i + 4, vfmaq_f32(b, vld1q_f32(x + i + 4), a));
  }
}

void fma_loop_wide(const float* x, float* y, int64_t n) { fma_loop_narrow(x, y, n); }
#endif

void BM_fma_loop(benchmark::State& state, bool wide, int64_t n) {
  const std::vector<float> x = values(size_t(n), 1, 4.0f);
  std::vector<float> y(x.size());
  for (auto _ : state) {
    if (wide) {
      fma_loop_wide(x.data(), y.data(), n);
    } else {
      fma_loop_narrow(x.data(), y.data(), n);
    }
    benchmark::ClobberMemory();
  }
  set_elements_rate(state, double(n));
}

void BM_activation(benchmark::State& state, const KernelVariant* kv, Activation act, int64_t n) {
  const std::vector<float> x = values(size_t(n), 2, 6.0f);
  std::vector<float> y(x.size());
  const ActivationFn fn = kv->as<ActivationFn>();
  const ActivationArgs a{n, x.data(), y.data(), act};
  for (auto _ : state) {
    fn(a, ThreadSlice{0, 1});
    benchmark::ClobberMemory();
  }
  set_elements_rate(state, double(n));
}

struct RowShape {
  const char* what;
  int64_t rows, n;
};

void BM_layer_norm(benchmark::State& state, const KernelVariant* kv, RowShape s, int threads) {
  measured_peak(Peak::mem_bandwidth, threads);
  const std::vector<float> x = values(size_t(s.rows * s.n), 3, 2.0f),
                           g = values(size_t(s.n), 4, 1.0f);
  std::vector<float> y(x.size());
  LayerNormArgs a;
  a.rows = s.rows;
  a.n = s.n;
  a.x = x.data();
  a.ldx = s.n;
  a.gamma = g.data();
  a.beta = g.data();
  a.y = y.data();
  a.ldy = s.n;
  const LayerNormFn fn = kv->as<LayerNormFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 8.0 * s.rows * s.n, "GB/s", Peak::mem_bandwidth, threads);
}

void BM_rms_norm(benchmark::State& state, const KernelVariant* kv, RowShape s, int threads) {
  measured_peak(Peak::mem_bandwidth, threads);
  const std::vector<float> x = values(size_t(s.rows * s.n), 5, 2.0f),
                           w = values(size_t(s.n), 6, 1.0f);
  std::vector<float> y(x.size());
  RmsNormArgs a;
  a.rows = s.rows;
  a.n = s.n;
  a.x = x.data();
  a.ldx = s.n;
  a.w = w.data();
  a.y = y.data();
  a.ldy = s.n;
  const RmsNormFn fn = kv->as<RmsNormFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 8.0 * s.rows * s.n, "GB/s", Peak::mem_bandwidth, threads);
}

void BM_softmax(benchmark::State& state, const KernelVariant* kv, RowShape s, int threads) {
  measured_peak(Peak::mem_bandwidth, threads);
  const std::vector<float> x = values(size_t(s.rows * s.n), 7, 8.0f);
  std::vector<float> y(x.size());
  SoftmaxArgs a;
  a.rows = s.rows;
  a.n = s.n;
  a.x = x.data();
  a.ldx = s.n;
  a.scale = 0.125f;
  a.y = y.data();
  a.ldy = s.n;
  const SoftmaxFn fn = kv->as<SoftmaxFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 8.0 * s.rows * s.n, "GB/s", Peak::mem_bandwidth, threads);
  set_elements_rate(state, double(s.rows * s.n));
}

// The LLM FFN's fused gate/up projection output: rows of [gate | up].
void BM_swiglu(benchmark::State& state, const KernelVariant* kv, RowShape s, int threads) {
  measured_peak(Peak::mem_bandwidth, threads);
  const std::vector<float> gu = values(size_t(s.rows * 2 * s.n), 8, 4.0f);
  std::vector<float> y(size_t(s.rows * s.n));
  const SwigluArgs a{s.rows, s.n, gu.data(), 2 * s.n, gu.data() + s.n, 2 * s.n, y.data(), s.n};
  const SwigluFn fn = kv->as<SwigluFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 12.0 * s.rows * s.n, "GB/s", Peak::mem_bandwidth, threads);
}

// Q of the LLM prefill: tokens x 32 heads x 128, in place.
void BM_rope(benchmark::State& state, const KernelVariant* kv, int64_t tokens, int threads) {
  measured_peak(Peak::mem_bandwidth, threads);
  const int64_t heads = 32, dim = 128;
  std::vector<float> cos_t(size_t(tokens * dim / 2)), sin_t(cos_t.size());
  rope_build_tables(tokens, dim, 10000.0, cos_t.data(), sin_t.data());
  std::vector<float> x = values(size_t(tokens * heads * dim), 9, 1.0f);
  std::vector<int32_t> pos(static_cast<size_t>(tokens));
  for (int64_t t = 0; t < tokens; ++t) pos[size_t(t)] = int32_t(t);
  const RopeArgs a{tokens,   heads,       dim,        x.data(),     heads * dim,
                   x.data(), heads * dim, pos.data(), cos_t.data(), sin_t.data()};
  const RopeFn fn = kv->as<RopeFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 8.0 * tokens * heads * dim, "GB/s", Peak::mem_bandwidth, threads);
}

std::vector<const KernelVariant*> runnable(const char* op, bool with_scalar) {
  std::vector<const KernelVariant*> out;
  for (const KernelVariant& kv : all_kernel_variants()) {
    if (std::string(kv.op) != op || kv.profile != Profile::exact ||
        !supports_level(host_cpu_features(), kv.level) ||
        (!with_scalar && level_is_scalar(kv.level))) {
      continue;
    }
    out.push_back(&kv);
  }
  return out;
}

const bool registered = [] {
  // In L1 (4096), in L3 (2^20: 8 MB read + written) and streaming from memory (2^24: 128 MB, the
  // order of the model's activation tensors, e.g. the 1093 x 11008 SwiGLU input).
  for (int64_t n : {int64_t{4096}, int64_t{1} << 20, int64_t{1} << 24}) {
    const std::string len = "/n:" + std::to_string(n);
#if defined(__x86_64__)
    benchmark::RegisterBenchmark(("BM_fma_loop_avx2" + len).c_str(), BM_fma_loop, false, n);
    if (supports_level(host_cpu_features(), Level::avx512))
      benchmark::RegisterBenchmark(("BM_fma_loop_avx512" + len).c_str(), BM_fma_loop, true, n);
#else
    benchmark::RegisterBenchmark(("BM_fma_loop_neon" + len).c_str(), BM_fma_loop, false, n);
#endif
    for (const KernelVariant* kv : runnable("activation", true)) {
      for (Activation act : {Activation::gelu, Activation::quick_gelu, Activation::silu,
                             Activation::sigmoid, Activation::tanh}) {
        benchmark::RegisterBenchmark(
            (std::string("BM_") + kv->name + "/" + activation_name(act) + len).c_str(),
            BM_activation, kv, act, n);
      }
    }
  }
  const RowShape layer_norms[] = {{"clip", 577, 1024}, {"bev", 16384, 256}};
  const RowShape rms_norms[] = {{"llm", 1100, 4096}};
  const RowShape softmaxes[] = {{"pooling", 8192, 8}, {"clip_scores", 577, 577}};
  const RowShape swiglus[] = {{"llm", 1100, 11008}};
  for (int threads : {1, 2}) {
    const std::string th = "/threads:" + std::to_string(threads);
    auto name = [&](const KernelVariant* kv, const RowShape& s) {
      return std::string("BM_") + kv->name + "/" + s.what + "/rows:" + std::to_string(s.rows) +
             "/n:" + std::to_string(s.n) + th;
    };
    for (const KernelVariant* kv : runnable("layer_norm", true))
      for (const RowShape& s : layer_norms)
        benchmark::RegisterBenchmark(name(kv, s).c_str(), BM_layer_norm, kv, s, threads)
            ->UseRealTime();
    for (const KernelVariant* kv : runnable("rms_norm", true))
      for (const RowShape& s : rms_norms)
        benchmark::RegisterBenchmark(name(kv, s).c_str(), BM_rms_norm, kv, s, threads)
            ->UseRealTime();
    for (const KernelVariant* kv : runnable("softmax", true))
      for (const RowShape& s : softmaxes)
        benchmark::RegisterBenchmark(name(kv, s).c_str(), BM_softmax, kv, s, threads)
            ->UseRealTime();
    for (const KernelVariant* kv : runnable("swiglu", false))
      for (const RowShape& s : swiglus)
        benchmark::RegisterBenchmark(name(kv, s).c_str(), BM_swiglu, kv, s, threads)->UseRealTime();
    for (const KernelVariant* kv : runnable("rope", false)) {
      benchmark::RegisterBenchmark(
          (std::string("BM_") + kv->name + "/llm_q/tokens:1100" + th).c_str(), BM_rope, kv,
          int64_t{1100}, threads)
          ->UseRealTime();
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
