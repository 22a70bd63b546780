// Multi-scale deformable attention and BEV sampling at the full model's shapes, every variant this
// machine runs (the scalar reference included, for the speed-up), 1 and 2 threads. `*_scalar` is
// the library's reference as built (GCC vectorises parts of it for the baseline ISA at -O2);
// `*_scalar_novec` is the same source built with the auto-vectoriser off (plain scalar code).
// Inputs are 64-byte aligned like the runtime's arena tensors.
//   spatial cross-attention  16384 BEV queries, 8 cameras (each query seen by 1-2 of them), 8 heads
//                            x 32, 3 levels of 32x88, 16x44, 8x22 (VoVNet strides 8/16/32 of
//                            256x704), 8 points over 4 pillar anchors
//   BEV self-attention       16384 queries, 8 heads, 1 level of 128x128, 4 points
//   agent head               32 queries, 8 heads, 1 level of 128x128, 4 points
//   BEV sampling             8192 x 8 vocabulary waypoints (the real vocabulary when
//                            ../shared/data/vocab is there), 128x128x256 BEV, table and direct
// Counters: time_per_sample (per (query, camera, head, level, point) sample, or per BEV point),
// GB/s of bytes touched (value rows of the corners inside the map, locations, weights, outputs) and
// its % of the measured memory bandwidth. The value maps (30 MB for 8 cameras, 16 MB for the BEV)
// can stay in the last-level cache, and corners shared by neighbouring samples are read from L1/L2,
// so GB/s can exceed the DRAM figure.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "bench/bench_util.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/core/cpu_features.h"
#include "kernels/msda/msda.h"
#include "kernels/registry.h"

namespace dvr {
// The scalar references built without auto-vectorisation (bench/CMakeLists.txt: dvr_bench_novec).
void msda_scalar_novec(const MsdaArgs& args, ThreadSlice ts);
void msda_cameras_scalar_novec(const MsdaCamerasArgs& args, ThreadSlice ts);
void bev_sample_scalar_novec(const BevSampleArgs& args, ThreadSlice ts);
void bev_sample_table_scalar_novec(const BevSampleTableArgs& args, ThreadSlice ts);
}  // namespace dvr

namespace dvr::bench {
namespace {

constexpr int32_t kHeads = 8, kHeadDim = 32, kBev = 128, kBevChannels = 256;

void fill_uniform(AlignedVector<float>& v, float lo, float hi, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  for (float& f : v) f = d(rng);
}

// Attention weights: positive, summing to 1 over each (query, head)'s samples.
void fill_weights(AlignedVector<float>& w, int64_t per_head, uint32_t seed) {
  fill_uniform(w, 0.1f, 1.0f, seed);
  for (size_t i = 0; i < w.size(); i += per_head) {
    float s = 0.0f;
    for (int64_t j = 0; j < per_head; ++j) s += w[i + j];
    for (int64_t j = 0; j < per_head; ++j) w[i + j] /= s;
  }
}

// How many of a sample's four corners lie inside the map (for the bytes-touched counter).
int64_t inside_corners(float u, float v, const MsdaLevel& lv) {
  const float x = std::fma(u, static_cast<float>(lv.width), -0.5f);
  const float y = std::fma(v, static_cast<float>(lv.height), -0.5f);
  const float x0 = std::floor(x), y0 = std::floor(y);
  int64_t n = 0;
  for (int k = 0; k < 4; ++k) {
    const float cx = x0 + (k & 1), cy = y0 + (k >> 1);
    n += cx >= 0 && cx < lv.width && cy >= 0 && cy < lv.height;
  }
  return n;
}

struct CamerasData {
  std::vector<MsdaLevel> levels;
  AlignedVector<float> value, offsets, weights, out;
  std::vector<int32_t> query_begin, pair_camera;
  std::vector<float> pair_ref;
  MsdaCamerasArgs args;
  int64_t samples = 0, bytes = 0;
};

// A ring of 8 cameras 45 degrees apart with a 60 degree horizontal field of view: a BEV query is
// seen by the one or two cameras whose field contains its azimuth; its pillar anchors land at
// heights in the image given by a pinhole model (near ones may fall outside). The model's maps
// (32 x 88, 16 x 44, 8 x 22: 31 MiB of values for the 8 cameras), or with `small_maps` 8 times
// smaller on each side (4 x 11, 2 x 6, 1 x 3: 472 KiB, L2-resident) for the same samples, which
// separates the cost of the value reads missing the caches from the arithmetic.
const CamerasData& cameras_data(bool small_maps) {
  static std::unique_ptr<CamerasData> slots[2];
  std::unique_ptr<CamerasData>& d = slots[small_maps ? 1 : 0];
  if (d) return *d;
  d = std::make_unique<CamerasData>();
  const int32_t cams = 8, Z = 4, L = 3, P = 8, Q = kBev * kBev;
  const float kPi = 3.14159265f, half_fov = 30.0f * kPi / 180.0f, anchor_z[Z] = {-1, 0.5f, 2, 3.5f};
  if (small_maps) {
    d->levels = {{4, 11, 0}, {2, 6, 4 * 11}, {1, 3, 4 * 11 + 2 * 6}};
  } else {
    d->levels = {{32, 88, 0}, {16, 44, 32 * 88}, {8, 22, 32 * 88 + 16 * 44}};
  }
  const MsdaLevel& last = d->levels.back();
  const int64_t rows = last.start + static_cast<int64_t>(last.height) * last.width;
  const int64_t ldv = kHeads * kHeadDim;
  d->value.resize(cams * rows * ldv);
  fill_uniform(d->value, -1.0f, 1.0f, 1);
  std::vector<uint8_t> visible(static_cast<size_t>(cams) * Q * Z, 0);
  std::vector<float> ref_cam(visible.size() * 2, 0.0f);
  for (int32_t i = 0; i < kBev; ++i) {
    for (int32_t j = 0; j < kBev; ++j) {
      const float x = -32.0f + 0.5f * (j + 0.5f), y = -32.0f + 0.5f * (i + 0.5f);
      const float azimuth = std::atan2(y, x), range = std::sqrt(x * x + y * y);
      const int64_t q = static_cast<int64_t>(i) * kBev + j;
      for (int32_t n = 0; n < cams; ++n) {
        float da = azimuth - n * kPi / 4;
        while (da > kPi) da -= 2 * kPi;
        while (da < -kPi) da += 2 * kPi;
        if (std::fabs(da) >= half_fov) continue;
        const float depth = range * std::cos(da);
        for (int32_t z = 0; z < Z; ++z) {
          const float u = 0.5f + 0.5f * std::tan(da) / std::tan(half_fov);
          const float v = 0.5f + 0.9f * (1.6f - anchor_z[z]) / std::max(depth, 0.1f);
          const int64_t m = (static_cast<int64_t>(n) * Q + q) * Z + z;
          visible[m] = v >= 0.0f && v <= 1.0f;
          ref_cam[2 * m] = u;
          ref_cam[2 * m + 1] = v;
        }
      }
    }
  }
  const int64_t pairs = msda_camera_pairs_count(Q, cams, Z, visible.data());
  d->query_begin.resize(Q + 1);
  d->pair_camera.resize(pairs);
  d->pair_ref.resize(pairs * Z * 2);
  msda_camera_pairs_build(Q, cams, Z, visible.data(), ref_cam.data(), d->query_begin.data(),
                          d->pair_camera.data(), d->pair_ref.data());
  const int64_t per_head = L * P;
  d->offsets.resize(static_cast<size_t>(Q) * kHeads * per_head * 2);
  fill_uniform(d->offsets, -0.05f, 0.05f, 2);
  d->weights.resize(static_cast<size_t>(Q) * kHeads * per_head);
  fill_weights(d->weights, per_head, 3);
  d->out.resize(static_cast<size_t>(Q) * ldv);
  MsdaCamerasArgs& a = d->args;
  a.heads = kHeads;
  a.head_dim = kHeadDim;
  a.levels = L;
  a.points = P;
  a.level = d->levels.data();
  a.value = d->value.data();
  a.ldv = ldv;
  a.camera_stride = rows * ldv;
  a.pairs = {Q, cams, Z, d->query_begin.data(), d->pair_camera.data(), d->pair_ref.data()};
  a.offsets = d->offsets.data();
  a.weights = d->weights.data();
  a.out = d->out.data();
  a.ldo = ldv;
  int64_t corners = 0;
  for (int64_t q = 0; q < Q; ++q) {
    const int32_t k0 = d->query_begin[q], k1 = d->query_begin[q + 1];
    for (int32_t k = k0; k < k1; ++k) {
      for (int64_t s = q * kHeads * per_head; s < (q + 1) * kHeads * per_head; ++s) {
        const int32_t p = static_cast<int32_t>(s % P), l = static_cast<int32_t>(s / P % L);
        const float* r = d->pair_ref.data() + (k * Z + p % Z) * 2;
        corners +=
            inside_corners(r[0] + d->offsets[2 * s], r[1] + d->offsets[2 * s + 1], d->levels[l]);
      }
    }
    if (k1 > k0) d->bytes += kHeads * per_head * 3 * 4;  // offsets and weights of a seen query
  }
  d->samples = pairs * kHeads * per_head;
  d->bytes += corners * kHeadDim * 4 + static_cast<int64_t>(Q) * ldv * 4 + pairs * (Z * 8 + 4);
  return *d;
}

struct PlainData {
  std::vector<MsdaLevel> levels;
  AlignedVector<float> value, locations, weights, out;
  MsdaArgs args;
  int64_t samples = 0, bytes = 0;
};

// Queries sampling the 128 x 128 BEV around reference points spread over it (the agent head's are
// random, the self-attention's are the queries' own cells), 4 points each within a few cells.
const PlainData& plain_data(int64_t queries) {
  static std::unique_ptr<PlainData> d[2];
  std::unique_ptr<PlainData>& slot = d[queries == kBev * kBev ? 0 : 1];
  if (slot) return *slot;
  slot = std::make_unique<PlainData>();
  PlainData& p = *slot;
  const int32_t P = 4;
  p.levels = {{kBev, kBev, 0}};
  const int64_t ldv = kHeads * kHeadDim;
  p.value.resize(static_cast<size_t>(kBev) * kBev * ldv);
  fill_uniform(p.value, -1.0f, 1.0f, 4);
  p.locations.resize(queries * kHeads * P * 2);
  AlignedVector<float> jitter(p.locations.size());
  fill_uniform(jitter, -4.0f / kBev, 4.0f / kBev, 5);
  std::mt19937 rng(6);
  std::uniform_real_distribution<float> anywhere(0.0f, 1.0f);
  int64_t corners = 0;
  for (int64_t q = 0; q < queries; ++q) {
    float ru, rv;
    if (queries == kBev * kBev) {
      ru = (q % kBev + 0.5f) / kBev;
      rv = (q / kBev + 0.5f) / kBev;
    } else {
      ru = anywhere(rng);
      rv = anywhere(rng);
    }
    for (int64_t s = q * kHeads * P; s < (q + 1) * kHeads * P; ++s) {
      p.locations[2 * s] = ru + jitter[2 * s];
      p.locations[2 * s + 1] = rv + jitter[2 * s + 1];
      corners += inside_corners(p.locations[2 * s], p.locations[2 * s + 1], p.levels[0]);
    }
  }
  p.weights.resize(queries * kHeads * P);
  fill_weights(p.weights, P, 7);
  p.out.resize(queries * ldv);
  MsdaArgs& a = p.args;
  a.queries = queries;
  a.heads = kHeads;
  a.head_dim = kHeadDim;
  a.levels = 1;
  a.points = P;
  a.level = p.levels.data();
  a.value = p.value.data();
  a.ldv = ldv;
  a.locations = p.locations.data();
  a.weights = p.weights.data();
  a.out = p.out.data();
  a.ldo = ldv;
  p.samples = queries * kHeads * P;
  p.bytes = corners * kHeadDim * 4 + p.samples * 12 + queries * ldv * 4;
  return p;
}

struct BevData {
  AlignedVector<float> bev, xy, out;
  std::vector<BevSampleTableEntry> table;
  int64_t points = 0, bytes = 0;
  bool real_vocabulary = false;
};

// The real 8192-entry K-means vocabulary (../shared/data/vocab beside the repository, a .npy of
// float32 [8192][8][3]); empty when it is not there.
std::vector<float> read_vocabulary_xy() {
  std::string path = __FILE__;
  for (int up = 0; up < 3 && !path.empty(); ++up) path = path.substr(0, path.find_last_of('/'));
  path += "/shared/data/vocab/trajectory_anchors_8192.npy";
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return {};
  std::vector<float> xy;
  unsigned char head[10];
  if (std::fread(head, 1, 10, f) == 10 && std::memcmp(head, "\x93NUMPY", 6) == 0 && head[6] == 1) {
    std::string dict(head[8] | (head[9] << 8), '\0');
    std::vector<float> poses(8192 * 8 * 3);
    if (std::fread(&dict[0], 1, dict.size(), f) == dict.size() &&
        dict.find("'<f4'") != std::string::npos && dict.find("(8192, 8, 3)") != std::string::npos &&
        std::fread(poses.data(), sizeof(float), poses.size(), f) == poses.size()) {
      for (size_t i = 0; i < poses.size(); i += 3) {
        xy.push_back(poses[i]);
        xy.push_back(poses[i + 1]);
      }
    }
  }
  std::fclose(f);
  return xy;
}

// The vocabulary's 8192 x 8 waypoints; without the real one, look-alikes: 8 poses at 0.5 s steps,
// speeds 0-20 m/s forward with a spread of curvatures.
const BevData& bev_data() {
  static std::unique_ptr<BevData> d;
  if (d) return *d;
  d = std::make_unique<BevData>();
  const int64_t trajectories = 8192, poses = 8;
  d->points = trajectories * poses;
  d->bev.resize(static_cast<size_t>(kBev) * kBev * kBevChannels);
  fill_uniform(d->bev, -1.0f, 1.0f, 8);
  const std::vector<float> vocabulary = read_vocabulary_xy();
  d->xy.assign(vocabulary.begin(), vocabulary.end());
  d->real_vocabulary = !d->xy.empty();
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> speed(0.0f, 20.0f), curvature(-0.15f, 0.15f);
  for (int64_t t = 0; !d->real_vocabulary && t < trajectories; ++t) {
    const float vel = speed(rng), kappa = curvature(rng);
    float x = 0.0f, y = 0.0f, heading = 0.0f;
    for (int64_t i = 0; i < poses; ++i) {
      const float step = 0.5f * vel;
      heading += kappa * step;
      x += step * std::cos(heading);
      y += step * std::sin(heading);
      d->xy.push_back(x);
      d->xy.push_back(y);
    }
  }
  d->table.resize(d->points);
  bev_sample_table_build(kBev, kBev, 32.0f, d->points, d->xy.data(), d->table.data());
  int64_t corners = 0;
  for (const BevSampleTableEntry& e : d->table) {
    for (int k = 0; k < 4; ++k) corners += e.index[k] >= 0;
  }
  d->out.resize(d->points * kBevChannels);
  d->bytes = corners * kBevChannels * 4 + d->points * kBevChannels * 4;
  return *d;
}

void set_counters(benchmark::State& state, int64_t samples, int64_t bytes, int threads) {
  state.counters["time_per_sample"] = benchmark::Counter(
      static_cast<double>(samples),
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  set_rate_counters(state, static_cast<double>(bytes), "GB/s", Peak::mem_bandwidth, threads);
}

void BM_msda_cameras(benchmark::State& state, MsdaCamerasFn fn, bool small_maps, int threads) {
  const CamerasData& d = cameras_data(small_maps);
  measured_peak(Peak::mem_bandwidth, threads);
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(d.args, ts); });
    benchmark::ClobberMemory();
  }
  set_counters(state, d.samples, d.bytes, threads);
  state.SetLabel("pairs/query " + std::to_string(static_cast<double>(d.query_begin.back()) /
                                                 (d.query_begin.size() - 1)));
}

void BM_msda(benchmark::State& state, MsdaFn fn, int64_t queries, int threads) {
  const PlainData& d = plain_data(queries);
  measured_peak(Peak::mem_bandwidth, threads);
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(d.args, ts); });
    benchmark::ClobberMemory();
  }
  set_counters(state, d.samples, d.bytes, threads);
}

void BM_bev_sample_table(benchmark::State& state, BevSampleTableFn fn, int threads) {
  BevData& d = const_cast<BevData&>(bev_data());
  measured_peak(Peak::mem_bandwidth, threads);
  BevSampleTableArgs a;
  a.bev = d.bev.data();
  a.channels = kBevChannels;
  a.points = d.points;
  a.table = d.table.data();
  a.out = d.out.data();
  a.ldo = kBevChannels;
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_counters(state, d.points, d.bytes, threads);
  state.SetLabel(d.real_vocabulary ? "real vocabulary" : "generated vocabulary");
}

void BM_bev_sample(benchmark::State& state, BevSampleFn fn, int threads) {
  BevData& d = const_cast<BevData&>(bev_data());
  measured_peak(Peak::mem_bandwidth, threads);
  BevSampleArgs a;
  a.bev = d.bev.data();
  a.height = kBev;
  a.width = kBev;
  a.channels = kBevChannels;
  a.half_extent_m = 32.0f;
  a.points = d.points;
  a.xy = d.xy.data();
  a.out = d.out.data();
  a.ldo = kBevChannels;
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_counters(state, d.points, d.bytes + d.points * 8, threads);
  state.SetLabel(d.real_vocabulary ? "real vocabulary" : "generated vocabulary");
}

// The exact variants of `op` this machine runs, then the scalar reference built without
// auto-vectorisation (`novec`), as (name, function).
template <class Fn>
std::vector<std::pair<std::string, Fn>> host_variants(const char* op, Fn novec) {
  std::vector<std::pair<std::string, Fn>> out;
  for (const KernelVariant& kv : all_kernel_variants()) {
    if (std::string(kv.op) == op && kv.profile == Profile::exact &&
        supports_level(host_cpu_features(), kv.level)) {
      out.emplace_back(kv.name, kv.as<Fn>());
    }
  }
  out.emplace_back(std::string(op) + "_scalar_novec", novec);
  return out;
}

const bool registered = [] {
  for (int threads : {1, 2}) {
    const std::string t = "/threads:" + std::to_string(threads);
    for (const auto& [name, fn] : host_variants("msda_cameras", &msda_cameras_scalar_novec)) {
      for (const bool small_maps : {false, true}) {
        benchmark::RegisterBenchmark(
            ((small_maps ? "BM_sca_small_maps_" : "BM_sca_") + name + t).c_str(), BM_msda_cameras,
            fn, small_maps, threads)
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      }
    }
    for (const auto& [name, fn] : host_variants("msda", &msda_scalar_novec)) {
      benchmark::RegisterBenchmark(("BM_bev_self_" + name + t).c_str(), BM_msda, fn,
                                   int64_t{kBev * kBev}, threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("BM_agent_" + name + t).c_str(), BM_msda, fn, int64_t{32},
                                   threads)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
    }
    for (const auto& [name, fn] :
         host_variants("bev_sample_table", &bev_sample_table_scalar_novec)) {
      benchmark::RegisterBenchmark(("BM_vocab_" + name + t).c_str(), BM_bev_sample_table, fn,
                                   threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    }
    for (const auto& [name, fn] : host_variants("bev_sample", &bev_sample_scalar_novec)) {
      benchmark::RegisterBenchmark(("BM_vocab_" + name + t).c_str(), BM_bev_sample, fn, threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
