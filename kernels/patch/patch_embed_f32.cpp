// Weight packing, scratch size and the SIMD variants of patch_embed_f32 (see patch_embed_f32.h):
// the patch rows feed the ISA's blocked GEMM directly, with the position embedding as the
// epilogue's addend matrix. The code here only gathers and adds; the ISA code is in the GEMM.
#include "kernels/patch/patch_embed_f32.h"

#include <algorithm>

#include "kernels/gemm/gemm_f32_blocked.h"

namespace dvr {

namespace {

// Row i of the patch matrix: for each ky, P * C contiguous floats of the image row.
class PatchRows final : public GemmF32RowSource {
 public:
  explicit PatchRows(const PatchEmbedF32Args& a) : a_(a), gw_(a.W / a.patch) {}

  void pack(int64_t row0, int rows, int64_t k0, int64_t kc, float* dst) const override {
    const int64_t run_len = a_.patch * a_.C;  // one patch row (kx, c)
    for (int i = 0; i < rows; ++i) {
      const int64_t py = (row0 + i) / gw_, px = (row0 + i) % gw_;
      int64_t ky = k0 / run_len, off = k0 % run_len;
      for (int64_t k = 0; k < kc;) {
        const int64_t run = std::min(run_len - off, kc - k);
        const float* src = a_.image + ((py * a_.patch + ky) * a_.W + px * a_.patch) * a_.C + off;
        float* d = dst + k * rows + i;
        for (int64_t j = 0; j < run; ++j) d[j * rows] = src[j];
        k += run;
        off = 0;
        ++ky;
      }
    }
  }

 private:
  const PatchEmbedF32Args& a_;
  int64_t gw_;
};

using BlockedFn = void (*)(const GemmF32BlockedArgs&, ThreadSlice);

void patch_embed_blocked(const PatchEmbedF32Args& a, ThreadSlice ts, BlockedFn blocked) {
  if (ts.ith == 0) {
    for (int64_t d = 0; d < a.D; ++d) a.out[d] = a.class_embedding[d] + a.position_embedding[d];
  }
  const PatchRows rows(a);
  GemmF32BlockedArgs g;
  g.M = patch_embed_f32_patches(a);
  g.N = a.D;
  g.K = a.patch * a.patch * a.C;
  g.A = &rows;
  g.W_packed = a.W_packed;
  g.add = a.position_embedding + a.D;
  g.add_ld = a.D;
  g.C = a.out + a.D;
  g.ldc = a.D;
  g.act = GemmAct::none;
  g.scratch = a.scratch;
  blocked(g, ts);
}

}  // namespace

int64_t patch_embed_f32_packed_size(int64_t C, int64_t patch, int64_t D) {
  return gemm_f32_packed_size(patch * patch * C, D);
}

void patch_embed_f32_pack_weights(const float* w_dcpp, int64_t C, int64_t patch, int64_t D,
                                  float* out) {
  const int64_t K = patch * patch * C;
  const int64_t panels = (D + kGemmNR - 1) / kGemmNR;
  for (int64_t p = 0; p < panels; ++p) {
    for (int64_t k = 0; k < K; ++k) {
      const int64_t ky = k / (patch * C), kx = k / C % patch, c = k % C;
      for (int64_t j = 0; j < kGemmNR; ++j) {
        const int64_t d = p * kGemmNR + j;
        out[(p * K + k) * kGemmNR + j] =
            d < D ? w_dcpp[((d * C + c) * patch + ky) * patch + kx] : 0.0f;
      }
    }
  }
}

size_t patch_embed_f32_scratch_bytes(const PatchEmbedF32Args& a, int nth) {
  return gemm_f32_scratch_bytes(patch_embed_f32_patches(a), a.D, a.patch * a.patch * a.C, nth);
}

#if defined(__x86_64__)
void patch_embed_f32_avx2(const PatchEmbedF32Args& args, ThreadSlice ts) {
  patch_embed_blocked(args, ts, gemm_f32_blocked_avx2);
}
void patch_embed_f32_avx512(const PatchEmbedF32Args& args, ThreadSlice ts) {
  patch_embed_blocked(args, ts, gemm_f32_blocked_avx512);
}
#else
void patch_embed_f32_neon(const PatchEmbedF32Args& args, ThreadSlice ts) {
  patch_embed_blocked(args, ts, gemm_f32_blocked_neon);
}
#endif

}  // namespace dvr
