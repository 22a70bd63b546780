// Model file: CRC-32 over one buffer (the rate the checksum verification at open runs at per
// thread; crc32() picks the CPU's CRC instructions, beside the portable path), and ModelFile::open
// with checksum verification of a file already in the page cache at 1 and 2 threads. GB/s of tensor
// bytes and % of the measured memory bandwidth.
#include <unistd.h>

#include <cstdint>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "weights/crc32_impl.h"
#include "weights/model_file.h"

namespace dvr::bench {
namespace {

std::vector<unsigned char> pseudo_random_bytes(size_t n) {
  std::vector<unsigned char> v(n);
  uint32_t x = 12345;
  for (auto& b : v) {
    x = x * 1664525u + 1013904223u;
    b = static_cast<unsigned char>(x >> 24);
  }
  return v;
}

void BM_Crc32(benchmark::State& state) {
  const size_t n = static_cast<size_t>(state.range(0));
  const std::vector<unsigned char> buf = pseudo_random_bytes(n);
  uint32_t c = 0;
  for (auto _ : state) {
    c = crc32(buf.data(), buf.size(), c);
    benchmark::DoNotOptimize(c);
  }
  set_rate_counters(state, static_cast<double>(n), "GB/s", Peak::mem_bandwidth, 1);
}
BENCHMARK(BM_Crc32)->Arg(4 << 10)->Arg(1 << 20)->Arg(64 << 20);

// The portable slicing-by-16 path, which crc32() uses when the CPU has no CRC instructions.
void BM_Crc32Portable(benchmark::State& state) {
  const size_t n = static_cast<size_t>(state.range(0));
  const std::vector<unsigned char> buf = pseudo_random_bytes(n);
  uint32_t c = 0;
  for (auto _ : state) {
    c = crc32_impl::slicing16(buf.data(), buf.size(), c);
    benchmark::DoNotOptimize(c);
  }
  set_rate_counters(state, static_cast<double>(n), "GB/s", Peak::mem_bandwidth, 1);
}
BENCHMARK(BM_Crc32Portable)->Arg(1 << 20);

const std::string& bench_file_name() {
  static const std::string p = "/tmp/bench_model_file." + std::to_string(getpid()) + ".dvr";
  return p;
}

// 32 tensors of 4 MiB (128 MiB): open() maps, validates and checksums them.
const std::string& model_path() {
  static const std::string path = [] {
    const std::string& p = bench_file_name();
    ModelWriter w;
    const std::vector<unsigned char> bytes = pseudo_random_bytes(4 << 20);
    for (int t = 0; t < 32; ++t) {
      w.add_tensor("bench.layers." + std::to_string(t) + ".w", DType::u8, {4 << 20}, bytes.data(),
                   bytes.size(), "q8_0_x4");
    }
    w.write(p);
    return p;
  }();
  return path;
}

void BM_OpenVerifyChecksums(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  OpenOptions opt;
  opt.threads = threads;
  const uint64_t bytes =
      ModelFile::open(model_path(), opt)->tensor_bytes();  // warms the page cache
  for (auto _ : state) {
    auto mf = ModelFile::open(model_path(), opt);
    benchmark::DoNotOptimize(mf.get());
  }
  set_rate_counters(state, static_cast<double>(bytes), "GB/s", Peak::mem_bandwidth, threads);
}
BENCHMARK(BM_OpenVerifyChecksums)->Arg(1)->Arg(2)->UseRealTime();

}  // namespace
}  // namespace dvr::bench

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  unlink(dvr::bench::bench_file_name().c_str());
  return 0;
}
