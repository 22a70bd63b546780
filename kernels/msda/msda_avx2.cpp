// AVX2 + FMA msda: msda_simd.h over 8-lane vectors with OffsetTaps (a branch per sample on its
// inside corners), corner weights broadcast from a table planar by corner, up to 4 heads' sums
// interleaved in at most 14 of the 16 registers. (Prefetching the next item's value rows was
// tried: no measurable gain, about 10 more instructions per sample.)
#include <immintrin.h>

#include "kernels/msda/msda_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct MsdaAvx2 : simd::Avx2 {
  static constexpr bool kBranchFree = false, kOutOfLineItems = true;
  static constexpr int kMaxGroup = 4, kAccumulators = 14;

  using IM = I;
  static I iload(const int32_t* p) { return _mm256_load_si256(reinterpret_cast<const I*>(p)); }
  static void istore(int32_t* p, I v) { _mm256_store_si256(reinterpret_cast<I*>(p), v); }
  static I imul(I a, I b) { return _mm256_mullo_epi32(a, b); }
  static IM igreater(I a, I b) { return _mm256_cmpgt_epi32(a, b); }
  static IM iand(IM a, IM b) { return _mm256_and_si256(a, b); }
  static I bit_where(IM m, int32_t bit) { return _mm256_and_si256(m, isplat(bit)); }
  static I ior(I a, I b) { return _mm256_or_si256(a, b); }

  static V floor(V v) { return _mm256_round_ps(v, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC); }
  static I to_int(V v) { return _mm256_cvttps_epi32(v); }
  // (a > b) ? a : b and (a < b) ? a : b exactly (msda_simd.h).
  static V select_greater(V a, V b) { return _mm256_max_ps(a, b); }
  static V select_less(V a, V b) { return _mm256_min_ps(a, b); }

  static I lanes_below(int count) {
    return _mm256_cmpgt_epi32(isplat(count), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static V load_first(const float* p, int count) {
    return count >= 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, lanes_below(count));
  }
  static void load_uv(const float* loc, int count, V* u, V* v) {
    V lo, hi;
    if (count >= 8) {
      lo = _mm256_loadu_ps(loc);
      hi = _mm256_loadu_ps(loc + 8);
    } else {
      lo = _mm256_maskload_ps(loc, lanes_below(2 * count));
      hi = _mm256_maskload_ps(loc + 8, lanes_below(2 * count - 8));
    }
    // lo = u0 v0 u1 v1 | u2 v2 u3 v3,  hi = u4 v4 u5 v5 | u6 v6 u7 v7
    const V us = _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0));  // u0 u1 u4 u5 | u2 u3 u6 u7
    const V vs = _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1));
    *u = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(us), _MM_SHUFFLE(3, 1, 2, 0)));
    *v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(vs), _MM_SHUFFLE(3, 1, 2, 0)));
  }
  static void add_ref(const float* ref, int anchors, const int32_t* anchor2, V* u, V* v) {
    const I a2 = iload(anchor2);
    if (anchors <= 4) {
      // The pair's anchors fit one register: permutes instead of gathers.
      const V r = _mm256_maskload_ps(ref, lanes_below(2 * anchors));
      *u = _mm256_add_ps(_mm256_permutevar8x32_ps(r, a2), *u);
      *v = _mm256_add_ps(_mm256_permutevar8x32_ps(r, _mm256_add_epi32(a2, isplat(1))), *v);
    } else {
      *u = _mm256_add_ps(_mm256_i32gather_ps(ref, a2, 4), *u);
      *v = _mm256_add_ps(_mm256_i32gather_ps(ref + 1, a2, 4), *v);
    }
  }

  // Corner k of sample s at w[k * kItemPad + s].
  static void store_weights(float* w, int j, V w0, V w1, V w2, V w3) {
    _mm256_store_ps(w + j, w0);
    _mm256_store_ps(w + kItemPad + j, w1);
    _mm256_store_ps(w + 2 * kItemPad + j, w2);
    _mm256_store_ps(w + 3 * kItemPad + j, w3);
  }
  using SampleWeights = const float*;
  static SampleWeights sample_weights(const float* w, int s) { return w + s; }
  template <int K>
  static V fma_weight(SampleWeights w, V x, V acc) {
    return _mm256_fmadd_ps(_mm256_set1_ps(w[K * kItemPad]), x, acc);
  }
};

}  // namespace

void msda_avx2(const MsdaArgs& a, ThreadSlice ts) { msda_simd::msda<MsdaAvx2>(a, ts); }

void msda_cameras_avx2(const MsdaCamerasArgs& a, ThreadSlice ts) {
  msda_simd::msda_cameras<MsdaAvx2>(a, ts);
}

}  // namespace dvr
