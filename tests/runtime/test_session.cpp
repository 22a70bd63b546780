#include <gtest/gtest.h>

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "kernels/gemm/gemm_f32.h"
#include "runtime/model_gen.h"
#include "runtime/session.h"
#include "tests/support/alloc_counter.h"

namespace dvr {
namespace {

std::string temp_model(const std::string& config) {
  const std::string path = ::testing::TempDir() + "/session_" + config + "_" +
                           std::to_string(::getpid()) + ".dvr";
  generate_model(config, path, 7);
  return path;
}

void fill(Session& s) {
  SplitMix64 rng(99);
  for (const std::string& name : s.input_names()) {
    TensorRef r = s.input(name);
    for (int64_t i = 0; i < r.numel(); ++i) r.f32()[i] = rng.uniform(-1.0f, 1.0f);
  }
}

TEST(Session, AllocationCounterSeesAllocations) {
  // Through volatile pointers, so that the compiler can neither elide nor merge the allocations.
  std::vector<int>* volatile v = nullptr;
  void* (*volatile allocate)(size_t) = std::malloc;
  test::start_counting_allocations();
  v = new std::vector<int>(100);
  void* p = allocate(64);
  const long allocations = test::stop_counting_allocations();
  std::free(p);
  delete v;
  EXPECT_EQ(allocations, 3);  // the vector object, its buffer and the malloc
}

TEST(Session, RunPerformsNoHeapAllocation) {
  auto s = Session::load(temp_model("mlp-tiny"));
  SessionOptions o;
  o.threads = 2;
  o.profiling = true;
  s->compile(o);
  fill(*s);
  s->run();
  test::start_counting_allocations();
  for (int i = 0; i < 20; ++i) s->run();
  EXPECT_EQ(test::stop_counting_allocations(), 0);
}

std::vector<float> run_outputs(Session& s) {
  fill(s);
  s.run();
  std::vector<float> out;
  for (const std::string& name : s.output_names()) {
    const TensorRef r = s.output(name);
    out.insert(out.end(), r.f32(), r.f32() + r.numel());
  }
  return out;
}

TEST(Session, ResidencyOptionsLeaveTheOutputsUnchanged) {
  // mlp-scorer's arena is above 2 MiB, so the huge-page path is taken.
  auto s = Session::load(temp_model("mlp-scorer"));
  SessionOptions plain;
  plain.threads = 2;
  plain.prefault = false;
  plain.huge_pages = false;
  plain.warm_up = false;
  s->compile(plain);
  ASSERT_GE(s->plan().arena_bytes(), uint64_t{2} << 20);
  const std::vector<float> want = run_outputs(*s);
  SessionOptions resident = plain;
  resident.prefault = true;
  resident.huge_pages = true;
  resident.warm_up = true;
  resident.lock_memory = geteuid() == 0;  // an unprivileged RLIMIT_MEMLOCK is often 8 MiB
  s->compile(resident);
  // The warm-up cycle leaves the arena as compile found it: zero outputs before the first run.
  for (const std::string& name : s->output_names()) {
    const TensorRef r = s->output(name);
    for (int64_t i = 0; i < r.numel(); ++i) ASSERT_EQ(r.f32()[i], 0.0f) << name << "[" << i << "]";
  }
  EXPECT_EQ(s->last_run_ms(), 0.0);
  EXPECT_EQ(run_outputs(*s), want);
}

#if defined(__linux__)
// Drops CAP_IPC_LOCK from the effective set (root may lock any amount otherwise); 0 on success.
int drop_ipc_lock_capability() {
  struct Header {
    uint32_t version;
    int pid;
  } header{0x20080522 /* _LINUX_CAPABILITY_VERSION_3 */, 0};
  struct Data {
    uint32_t effective, permitted, inheritable;
  } data[2] = {};
  if (syscall(SYS_capget, &header, data) != 0) return -1;
  data[0].effective &= ~(1u << 14);  // CAP_IPC_LOCK
  return static_cast<int>(syscall(SYS_capset, &header, data));
}

// Compiles `model` with lock_memory under a 64 KiB RLIMIT_MEMLOCK and without CAP_IPC_LOCK; exits
// 0 when compile refuses, naming the limit and how to raise it.
void lock_under_a_small_limit(const std::string& model) {
  if (drop_ipc_lock_capability() != 0) std::_Exit(3);
  rlimit lim{64 << 10, 64 << 10};
  if (setrlimit(RLIMIT_MEMLOCK, &lim) != 0) std::_Exit(4);
  // No checksum pass: it runs OpenMP threads, which a forked child of a process that has used
  // them cannot start.
  auto s = Session::load(model, /*verify_checksums=*/false);
  SessionOptions o;
  o.threads = 1;
  o.lock_memory = true;
  try {
    s->compile(o);
  } catch (const Error& e) {
    const std::string m = e.what();
    const bool names = m.find("cannot lock") != std::string::npos &&
                       m.find("RLIMIT_MEMLOCK is 0.1 MiB") != std::string::npos &&
                       m.find("ulimit -l") != std::string::npos;
    std::fprintf(stderr, "%s\n", m.c_str());
    std::_Exit(names ? 0 : 5);
  }
  std::_Exit(6);  // locked the file and an arena of megabytes under a 64 KiB limit
}

#if defined(__SANITIZE_ADDRESS__)
#define DVR_TEST_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define DVR_TEST_UNDER_ASAN 1
#endif
#endif

TEST(Session, RefusedMemoryLockNamesTheLimit) {
#if defined(DVR_TEST_UNDER_ASAN)
  // AddressSanitizer replaces mlock with a call that locks nothing and succeeds.
  GTEST_SKIP() << "mlock is a no-op under AddressSanitizer";
#endif
  const std::string model = temp_model("mlp-scorer");
  // In a child process: the capability and the limit change for it alone.
  EXPECT_EXIT(lock_under_a_small_limit(model), ::testing::ExitedWithCode(0), "RLIMIT_MEMLOCK");
}
#endif

TEST(Session, DeadlineReportsTheOverrunAndCanStopTheCycle) {
  auto s = Session::load(temp_model("mlp-scorer"));
  for (int threads : {1, 2}) {
    SessionOptions o;
    o.threads = threads;
    s->compile(o);
    const std::vector<float> want = run_outputs(*s);
    EXPECT_FALSE(s->last_deadline().overrun);
    const size_t nodes = s->plan().nodes().size();
    ASSERT_GE(nodes, 3u);
    // 1 us: passed before the second node starts. Without stop the run completes, same bytes.
    s->set_deadline(0.001, false);
    EXPECT_EQ(run_outputs(*s), want);
    Session::DeadlineReport d = s->last_deadline();
    EXPECT_TRUE(d.overrun);
    EXPECT_FALSE(d.stopped);
    EXPECT_LT(d.first_late_node, nodes);
    EXPECT_GT(d.over_ms, 0.0);
    // With stop: no node starts after the deadline.
    s->set_deadline(0.001, true);
    s->run();
    d = s->last_deadline();
    EXPECT_TRUE(d.overrun && d.stopped) << threads << " threads";
    EXPECT_LT(d.first_late_node, nodes);
    // A generous deadline is not reported.
    s->set_deadline(60000, true);
    EXPECT_EQ(run_outputs(*s), want);
    EXPECT_FALSE(s->last_deadline().overrun);
    s->set_deadline(0, false);
  }
  EXPECT_THROW(s->set_deadline(-1, false), Error);
}

TEST(Session, BudgetTooSmallFailsSayingHowMuchIsNeeded) {
  auto s = Session::load(temp_model("mlp-tiny"));
  SessionOptions o;
  o.budget_bytes = 1000;
  try {
    s->compile(o);
    FAIL() << "expected the budget to be refused";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("too small"), std::string::npos) << msg;
    EXPECT_NE(msg.find("needs"), std::string::npos) << msg;
  }
  // The budget the message asks for is enough.
  SessionOptions unlimited;
  s->compile(unlimited);
  o.budget_bytes = s->plan().budget_need();
  EXPECT_NO_THROW(s->compile(o));
}

TEST(Session, WeightsCountAgainstTheBudgetOnlyWhenAsked) {
  auto s = Session::load(temp_model("mlp-tiny"));
  SessionOptions o;
  s->compile(o);
  const uint64_t arena_only = s->plan().budget_need();
  o.budget_bytes = arena_only;
  EXPECT_NO_THROW(s->compile(o));
  o.budget_includes_weights = true;
  EXPECT_THROW(s->compile(o), Error);
  o.budget_bytes = arena_only + s->plan().weight_bytes();
  EXPECT_NO_THROW(s->compile(o));
}

TEST(Session, OutputIsIdenticalAtEveryLevelAndThreadCount) {
  const std::string path = temp_model("mlp-tiny");
  auto ref = Session::load(path);
  SessionOptions o;
  o.level = Level::scalar;
  o.threads = 1;
  ref->compile(o);
  fill(*ref);
  ref->run();
  const TensorRef y0 = ref->output("y");
  const std::vector<unsigned char> expect(static_cast<unsigned char*>(y0.data),
                                          static_cast<unsigned char*>(y0.data) + y0.nbytes());
  for (int li = 0; li < kLevelCount; ++li) {
    const Level level = static_cast<Level>(li);
    if (!supports_level(host_cpu_features(), level)) continue;
    for (int threads : {1, 2, 3}) {
      auto s = Session::load(path);
      o.level = level;
      o.threads = threads;
      s->compile(o);
      fill(*s);
      s->run();
      const TensorRef y = s->output("y");
      ASSERT_EQ(y.nbytes(), expect.size());
      EXPECT_EQ(std::memcmp(y.data, expect.data(), expect.size()), 0)
          << "level " << level_name(level) << " threads " << threads;
    }
  }
}

TEST(Session, RunNodesInConsecutiveRangesIsOneRun) {
  const std::string path = temp_model("mlp-tiny");
  SessionOptions o;
  o.threads = 1;
  auto ref = Session::load(path);
  ref->compile(o);
  fill(*ref);
  ref->run();
  auto s = Session::load(path);
  s->compile(o);
  fill(*s);
  const size_t n = s->plan().nodes().size();
  ASSERT_GE(n, 2u);
  s->run_nodes(0, n / 2);
  s->run_nodes(n / 2, n / 2);  // empty
  s->run_nodes(n / 2, n);
  const TensorRef y0 = ref->output("y"), y = s->output("y");
  ASSERT_EQ(y.nbytes(), y0.nbytes());
  EXPECT_EQ(std::memcmp(y.data, y0.data, y.nbytes()), 0);
  EXPECT_THROW(s->run_nodes(0, n + 1), Error);
  EXPECT_THROW(s->run_nodes(1, 0), Error);
  o.threads = 2;
  s->compile(o);
  EXPECT_THROW(s->run_nodes(0, n), Error);  // one-thread sessions only
}

TEST(Session, MlpAgreesWithADoublePrecisionForwardPass) {
  const std::string path = temp_model("mlp-tiny");
  auto s = Session::load(path);
  s->compile(SessionOptions{});
  fill(*s);
  s->run();
  const ModelFile& m = s->model();
  const int64_t rows = m.get_int("diffvla_pp.mlp.rows");
  std::vector<int64_t> dims = {m.get_int("diffvla_pp.mlp.input_dim")};
  for (int64_t h : m.get_int_array("diffvla_pp.mlp.hidden_dims")) dims.push_back(h);
  dims.push_back(m.get_int("diffvla_pp.mlp.output_dim"));
  const TensorRef x = s->input("x");
  std::vector<double> act(x.f32(), x.f32() + x.numel());
  for (size_t l = 0; l + 1 < dims.size(); ++l) {
    const int64_t K = dims[l], N = dims[l + 1];
    const std::string p = "mlp.layers." + std::to_string(l);
    // Read the packed panels back through the documented layout.
    const float* w = static_cast<const float*>(m.tensor(p + ".weight").data);
    const float* b = static_cast<const float*>(m.tensor(p + ".bias").data);
    std::vector<double> next(static_cast<size_t>(rows * N));
    for (int64_t r = 0; r < rows; ++r) {
      for (int64_t n = 0; n < N; ++n) {
        double acc = b[n];
        for (int64_t k = 0; k < K; ++k)
          acc += act[static_cast<size_t>(r * K + k)] * w[(n / kGemmNR) * K * kGemmNR + k * kGemmNR + n % kGemmNR];
        if (l + 2 < dims.size()) acc = std::max(acc, 0.0);
        next[static_cast<size_t>(r * N + n)] = acc;
      }
    }
    act.swap(next);
  }
  const TensorRef y = s->output("y");
  // Each layer's fp32 dot products of length <= 128 with |terms| <= ~1 carry an error well below
  // 1e-4 (K * 2^-24 * sum|a w|); four layers stay below 1e-4 absolute.
  for (int64_t i = 0; i < y.numel(); ++i) ASSERT_NEAR(y.f32()[i], act[static_cast<size_t>(i)], 1e-4) << i;
}

TEST(Plan, MlpArenaIsWithinTenPercentOfItsLowerBound) {
  for (const char* config : {"mlp-tiny", "mlp-scorer"}) {
    auto s = Session::load(temp_model(config));
    s->compile(SessionOptions{});
    const Plan& p = s->plan();
    const double ratio = static_cast<double>(p.arena_bytes()) / static_cast<double>(p.arena_lower_bound());
    std::printf("%s: arena %llu B, lower bound %llu B, ratio %.4f\n", config,
                static_cast<unsigned long long>(p.arena_bytes()),
                static_cast<unsigned long long>(p.arena_lower_bound()), ratio);
    EXPECT_LE(ratio, 1.10) << config;
    EXPECT_GE(p.arena_bytes(), p.arena_lower_bound());
  }
}

TEST(Plan, DumpsNameEveryNodeWithItsKernelAndTheTotals) {
  auto s = Session::load(temp_model("mlp-tiny"));
  s->compile(SessionOptions{});
  const Plan& p = s->plan();
  const std::string table = p.table(), json = p.json();
  for (const Node& n : p.graph().nodes()) {
    EXPECT_NE(table.find(n.name), std::string::npos) << n.name;
    EXPECT_NE(json.find("\"name\":\"" + n.name + "\""), std::string::npos) << n.name;
  }
  EXPECT_NE(table.find("lower bound"), std::string::npos);
  EXPECT_NE(json.find("\"arena_lower_bound_bytes\":" + std::to_string(p.arena_lower_bound())), std::string::npos);
  EXPECT_NE(json.find("\"kernels\":[\"gemm_f32_"), std::string::npos);
}

TEST(Session, ForeignLevelIsRefused) {
  auto s = Session::load(temp_model("mlp-tiny"));
  SessionOptions o;
#if defined(__x86_64__)
  o.level = Level::neon;
#else
  o.level = Level::avx2;
#endif
  EXPECT_THROW(s->compile(o), Error);
}

TEST(Session, MalformedHyperParametersAreRejectedWithTheTensorName) {
  // A file whose hyper-parameters disagree with its tensors: built by hand.
  ModelWriter w;
  w.set_string("diffvla_pp.config", "broken");
  w.set_string("diffvla_pp.graph", "mlp");
  w.set_i64("diffvla_pp.mlp.rows", 4);
  w.set_i64("diffvla_pp.mlp.input_dim", 8);
  w.set_i64("diffvla_pp.mlp.output_dim", 16);
  w.set_i64_array("diffvla_pp.mlp.hidden_dims", {});
  std::vector<float> packed(static_cast<size_t>(gemm_f32_packed_size(9, 16)), 0.0f);
  std::vector<float> bias(16, 0.0f);
  w.add_tensor("mlp.layers.0.weight", DType::f32, {16, 9}, packed.data(), packed.size() * 4, "gemm_f32_nr16");
  w.add_tensor("mlp.layers.0.bias", DType::f32, {16}, bias.data(), bias.size() * 4);
  const std::string path = ::testing::TempDir() + "/broken_" + std::to_string(::getpid()) + ".dvr";
  w.write(path);
  auto s = Session::load(path);
  try {
    s->compile(SessionOptions{});
    FAIL() << "expected the shape mismatch to be reported";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mlp.layers.0.weight"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace dvr
