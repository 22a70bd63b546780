// Reference patch embedding: one output at a time in the canonical order of patch_embed_f32.h.
// Threads split the patch rows; thread 0 also writes the class row.
#include <cmath>

#include "kernels/gemm/gemm_f32.h"
#include "kernels/patch/patch_embed_f32.h"

namespace dvr {

void patch_embed_f32_scalar(const PatchEmbedF32Args& a, ThreadSlice ts) {
  if (ts.ith == 0) {
    for (int64_t d = 0; d < a.D; ++d) a.out[d] = a.class_embedding[d] + a.position_embedding[d];
  }
  const int64_t gw = a.W / a.patch;
  const int64_t K = a.patch * a.patch * a.C;
  const Range patches = split_range(patch_embed_f32_patches(a), ts);
  for (int64_t i = patches.begin; i < patches.end; ++i) {
    const int64_t py = i / gw, px = i % gw;
    for (int64_t d = 0; d < a.D; ++d) {
      const float* wcol = a.W_packed + (d / kGemmNR) * K * kGemmNR + d % kGemmNR;
      float acc = 0.0f;
      for (int64_t k = 0; k < K; ++k) {
        const int64_t ky = k / (a.patch * a.C), kx = k / a.C % a.patch, c = k % a.C;
        const float x = a.image[((py * a.patch + ky) * a.W + px * a.patch + kx) * a.C + c];
        acc = std::fma(x, wcol[k * kGemmNR], acc);
      }
      a.out[(1 + i) * a.D + d] = acc + a.position_embedding[(1 + i) * a.D + d];
    }
  }
}

}  // namespace dvr
