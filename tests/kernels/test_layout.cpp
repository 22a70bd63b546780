// concat and upsample_nearest2x copy exactly the bytes their definitions name, whatever the thread
// count (every share of the output is written by one call and the shares cover it).
#include <gtest/gtest.h>

#include <cstring>
#include <numeric>
#include <vector>

#include "kernels/layout/layout.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

std::vector<unsigned char> bytes_from(size_t n, unsigned seed) {
  std::vector<unsigned char> v(n);
  for (size_t i = 0; i < n; ++i)
    v[i] = static_cast<unsigned char>((i * 131 + seed * 17 + (i >> 8)) & 0xff);
  return v;
}

TEST(Concat, RowsAreThePartsInOrderForAnyThreadCount) {
  struct Case {
    int64_t outer;
    std::vector<int64_t> bytes;
  };
  const std::vector<Case> cases = {
      {1, {4}},         {1, {3000, 17, 900, 1}},
      {7, {12, 32, 4}}, {100, {64, 32, 32, 32}},
      {513, {4, 4, 4}}, {2, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18}}};
  for (const Case& c : cases) {
    std::vector<std::vector<unsigned char>> parts;
    ConcatArgs a;
    a.outer = c.outer;
    a.parts = static_cast<int32_t>(c.bytes.size());
    for (size_t i = 0; i < c.bytes.size(); ++i) {
      parts.push_back(bytes_from(static_cast<size_t>(c.outer * c.bytes[i]), unsigned(i + 1)));
      a.src[i] = parts.back().data();
      a.bytes[i] = c.bytes[i];
    }
    std::vector<unsigned char> want;
    for (int64_t o = 0; o < c.outer; ++o)
      for (size_t i = 0; i < parts.size(); ++i)
        want.insert(want.end(), parts[i].begin() + o * c.bytes[i],
                    parts[i].begin() + (o + 1) * c.bytes[i]);
    for (const KernelVariant& v : host_exact_variants("concat")) {
      for (int nth = 1; nth <= 5; ++nth) {
        std::vector<unsigned char> got(want.size(), 0xcd);
        a.dst = got.data();
        for (int ith = 0; ith < nth; ++ith) v.as<ConcatFn>()(a, {ith, nth});
        ASSERT_EQ(got, want) << v.name << " outer=" << c.outer << " threads=" << nth;
      }
    }
  }
}

TEST(UpsampleNearest2x, EveryOutputPixelCopiesItsSourcePixel) {
  const int64_t batch = 2, H = 3, W = 5, C = 7;
  std::vector<float> x(static_cast<size_t>(batch * H * W * C));
  std::iota(x.begin(), x.end(), 0.5f);
  for (const KernelVariant& v : host_exact_variants("upsample_nearest2x")) {
    for (int nth : {1, 2, 4}) {
      std::vector<float> y(x.size() * 4, -1.0f);
      for (int ith = 0; ith < nth; ++ith)
        v.as<UpsampleNearest2xFn>()({batch, H, W, C, x.data(), y.data()}, {ith, nth});
      for (int64_t b = 0; b < batch; ++b)
        for (int64_t oy = 0; oy < 2 * H; ++oy)
          for (int64_t ox = 0; ox < 2 * W; ++ox)
            for (int64_t c = 0; c < C; ++c)
              ASSERT_EQ(y[static_cast<size_t>(((b * 2 * H + oy) * 2 * W + ox) * C + c)],
                        x[static_cast<size_t>(((b * H + oy / 2) * W + ox / 2) * C + c)])
                  << v.name << " threads=" << nth;
    }
  }
}

}  // namespace
}  // namespace dvr
