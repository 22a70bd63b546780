#include <gtest/gtest.h>

#include <set>

#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "kernels/core/slice.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

TEST(SplitRange, CoversEveryIndexExactlyOnce) {
  for (int64_t n : {0, 1, 7, 16, 17, 1000}) {
    for (int64_t grain : {1, 4, 16}) {
      for (int nth = 1; nth <= 5; ++nth) {
        int64_t next = 0;
        for (int ith = 0; ith < nth; ++ith) {
          const Range r = split_range(n, {ith, nth}, grain);
          if (r.empty()) continue;
          EXPECT_EQ(r.begin, next) << "n=" << n << " grain=" << grain << " nth=" << nth;
          if (r.end != n) {
            EXPECT_EQ(r.end % grain, 0);
          }
          next = r.end;
        }
        EXPECT_EQ(next, n) << "n=" << n << " grain=" << grain << " nth=" << nth;
      }
    }
  }
}

TEST(Level, ParseRoundTripsEveryName) {
  for (int i = 0; i < kLevelCount; ++i) {
    Level l;
    ASSERT_TRUE(parse_level(level_name(static_cast<Level>(i)), &l));
    EXPECT_EQ(static_cast<int>(l), i);
  }
  Level l;
  EXPECT_FALSE(parse_level("sse9", &l));
}

TEST(Level, IncludesOnlyLowerLevelsOfTheSameArchitecture) {
  EXPECT_TRUE(level_includes(Level::avx512, Level::avx2));
  EXPECT_TRUE(level_includes(Level::avx2, Level::scalar));
  EXPECT_FALSE(level_includes(Level::avx2, Level::avx512));
  EXPECT_FALSE(level_includes(Level::scalar, Level::avx2));
  EXPECT_FALSE(level_includes(Level::avx512, Level::neon));
  EXPECT_TRUE(level_includes(Level::neon_i8mm, Level::neon_dotprod));
}

TEST(CpuFeatures, HostSupportsItsBestLevelAndScalar) {
  const CpuFeatures& f = host_cpu_features();
  EXPECT_TRUE(supports_level(f, Level::scalar));
  EXPECT_TRUE(supports_level(f, best_level(f)));
#if defined(__x86_64__)
  // The build's baseline is AVX2 + FMA + F16C; a machine running these tests has them.
  EXPECT_TRUE(supports_level(f, Level::avx2)) << describe_cpu(f);
#else
  EXPECT_TRUE(supports_level(f, Level::neon)) << describe_cpu(f);
#endif
}

TEST(Registry, EveryOpHasAScalarReference) {
  std::set<std::string> ops, with_scalar;
  for (const KernelVariant& kv : all_kernel_variants()) {
    ops.insert(kv.op);
    if (level_is_scalar(kv.level) && kv.profile == Profile::exact) with_scalar.insert(kv.op);
  }
  EXPECT_FALSE(ops.empty());
  EXPECT_EQ(ops, with_scalar);
}

TEST(Registry, ForcedScalarTableUsesOnlyScalarVariants) {
  const KernelTable& t = kernel_table(Level::scalar, Profile::exact);
  ASSERT_NE(t.gemm_f32, nullptr);
  EXPECT_STREQ(t.gemm_f32_variant, "gemm_f32_scalar");
}

TEST(Registry, UnsupportedLevelIsRefusedWithAMessage) {
#if defined(__x86_64__)
  const Level foreign = Level::neon;
#else
  const Level foreign = Level::avx2;
#endif
  try {
    kernel_table(foreign, Profile::exact);
    FAIL() << "expected dvr::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not supported by this CPU"), std::string::npos);
  }
}

}  // namespace
}  // namespace dvr
