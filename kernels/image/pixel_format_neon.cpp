// Row converters and image_to_rgb, NEON: the instantiations of pixel_simd.h over 8 int32 lanes
// (two registers, one pixel each) with de-interleaving loads and interleaving stores (vld3/vst3).
#include <arm_neon.h>

#include "kernels/image/pixel_simd.h"

namespace dvr {

namespace {

struct NeonPixels {
  struct I {
    int32x4_t lo, hi;
  };
  static constexpr int W = 8;
  static constexpr int kBgrStep = 16, kBgrSpan = 16;

  static I splat(int32_t v) { return {vdupq_n_s32(v), vdupq_n_s32(v)}; }
  static I add(I a, I b) { return {vaddq_s32(a.lo, b.lo), vaddq_s32(a.hi, b.hi)}; }
  static I sub(I a, I b) { return {vsubq_s32(a.lo, b.lo), vsubq_s32(a.hi, b.hi)}; }
  static I mul(I a, I b) { return {vmulq_s32(a.lo, b.lo), vmulq_s32(a.hi, b.hi)}; }
  static I sar8(I a) { return {vshrq_n_s32(a.lo, 8), vshrq_n_s32(a.hi, 8)}; }
  static I clamp255(I a) {
    const int32x4_t z = vdupq_n_s32(0), m = vdupq_n_s32(255);
    return {vminq_s32(vmaxq_s32(a.lo, z), m), vminq_s32(vmaxq_s32(a.hi, z), m)};
  }

  static I widen(uint8x8_t b) {
    const uint16x8_t h = vmovl_u8(b);
    return {vreinterpretq_s32_u32(vmovl_u16(vget_low_u16(h))),
            vreinterpretq_s32_u32(vmovl_u16(vget_high_u16(h)))};
  }
  static uint8x8_t narrow(I a) {
    return vmovn_u16(vcombine_u16(vmovn_u32(vreinterpretq_u32_s32(a.lo)),
                                  vmovn_u32(vreinterpretq_u32_s32(a.hi))));
  }

  static I load_y(const uint8_t* p) { return widen(vld1_u8(p)); }
  static void load_uv(const uint8_t* p, I& u, I& v) {
    const uint8x8_t b = vld1_u8(p);                            // u0 v0 .. u3 v3
    const uint8x8_t us = vuzp1_u8(b, b), vs = vuzp2_u8(b, b);  // u0 .. u3 (twice), v0 .. v3
    u = widen(vzip1_u8(us, us));                               // u0 u0 u1 u1 u2 u2 u3 u3
    v = widen(vzip1_u8(vs, vs));
  }
  static void store_rgb(uint8_t* p, I r, I g, I b) {
    uint8x8x3_t t;
    t.val[0] = narrow(r);
    t.val[1] = narrow(g);
    t.val[2] = narrow(b);
    vst3_u8(p, t);
  }

  static void bgr_block(const uint8_t* src, uint8_t* dst) {
    uint8x16x3_t t = vld3q_u8(src);
    const uint8x16_t b = t.val[0];
    t.val[0] = t.val[2];
    t.val[2] = b;
    vst3q_u8(dst, t);
  }
};

}  // namespace

void nv12_row_to_rgb_neon(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out) {
  pixel_simd::nv12_row_to_rgb<NeonPixels>(y, uv, w, out);
}

void bgr_row_to_rgb_neon(const uint8_t* bgr, int32_t w, uint8_t* out) {
  pixel_simd::bgr_row_to_rgb<NeonPixels>(bgr, w, out);
}

void image_to_rgb_neon(const ImageView& v, int32_t h, int32_t w, uint8_t* out) {
  pixel_detail::image_to_rgb(v, h, w, out, {nv12_row_to_rgb_neon, bgr_row_to_rgb_neon});
}

}  // namespace dvr
