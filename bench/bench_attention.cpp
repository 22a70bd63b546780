// Attention at the model's shapes: flash_attention for the LLM prefill (1100 tokens, 32 heads of
// 128, causal) and CLIP (577 tokens, 16 heads of 64), mha for the planning head (8192 trajectory
// queries x 32 agent keys, 8 heads of 32) and the agent self-attention (32 x 32). GFLOP/s count
// 2 dh FLOPs for each visible (query, key) pair in q k and again in p V; % of the measured FMA peak
// of the ISA each variant uses.
#include <cstdint>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "kernels/attention/attention.h"
#include "kernels/core/cpu_features.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

std::vector<float> values(size_t n, uint32_t seed) {
  std::vector<float> v(n);
  uint32_t x = seed * 2654435761u + 1;
  for (float& f : v) {
    x = x * 1664525u + 1013904223u;
    f = static_cast<float>(static_cast<int32_t>(x >> 8) - (1 << 23)) / (1 << 23);
  }
  return v;
}

Peak peak_of(const KernelVariant* kv) {
  switch (kv->level) {
    case Level::avx512:
      return Peak::fp32_avx512;
    case Level::neon:
      return Peak::fp32_neon;
    default:
      return Peak::fp32_avx2;
  }
}

struct FlashShape {
  const char* what;
  int64_t L, heads, dh;
  bool causal;
};

void BM_flash_attention(benchmark::State& state, const KernelVariant* kv, FlashShape s,
                        int threads) {
  measured_peak(peak_of(kv), threads);
  const int64_t ld = s.heads * s.dh;
  const std::vector<float> q = values(size_t(s.L * ld), 1), k = values(size_t(s.L * ld), 2),
                           v = values(size_t(s.L * ld), 3);
  std::vector<float> o(q.size());
  std::vector<float> scratch(flash_attention_scratch_bytes(s.L, s.dh, threads) / sizeof(float));
  FlashAttentionArgs a;
  a.Lq = a.Lk = s.L;
  a.heads = s.heads;
  a.head_dim = s.dh;
  a.causal = s.causal;
  a.Q = q.data();
  a.K = k.data();
  a.V = v.data();
  a.ldq = a.ldk = a.ldv = a.ldo = ld;
  a.scale = attention_scale(s.dh);
  a.O = o.data();
  a.scratch = scratch.data();
  const FlashAttentionFn fn = kv->as<FlashAttentionFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  const double pairs = s.causal ? 0.5 * double(s.L) * double(s.L + 1) : double(s.L) * double(s.L);
  set_rate_counters(state, 4.0 * double(s.dh) * double(s.heads) * pairs, "GFLOP/s", peak_of(kv),
                    threads);
}

struct MhaShape {
  const char* what;
  int64_t Lq, Lk, heads, dh;
};

void BM_mha(benchmark::State& state, const KernelVariant* kv, MhaShape s, int threads) {
  measured_peak(peak_of(kv), threads);
  const int64_t ld = s.heads * s.dh;
  const std::vector<float> q = values(size_t(s.Lq * ld), 4), k = values(size_t(s.Lk * ld), 5),
                           v = values(size_t(s.Lk * ld), 6);
  std::vector<float> o(q.size());
  std::vector<float> scratch(mha_scratch_bytes(s.Lk, s.heads, s.dh, threads) / sizeof(float));
  MhaArgs a;
  a.Lq = s.Lq;
  a.Lk = s.Lk;
  a.heads = s.heads;
  a.head_dim = s.dh;
  a.Q = q.data();
  a.K = k.data();
  a.V = v.data();
  a.ldq = a.ldk = a.ldv = a.ldo = ld;
  a.scale = attention_scale(s.dh);
  a.O = o.data();
  a.scratch = scratch.data();
  const MhaFn fn = kv->as<MhaFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, 4.0 * double(s.dh) * double(s.heads) * double(s.Lq) * double(s.Lk),
                    "GFLOP/s", peak_of(kv), threads);
}

const bool registered = [] {
  const FlashShape flash[] = {{"llm_prefill", 1100, 32, 128, true}, {"clip", 577, 16, 64, false}};
  const MhaShape mhas[] = {{"planning_cross", 8192, 32, 8, 32}, {"agents", 32, 32, 8, 32}};
  for (int threads : {1, 2}) {
    const std::string th = "/threads:" + std::to_string(threads);
    for (const KernelVariant& kv : all_kernel_variants()) {
      if (kv.profile != Profile::exact || level_is_scalar(kv.level) ||
          !supports_level(host_cpu_features(), kv.level)) {
        continue;
      }
      if (std::string(kv.op) == "flash_attention") {
        for (const FlashShape& s : flash) {
          benchmark::RegisterBenchmark(
              (std::string("BM_") + kv.name + "/" + s.what + "/L:" + std::to_string(s.L) +
               "/heads:" + std::to_string(s.heads) + "/dh:" + std::to_string(s.dh) + th)
                  .c_str(),
              BM_flash_attention, &kv, s, threads)
              ->UseRealTime()
              ->Unit(benchmark::kMillisecond);
        }
      } else if (std::string(kv.op) == "mha") {
        for (const MhaShape& s : mhas) {
          benchmark::RegisterBenchmark((std::string("BM_") + kv.name + "/" + s.what + "/Lq:" +
                                        std::to_string(s.Lq) + "/Lk:" + std::to_string(s.Lk) + th)
                                           .c_str(),
                                       BM_mha, &kv, s, threads)
              ->UseRealTime()
              ->Unit(benchmark::kMillisecond);
        }
      }
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
