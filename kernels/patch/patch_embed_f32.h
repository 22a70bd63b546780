#pragma once
// ViT patch embedding (CLIP: 14 x 14 patches, stride 14, no bias) with the class token and the
// position embedding:
//
//   out[0, d]     = class_embedding[d] + pos[0, d]
//   out[1 + i, d] = sum_k patch_i[k] * W[k, d]  +  pos[1 + i, d]
//
// for patch i = py * GW + px (row-major over the GH x GW grid, GH = H / P, GW = W / P; pixels past
// the last whole patch are ignored, as by a stride-P convolution) and k = (ky * P + kx) * C + c,
// patch_i[k] = image[py * P + ky, px * P + kx, c].
//
// Layouts: image HWC float (already normalised), row stride W * C; out [1 + GH * GW][D] row-major;
// pos [1 + GH * GW][D]; W is the K x D matrix (K = P * P * C, rows in (ky, kx, c) order, c fastest)
// packed with gemm_f32_pack (column panels of 16, k-major); patch_embed_f32_pack_weights writes it
// from a PyTorch Conv2d weight [D][C][P][P].
//
// Canonical order (exact profile): acc = +0; for k ascending: acc = fma(patch_i[k], W[k, d], acc);
// then acc + pos[1 + i, d]. Threads split the patch GEMM like gemm_f32; thread 0 writes row 0.
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

struct PatchEmbedF32Args {
  int64_t H = 0, W = 0, C = 3;
  int64_t patch = 14;
  int64_t D = 0;
  const float* image = nullptr;
  const float* W_packed = nullptr;
  const float* class_embedding = nullptr;     // D values
  const float* position_embedding = nullptr;  // (1 + patches) x D
  float* out = nullptr;                       // (1 + patches) x D
  float* scratch = nullptr;  // patch_embed_f32_scratch_bytes(args, nth) bytes, or nullptr (slower)
};

using PatchEmbedF32Fn = void (*)(const PatchEmbedF32Args& args, ThreadSlice ts);

inline int64_t patch_embed_f32_patches(const PatchEmbedF32Args& a) {
  return (a.H / a.patch) * (a.W / a.patch);
}

// Floats of packed weights: gemm_f32_packed_size(P * P * C, D).
int64_t patch_embed_f32_packed_size(int64_t C, int64_t patch, int64_t D);
// Packs a PyTorch Conv2d weight [D][C][P][P] into `out`.
void patch_embed_f32_pack_weights(const float* w_dcpp, int64_t C, int64_t patch, int64_t D,
                                  float* out);
size_t patch_embed_f32_scratch_bytes(const PatchEmbedF32Args& args, int nth);

void patch_embed_f32_scalar(const PatchEmbedF32Args& args, ThreadSlice ts);
void patch_embed_f32_avx2(const PatchEmbedF32Args& args, ThreadSlice ts);
void patch_embed_f32_avx512(const PatchEmbedF32Args& args, ThreadSlice ts);
void patch_embed_f32_neon(const PatchEmbedF32Args& args, ThreadSlice ts);

}  // namespace dvr
