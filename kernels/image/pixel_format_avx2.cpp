// Row converters and image_to_rgb, AVX2: the instantiations of pixel_simd.h over 8 int32 lanes
// (one pixel each) and a byte-shuffle BGR swap of 5 pixels per 16-byte half.
#include <immintrin.h>

#include "kernels/image/pixel_simd.h"

namespace dvr {

namespace {

struct Avx2Pixels {
  using I = __m256i;
  static constexpr int W = 8;
  static constexpr int kBgrStep = 10, kBgrSpan = 11;  // two 16-byte windows at 0 and 15 bytes

  static I splat(int32_t v) { return _mm256_set1_epi32(v); }
  static I add(I a, I b) { return _mm256_add_epi32(a, b); }
  static I sub(I a, I b) { return _mm256_sub_epi32(a, b); }
  static I mul(I a, I b) { return _mm256_mullo_epi32(a, b); }
  static I sar8(I a) { return _mm256_srai_epi32(a, 8); }
  static I clamp255(I a) {
    return _mm256_min_epi32(_mm256_max_epi32(a, _mm256_setzero_si256()), _mm256_set1_epi32(255));
  }

  static I load_y(const uint8_t* p) {
    return _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p)));
  }
  static void load_uv(const uint8_t* p, I& u, I& v) {
    const __m128i b = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(p));  // u0 v0 .. u3 v3
    const __m128i s =
        _mm_shuffle_epi8(b, _mm_setr_epi8(0, 0, 2, 2, 4, 4, 6, 6, 1, 1, 3, 3, 5, 5, 7, 7));
    u = _mm256_cvtepu8_epi32(s);
    v = _mm256_cvtepu8_epi32(_mm_srli_si128(s, 8));
  }
  static void store_rgb(uint8_t* p, I r, I g, I b) {
    // Each lane [r, g, b, 0]; drop the zero bytes within each 128-bit half (12 bytes each), then
    // move the two 12-byte groups together: 24 bytes.
    const I px =
        _mm256_or_si256(r, _mm256_or_si256(_mm256_slli_epi32(g, 8), _mm256_slli_epi32(b, 16)));
    const I packed = _mm256_shuffle_epi8(
        px, _mm256_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1, 0, 1, 2, 4, 5,
                             6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1));
    const I joined = _mm256_permutevar8x32_epi32(packed, _mm256_setr_epi32(0, 1, 2, 4, 5, 6, 3, 7));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(p), _mm256_castsi256_si128(joined));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(p + 16), _mm256_extracti128_si256(joined, 1));
  }

  // Bytes [0, 15) of each window are 5 pixels, swapped; its byte 15 is undefined and is written
  // again by the second window (bytes 15 .. 30) or by the next step (byte 30).
  static void bgr_block(const uint8_t* src, uint8_t* dst) {
    const __m128i swap = _mm_setr_epi8(2, 1, 0, 5, 4, 3, 8, 7, 6, 11, 10, 9, 14, 13, 12, 15);
    const __m128i lo = _mm_loadu_si128(reinterpret_cast<const __m128i*>(src));
    const __m128i hi = _mm_loadu_si128(reinterpret_cast<const __m128i*>(src + 15));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(dst), _mm_shuffle_epi8(lo, swap));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + 15), _mm_shuffle_epi8(hi, swap));
  }
};

}  // namespace

void nv12_row_to_rgb_avx2(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out) {
  pixel_simd::nv12_row_to_rgb<Avx2Pixels>(y, uv, w, out);
}

void bgr_row_to_rgb_avx2(const uint8_t* bgr, int32_t w, uint8_t* out) {
  pixel_simd::bgr_row_to_rgb<Avx2Pixels>(bgr, w, out);
}

void image_to_rgb_avx2(const ImageView& v, int32_t h, int32_t w, uint8_t* out) {
  pixel_detail::image_to_rgb(v, h, w, out, {nv12_row_to_rgb_avx2, bgr_row_to_rgb_avx2});
}

}  // namespace dvr
