#pragma once
// The SIMD form of msda.h (msda and msda_cameras), written once over a vector-traits type T and
// instantiated by msda_avx2.cpp, msda_avx512.cpp and msda_neon.cpp, each with its own ISA flags.
// T derives from the float traits of kernels/simd/ (vec_avx2.h, ...) and lives in an anonymous
// namespace there, so every instantiation stays inside its file.
//
// The walk (msda_walk.h) goes item by item: a group of heads of one query (msda) or of one
// (query, camera) pair (msda_cameras). Per item:
//   build_taps       the taps of the item's heads * L * P samples, W at a time: lane by lane the
//                    canonical formula of bilinear.h, into a tap table;
//   accumulate_item  lanes over the channels: per head ceil(D / W) accumulators, samples in order,
//                    corners in canonical order. G heads' sums are independent chains interleaved
//                    sample by sample, which hides the FMA latency of one chain (4 corners x 4
//                    cycles per sample) without changing any head's order.
//
// Exactness: every lane performs the IEEE operations of the canonical order of msda.h (taps:
// lane = sample; accumulation: lane = channel) and nothing else, so the arithmetic of a lane never
// depends on W, on G or on the tap table form below; every variant is bit-identical to
// msda_scalar.cpp. The tap clamp (x > lo) ? x : lo, (x < hi) ? x : hi is T::select_greater /
// T::select_less; the x86 traits implement them with max/min, which is the same for every input:
// MAXPS computes (a > b) ? a : b, MINPS (a < b) ? a : b, and both return their second operand b
// when either is NaN or both are zeros, exactly as the compare-and-select does.
//
// Where the ISAs differ, and why:
//   Tap table form (T::kBranchFree). OffsetTaps (AVX2, NEON): per sample two corner offsets and
//     an inside bit mask; accumulating a sample branches on it (all four corners inside, none, or
//     corner by corner). PointerTaps (AVX-512): per corner a pointer and a weight, a corner outside
//     the map pointing at kZeros with the weight -0.0f (msda_walk.h), so the accumulation has no
//     branch; building it widens the offsets to 64-bit addresses under masks, cheap with
//     AVX-512's mask registers and 32 vector registers. Measured on Zen 5, the branch-free form
//     was faster with AVX-512 and slower with AVX2.
//   Corner weights (OffsetTaps). x86 broadcasts each corner weight from a table planar by corner
//     (vbroadcastss is a load); NEON loads a sample's four weights as one vector from a table
//     interleaved by sample (vst4q) and multiplies by lane (fmla v.4s, v.s[k]), with no broadcast.
//   Reference points (msda_cameras). x86 permutes a register holding the pair's anchors (a gather
//     when more anchors than a register holds); NEON has no gather and no variable permute of
//     32-bit lanes (TBL indexes bytes), so it loads each lane's anchor from its own address.
//   (u, v) deinterleave and partial vectors: T::load_uv / T::load_first (AVX2 shuffles and
//     maskload, AVX-512 two-source permutes and masked loads, NEON vld2q and a copied tail).
//
// T provides, besides the kernels/simd float traits (V, W, load, store, zero, splat, sub, mul,
// div, fmadd, select, isplat, iadd):
//   kBranchFree                 true: PointerTaps, false: OffsetTaps
//   kOutOfLineItems             true: each item's accumulation is a call (AVX2, NEON: inlined
//                               into the walk, the loops of every head dim share one function's
//                               registers, and AVX2's 16 spill their loop invariants); false:
//                               inlined (AVX-512: 32 registers, and a call costs at the 32
//                               samples of a BEV self-attention item)
//   kMaxGroup, kAccumulators    at most kMaxGroup heads interleaved, at most kAccumulators
//                               accumulator registers among them (G below)
//   IM                          an int32 lane mask
//   iload(p), istore(p, v)      int32 vectors at vector-aligned tables (LevelTable, tap tables)
//   imul(a, b)                  int32 lane product (low 32 bits); igreater(a, b): a > b -> IM;
//                               iand(IM, IM) -> IM
//   floor(v), to_int(v)         round toward -inf; truncation to int32 (exact for the integral,
//                               clamped coordinates it is applied to)
//   select_greater(a, b)        (a > b) ? a : b;  select_less(a, b): (a < b) ? a : b, bit for bit
//   load_uv(loc, count, u, v)   the first min(count, W) (u, v) pairs at loc deinterleaved, zeros
//                               above; load_first(p, count): min(count, W) floats, zeros above
//   add_ref(ref, anchors, anchor2, u, v)
//                               u = ref[anchor2[lane]] + u, v = ref[anchor2[lane] + 1] + v
//   OffsetTaps:  bit_where(IM, bit), ior(a, b); store_weights(w, j, w0, w1, w2, w3),
//                SampleWeights sample_weights(w, s), fma_weight<K>(sw, x, acc) = acc + w_K x
//   PointerTaps: store_pointers(p, IM inside, I offsets, base): base + offsets where inside,
//                kZeros elsewhere, as W pointers at p
//   Channels with W not dividing D (AVX-512, D % 16 = 8): store_first(p, count, v)
#include <cstdint>
#include <type_traits>

#include "kernels/core/zeros.h"
#include "kernels/msda/msda.h"
#include "kernels/msda/msda_walk.h"

namespace dvr::msda_simd {

template <class T>
using V = typename T::V;

// The canonical taps of samples j .. j + W - 1 (bilinear.h), before they are stored: the four
// corner weights, whether the corner columns and rows are inside the map, and the first corner's
// pixel row start + y0 * W + x0.
template <class T>
struct TapLanes {
  V<T> w[4];
  typename T::IM cx0, cx1, cy0, cy1;
  typename T::I row0, width;
};

template <class T>
inline TapLanes<T> tap_lanes(const LevelTable& lt, int j, V<T> u, V<T> v, V<T> a) {
  V<T> x = T::fmadd(u, T::load(lt.width + j), T::splat(-0.5f));
  V<T> y = T::fmadd(v, T::load(lt.height + j), T::splat(-0.5f));
  const V<T> lo = T::splat(-2.0f);
  x = T::select_less(T::select_greater(x, lo), T::load(lt.width_hi + j));
  y = T::select_less(T::select_greater(y, lo), T::load(lt.height_hi + j));
  const V<T> xf = T::floor(x), yf = T::floor(y);
  const V<T> fx = T::sub(x, xf), fy = T::sub(y, yf);
  const V<T> one = T::splat(1.0f);
  const V<T> gx = T::sub(one, fx), gy = T::sub(one, fy);
  const V<T> ay0 = T::mul(a, gy), ay1 = T::mul(a, fy);
  TapLanes<T> t;
  t.w[0] = T::mul(ay0, gx);
  t.w[1] = T::mul(ay0, fx);
  t.w[2] = T::mul(ay1, gx);
  t.w[3] = T::mul(ay1, fx);

  const auto ix = T::to_int(xf), iy = T::to_int(yf);
  const auto w = T::iload(lt.width_i + j), h = T::iload(lt.height_i + j);
  const auto m1 = T::isplat(-1), m2 = T::isplat(-2);
  t.cx0 = T::iand(T::igreater(ix, m1), T::igreater(w, ix));
  t.cx1 = T::iand(T::igreater(ix, m2), T::igreater(T::iadd(w, m1), ix));
  t.cy0 = T::iand(T::igreater(iy, m1), T::igreater(h, iy));
  t.cy1 = T::iand(T::igreater(iy, m2), T::igreater(T::iadd(h, m1), iy));
  t.row0 = T::iadd(T::iload(lt.start + j), T::iadd(T::imul(iy, w), ix));
  t.width = w;
  return t;
}

// D channels of a head as ceil(D / W) vectors, the last one partial when W does not divide D.
template <class T, int D>
struct Channels {
  static constexpr int kVectors = (D + T::W - 1) / T::W;
  static constexpr int kLast = D - (kVectors - 1) * T::W;  // lanes used in the last vector
  static V<T> load(const float* p, int i) {
    if constexpr (kLast < T::W) {
      if (i == kVectors - 1) return T::load_first(p + T::W * i, kLast);
    }
    return T::load(p + T::W * i);
  }
  static void store(float* p, int i, V<T> v) {
    if constexpr (kLast < T::W) {
      if (i == kVectors - 1) return T::store_first(p + T::W * i, kLast, v);
    }
    T::store(p + T::W * i, v);
  }
};

// The taps of one item as offsets: the corner weights (laid out as T::store_weights puts them),
// the offsets in floats from the head's pixel row 0 of corners (y0, x0) and (y0 + 1, x0) (the
// other two are one row of ldv further), and the inside mask (bit k: corner k).
template <class T>
struct OffsetTaps {
  alignas(sizeof(V<T>)) float w[4 * kItemPad];
  alignas(sizeof(V<T>)) int32_t off0[kItemPad], off1[kItemPad], inside[kItemPad];

  void store(const LevelTable& lt, int j, const TapLanes<T>& t, const float*) {
    T::store_weights(w, j, t.w[0], t.w[1], t.w[2], t.w[3]);
    auto in = T::bit_where(T::iand(t.cy0, t.cx0), 1);
    in = T::ior(in, T::bit_where(T::iand(t.cy0, t.cx1), 2));
    in = T::ior(in, T::bit_where(T::iand(t.cy1, t.cx0), 4));
    in = T::ior(in, T::bit_where(T::iand(t.cy1, t.cx1), 8));
    T::istore(inside + j, in);
    const auto ldv = T::isplat(lt.ldv);
    T::istore(off0 + j, T::imul(t.row0, ldv));
    T::istore(off1 + j, T::imul(T::iadd(t.row0, t.width), ldv));
  }

  template <class C, int K>
  static void corner(typename T::SampleWeights sw, const float* px, V<T>* acc) {
    for (int i = 0; i < C::kVectors; ++i)
      acc[i] = T::template fma_weight<K>(sw, C::load(px, i), acc[i]);
  }

  // acc += sample s of the head whose pixel row 0 is at hv, corners in canonical order.
  template <class C>
  void accumulate(int s, const float* hv, int64_t ldv, V<T>* acc) const {
    const int32_t in = inside[s];
    if (in == 0) return;
    const typename T::SampleWeights sw = T::sample_weights(w, s);
    const int64_t o0 = off0[s], o1 = off1[s];
    if (in == 15) {
      corner<C, 0>(sw, hv + o0, acc);
      corner<C, 1>(sw, hv + (o0 + ldv), acc);
      corner<C, 2>(sw, hv + o1, acc);
      corner<C, 3>(sw, hv + (o1 + ldv), acc);
    } else {
      if (in & 1) corner<C, 0>(sw, hv + o0, acc);
      if (in & 2) corner<C, 1>(sw, hv + (o0 + ldv), acc);
      if (in & 4) corner<C, 2>(sw, hv + o1, acc);
      if (in & 8) corner<C, 3>(sw, hv + (o1 + ldv), acc);
    }
  }
};

// The taps of one item as pointers, per corner k: the weight and where the corner's channels
// are (-0.0f and kZeros for a corner outside the map, msda_walk.h).
template <class T>
struct PointerTaps {
  alignas(sizeof(V<T>)) float w[4][kItemPad];
  alignas(sizeof(V<T>)) const float* ptr[4][kItemPad];

  // value: the item's first head's channels of pixel row 0.
  void store(const LevelTable& lt, int j, const TapLanes<T>& t, const float* value) {
    // Offsets in floats from value: (start + y0 * W + x0) * ldv + the sample's head channels.
    const auto ldv = T::isplat(lt.ldv), head = T::iload(lt.head_off + j);
    const auto o0 = T::iadd(T::imul(t.row0, ldv), head);
    const auto o1 = T::iadd(T::imul(T::iadd(t.row0, t.width), ldv), head);
    corner(0, j, T::iand(t.cy0, t.cx0), t.w[0], o0, value);
    corner(1, j, T::iand(t.cy0, t.cx1), t.w[1], T::iadd(o0, ldv), value);
    corner(2, j, T::iand(t.cy1, t.cx0), t.w[2], o1, value);
    corner(3, j, T::iand(t.cy1, t.cx1), t.w[3], T::iadd(o1, ldv), value);
  }
  void corner(int k, int j, typename T::IM in, V<T> wk, typename T::I off, const float* value) {
    T::store(w[k] + j, T::select(in, wk, T::splat(-0.0f)));
    T::store_pointers(ptr[k] + j, in, off, value);
  }

  // acc += sample s, corners in canonical order (those outside add -0.0f * 0).
  template <class C>
  void accumulate(int s, const float*, int64_t, V<T>* acc) const {
#pragma GCC unroll 4
    for (int k = 0; k < 4; ++k) {
      const V<T> wk = T::splat(w[k][s]);
      const float* px = ptr[k][s];
      for (int i = 0; i < C::kVectors; ++i) acc[i] = T::fmadd(wk, C::load(px, i), acc[i]);
    }
  }
};

template <class T>
using Taps = std::conditional_t<T::kBranchFree, PointerTaps<T>, OffsetTaps<T>>;

template <class T>
void build_taps(const LevelTable& lt, const Item& it, Taps<T>* t) {
  const int n = it.heads * lt.per_head;
  for (int j = 0; j < n; j += T::W) {
    const int count = n - j;
    V<T> u, v;
    T::load_uv(it.loc + 2 * j, count, &u, &v);
    if (it.ref) T::add_ref(it.ref, lt.anchors, lt.anchor2 + j, &u, &v);
    const V<T> a = T::load_first(it.weights + j, count);
    t->store(lt, j, tap_lanes<T>(lt, j, u, v, a), it.value);
  }
}

// Heads h .. h + G - 1 of the item: each head's output (or running sum) += its samples in order.
template <class T, int D, int G>
inline void accumulate_heads(const Taps<T>& t, const Item& it, int h, int per_head, int64_t ldv) {
  using C = Channels<T, D>;
  V<T> acc[G][C::kVectors];
  for (int g = 0; g < G; ++g) {
    const float* out = it.out + (h + g) * D;
    for (int i = 0; i < C::kVectors; ++i) acc[g][i] = it.first ? T::zero() : C::load(out, i);
  }
  const int j0 = h * per_head;
  for (int s = 0; s < per_head; ++s) {
#pragma GCC unroll 8
    for (int g = 0; g < G; ++g) {
      t.template accumulate<C>(j0 + g * per_head + s, it.value + (h + g) * D, ldv, acc[g]);
    }
  }
  for (int g = 0; g < G; ++g) {
    float* out = it.out + (h + g) * D;
    if (it.divide) {
      const V<T> count = T::splat(it.count);
      for (int i = 0; i < C::kVectors; ++i) acc[g][i] = T::div(acc[g][i], count);
    }
    for (int i = 0; i < C::kVectors; ++i) C::store(out, i, acc[g][i]);
  }
}

// The item's heads from h on, in groups of G, G / 2, ..., 1.
template <class T, int D, int G>
inline void accumulate_rest(const Taps<T>& t, const Item& it, int h, int per_head, int64_t ldv) {
  if constexpr (G >= 1) {
    for (; h + G <= it.heads; h += G) accumulate_heads<T, D, G>(t, it, h, per_head, ldv);
    accumulate_rest<T, D, G / 2>(t, it, h, per_head, ldv);
  }
}

// G: the largest power of two up to kMaxGroup whose G * ceil(D / W) accumulators fit
// kAccumulators registers.
template <class T, int D>
constexpr int heads_per_group() {
  int g = T::kMaxGroup;
  while (g > 1 && g * Channels<T, D>::kVectors > T::kAccumulators) g /= 2;
  return g;
}

// One item's accumulation, out of line: one function per head dim (see kOutOfLineItems).
template <class T, int D>
[[gnu::noinline]] void accumulate_item(const Taps<T>& t, const Item& it, int per_head,
                                       int64_t ldv) {
  accumulate_rest<T, D, heads_per_group<T, D>()>(t, it, 0, per_head, ldv);
}

template <class T, int D, class Cursor>
void run_items(const LevelTable& lt, int64_t ldv, Cursor cursor) {
  Taps<T> taps;
  for (; cursor.valid(); cursor.advance()) {
    const Item it = cursor.item();
    build_taps<T>(lt, it, &taps);
    if constexpr (T::kOutOfLineItems) {
      accumulate_item<T, D>(taps, it, lt.per_head, ldv);
    } else {
      accumulate_rest<T, D, heads_per_group<T, D>()>(taps, it, 0, lt.per_head, ldv);
    }
  }
}

template <class T>
void msda(const MsdaArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, 0, a.ldv, &lt);
  const Range qs = split_range(a.queries, ts);
  const PlainCursor cursor{&a, qs.begin, qs.end, lt.per_head, lt.heads_per_item};
  with_head_dim(a.head_dim, [&](auto d) { run_items<T, decltype(d)::value>(lt, a.ldv, cursor); });
}

template <class T>
void msda_cameras(const MsdaCamerasArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, a.pairs.anchors, a.ldv, &lt);
  const Range qs = msda_cameras_query_range(a.pairs, ts);
  zero_unseen_rows(a, qs);
  const CamerasCursor cursor(&a, qs, lt);
  with_head_dim(a.head_dim, [&](auto d) { run_items<T, decltype(d)::value>(lt, a.ldv, cursor); });
}

}  // namespace dvr::msda_simd
