#pragma once
// oneDNN 2.x helpers for side-by-side benchmarks: one CPU engine and stream per process, and the
// ISA oneDNN dispatches to (restricted by DNNL_MAX_CPU_ISA, read at its first use), mapped to the
// peak that normalises it.
#if defined(DVR_WITH_ONEDNN)
#include <oneapi/dnnl/dnnl.hpp>

#include "bench/bench_util.h"

namespace dvr::bench {

inline dnnl::engine& onednn_engine() {
  static dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

inline dnnl::stream& onednn_stream() {
  static dnnl::stream stream(onednn_engine());
  return stream;
}

inline bool onednn_uses_avx512() {
  switch (dnnl::get_effective_cpu_isa()) {
    case dnnl::cpu_isa::avx512_core:
    case dnnl::cpu_isa::avx512_core_vnni:
    case dnnl::cpu_isa::avx512_core_bf16:
    case dnnl::cpu_isa::avx512_core_amx:
    case dnnl::cpu_isa::all:
      return true;
    default:
      return false;
  }
}

// "onednn_avx512" or "onednn_avx2" (oneDNN's own fp32 kernels for that ISA).
inline const char* onednn_label() { return onednn_uses_avx512() ? "onednn_avx512" : "onednn_avx2"; }

inline Peak onednn_fp32_peak() {
  return onednn_uses_avx512() ? Peak::fp32_avx512 : Peak::fp32_avx2;
}

// An fp32 NHWC convolution (bias, optional fused ReLU) with oneDNN's preferred weight layout; the
// weights are reordered from PyTorch's [C_out][C_in / groups][KH][KW] at construction.
struct OnednnConv {
  dnnl::memory src, wei, bias, dst;
  dnnl::convolution_forward prim;

  OnednnConv(int64_t H, int64_t W, int64_t C_in, int64_t C_out, int64_t K, int64_t stride,
             int64_t pad, int64_t groups, bool relu, float* x, const float* w_oihw, float* b,
             float* y) {
    using dnnl::memory;
    using dt = memory::data_type;
    using tag = memory::format_tag;
    dnnl::engine& eng = onednn_engine();
    const int64_t OH = (H + 2 * pad - K) / stride + 1, OW = (W + 2 * pad - K) / stride + 1;
    const memory::desc src_md({1, C_in, H, W}, dt::f32, tag::nhwc);
    const memory::desc dst_md({1, C_out, OH, OW}, dt::f32, tag::nhwc);
    const memory::desc bias_md({C_out}, dt::f32, tag::x);
    const memory::dims wdims = groups == 1
                                   ? memory::dims{C_out, C_in, K, K}
                                   : memory::dims{groups, C_out / groups, C_in / groups, K, K};
    const memory::desc w_any(wdims, dt::f32, tag::any);
    const memory::desc w_user_md(wdims, dt::f32, groups == 1 ? tag::oihw : tag::goihw);
    const dnnl::convolution_forward::desc d(
        dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct, src_md, w_any,
        bias_md, dst_md, {stride, stride}, {pad, pad}, {pad, pad});
    dnnl::primitive_attr attr;
    if (relu) {
      dnnl::post_ops ops;
      ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
      attr.set_post_ops(ops);
    }
    const dnnl::convolution_forward::primitive_desc pd(d, attr, eng);
    src = memory(src_md, eng, x);
    dst = memory(dst_md, eng, y);
    bias = memory(bias_md, eng, b);
    memory w_user(w_user_md, eng, const_cast<float*>(w_oihw));
    wei = memory(pd.weights_desc(), eng);
    dnnl::reorder(w_user, wei).execute(onednn_stream(), w_user, wei);
    onednn_stream().wait();
    prim = dnnl::convolution_forward(pd);
  }

  void run() {
    prim.execute(
        onednn_stream(),
        {{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, wei}, {DNNL_ARG_BIAS, bias}, {DNNL_ARG_DST, dst}});
    onednn_stream().wait();
  }
};

}  // namespace dvr::bench
#endif
