#pragma once
// The one list of kernel ops and their variants. Adding a variant is one function plus one line in
// DVR_KERNEL_VARIANTS; the dispatch table (kernels/registry.h), the exactness tests and the
// benchmarks all iterate this list.
#include "kernels/attention/attention.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/elementwise/elementwise.h"
#include "kernels/elementwise/rope.h"
#include "kernels/conv/conv2d_f32.h"
#include "kernels/gemm/gemm_f32.h"
#include "kernels/msda/msda.h"
#include "kernels/norm/norm.h"
#include "kernels/patch/patch_embed_f32.h"
#include "kernels/qgemm/qgemm.h"
#include "kernels/broadcast/broadcast.h"
#include "kernels/image/pixel_format.h"
#include "kernels/image/resize_normalize.h"
#include "kernels/layout/layout.h"
#include "kernels/planning/planning.h"
#include "kernels/pool/pool.h"
#include "kernels/rows/rows.h"
#include "kernels/arbiter/arbiter.h"

#if defined(__x86_64__)
#define DVR_ON_X86(...) __VA_ARGS__
#define DVR_ON_ARM(...)
#else
#define DVR_ON_X86(...)
#define DVR_ON_ARM(...) __VA_ARGS__
#endif

// X(op, function type)
#define DVR_KERNEL_OPS(X) \
  X(quantize_q8_rows, QuantizeQ8RowsFn) \
  X(qgemm_q8_0, QGemmFn) \
  X(qgemm_q4_0, QGemmFn) \
  X(msda, MsdaFn) \
  X(msda_cameras, MsdaCamerasFn) \
  X(bev_sample, BevSampleFn) \
  X(bev_sample_table, BevSampleTableFn) \
  X(layer_norm, LayerNormFn) \
  X(rms_norm, RmsNormFn) \
  X(softmax, SoftmaxFn) \
  X(activation, ActivationFn) \
  X(swiglu, SwigluFn) \
  X(residual_add, ResidualAddFn) \
  X(rope, RopeFn) \
  X(mha, MhaFn) \
  X(flash_attention, FlashAttentionFn) \
  X(gemm_f32, GemmF32Fn) \
  X(conv2d_f32, Conv2dF32Fn) \
  X(resize_normalize, ResizeNormalizeFn) \
  X(image_to_rgb, ImageToRgbFn) \
  X(max_pool2d, MaxPool2dFn) \
  X(global_avg_pool, GlobalAvgPoolFn) \
  X(add_rows, AddRowsFn) \
  X(channel_gate, ChannelGateFn) \
  X(sampling_locations, SamplingLocationsFn) \
  X(concat, ConcatFn) \
  X(upsample_nearest2x, UpsampleNearest2xFn) \
  X(waypoint_pool, WaypointPoolFn) \
  X(bev_waypoint_pool, BevWaypointPoolFn) \
  X(traj_offset, TrajOffsetFn) \
  X(scorer_combine, ScorerCombineFn) \
  X(projection_filter, ProjectionFilterFn) \
  X(choose_candidate, ChooseCandidateFn) \
  X(gather_rows, GatherRowsFn) \
  X(transpose_rows, TransposeRowsFn) \
  X(navigation_command, NavigationCommandFn) \
  X(arbiter, ArbiterFn) \
  X(patch_embed_f32, PatchEmbedF32Fn)

// V(op, level, profile, function). profile `exact` variants are bit-identical to the op's scalar
// variant and serve both profiles; `fast` variants are only chosen in the fast profile.
#define DVR_KERNEL_VARIANTS(V) \
  V(quantize_q8_rows, scalar, exact, quantize_q8_rows_scalar) \
  DVR_ON_X86(V(quantize_q8_rows, avx2, exact, quantize_q8_rows_avx2)) \
  DVR_ON_ARM(V(quantize_q8_rows, neon, exact, quantize_q8_rows_neon)) \
  V(qgemm_q8_0, scalar, exact, qgemm_q8_0_scalar) \
  DVR_ON_X86(V(qgemm_q8_0, avx2, exact, qgemm_q8_0_avx2)) \
  DVR_ON_X86(V(qgemm_q8_0, avx2_vnni, exact, qgemm_q8_0_avx2_vnni)) \
  DVR_ON_X86(V(qgemm_q8_0, avx512, exact, qgemm_q8_0_avx512)) \
  DVR_ON_ARM(V(qgemm_q8_0, neon, exact, qgemm_q8_0_neon)) \
  DVR_ON_ARM(V(qgemm_q8_0, neon_dotprod, exact, qgemm_q8_0_neon_dotprod)) \
  DVR_ON_ARM(V(qgemm_q8_0, neon_i8mm, exact, qgemm_q8_0_neon_i8mm)) \
  V(qgemm_q4_0, scalar, exact, qgemm_q4_0_scalar) \
  DVR_ON_X86(V(qgemm_q4_0, avx2, exact, qgemm_q4_0_avx2)) \
  DVR_ON_X86(V(qgemm_q4_0, avx2_vnni, exact, qgemm_q4_0_avx2_vnni)) \
  DVR_ON_X86(V(qgemm_q4_0, avx512, exact, qgemm_q4_0_avx512)) \
  DVR_ON_ARM(V(qgemm_q4_0, neon, exact, qgemm_q4_0_neon)) \
  DVR_ON_ARM(V(qgemm_q4_0, neon_dotprod, exact, qgemm_q4_0_neon_dotprod)) \
  DVR_ON_ARM(V(qgemm_q4_0, neon_i8mm, exact, qgemm_q4_0_neon_i8mm)) \
  V(msda, scalar, exact, msda_scalar) \
  DVR_ON_X86(V(msda, avx2, exact, msda_avx2)) \
  DVR_ON_X86(V(msda, avx512, exact, msda_avx512)) \
  DVR_ON_ARM(V(msda, neon, exact, msda_neon)) \
  V(msda_cameras, scalar, exact, msda_cameras_scalar) \
  DVR_ON_X86(V(msda_cameras, avx2, exact, msda_cameras_avx2)) \
  DVR_ON_X86(V(msda_cameras, avx512, exact, msda_cameras_avx512)) \
  DVR_ON_ARM(V(msda_cameras, neon, exact, msda_cameras_neon)) \
  V(bev_sample, scalar, exact, bev_sample_scalar) \
  DVR_ON_X86(V(bev_sample, avx2, exact, bev_sample_avx2)) \
  DVR_ON_ARM(V(bev_sample, neon, exact, bev_sample_neon)) \
  V(bev_sample_table, scalar, exact, bev_sample_table_scalar) \
  DVR_ON_X86(V(bev_sample_table, avx2, exact, bev_sample_table_avx2)) \
  DVR_ON_ARM(V(bev_sample_table, neon, exact, bev_sample_table_neon)) \
  V(layer_norm, scalar, exact, layer_norm_scalar) \
  DVR_ON_X86(V(layer_norm, avx2, exact, layer_norm_avx2)) \
  DVR_ON_X86(V(layer_norm, avx512, exact, layer_norm_avx512)) \
  DVR_ON_ARM(V(layer_norm, neon, exact, layer_norm_neon)) \
  V(rms_norm, scalar, exact, rms_norm_scalar) \
  DVR_ON_X86(V(rms_norm, avx2, exact, rms_norm_avx2)) \
  DVR_ON_X86(V(rms_norm, avx512, exact, rms_norm_avx512)) \
  DVR_ON_ARM(V(rms_norm, neon, exact, rms_norm_neon)) \
  V(softmax, scalar, exact, softmax_scalar) \
  DVR_ON_X86(V(softmax, avx2, exact, softmax_avx2)) \
  DVR_ON_X86(V(softmax, avx512, exact, softmax_avx512)) \
  DVR_ON_ARM(V(softmax, neon, exact, softmax_neon)) \
  V(activation, scalar, exact, activation_scalar) \
  DVR_ON_X86(V(activation, avx2, exact, activation_avx2)) \
  DVR_ON_X86(V(activation, avx512, exact, activation_avx512)) \
  DVR_ON_ARM(V(activation, neon, exact, activation_neon)) \
  V(swiglu, scalar, exact, swiglu_scalar) \
  DVR_ON_X86(V(swiglu, avx2, exact, swiglu_avx2)) \
  DVR_ON_X86(V(swiglu, avx512, exact, swiglu_avx512)) \
  DVR_ON_ARM(V(swiglu, neon, exact, swiglu_neon)) \
  V(residual_add, scalar, exact, residual_add_scalar) \
  DVR_ON_X86(V(residual_add, avx2, exact, residual_add_avx2)) \
  DVR_ON_ARM(V(residual_add, neon, exact, residual_add_neon)) \
  V(rope, scalar, exact, rope_scalar) \
  DVR_ON_X86(V(rope, avx2, exact, rope_avx2)) \
  DVR_ON_ARM(V(rope, neon, exact, rope_neon)) \
  V(mha, scalar, exact, mha_scalar) \
  DVR_ON_X86(V(mha, avx2, exact, mha_avx2)) \
  DVR_ON_X86(V(mha, avx512, exact, mha_avx512)) \
  DVR_ON_ARM(V(mha, neon, exact, mha_neon)) \
  V(flash_attention, scalar, exact, flash_attention_scalar) \
  DVR_ON_X86(V(flash_attention, avx2, exact, flash_attention_avx2)) \
  DVR_ON_X86(V(flash_attention, avx512, exact, flash_attention_avx512)) \
  DVR_ON_ARM(V(flash_attention, neon, exact, flash_attention_neon)) \
  V(gemm_f32, scalar, exact, gemm_f32_scalar) \
  DVR_ON_X86(V(gemm_f32, avx2, exact, gemm_f32_avx2)) \
  DVR_ON_X86(V(gemm_f32, avx512, exact, gemm_f32_avx512)) \
  DVR_ON_ARM(V(gemm_f32, neon, exact, gemm_f32_neon)) \
  V(conv2d_f32, scalar, exact, conv2d_f32_scalar) \
  DVR_ON_X86(V(conv2d_f32, avx2, exact, conv2d_f32_avx2)) \
  DVR_ON_X86(V(conv2d_f32, avx512, exact, conv2d_f32_avx512)) \
  DVR_ON_ARM(V(conv2d_f32, neon, exact, conv2d_f32_neon)) \
  V(resize_normalize, scalar, exact, resize_normalize_scalar) \
  DVR_ON_X86(V(resize_normalize, avx2, exact, resize_normalize_avx2)) \
  DVR_ON_ARM(V(resize_normalize, neon, exact, resize_normalize_neon)) \
  V(image_to_rgb, scalar, exact, image_to_rgb_scalar) \
  DVR_ON_X86(V(image_to_rgb, avx2, exact, image_to_rgb_avx2)) \
  DVR_ON_ARM(V(image_to_rgb, neon, exact, image_to_rgb_neon)) \
  V(max_pool2d, scalar, exact, max_pool2d_scalar) \
  DVR_ON_X86(V(max_pool2d, avx2, exact, max_pool2d_avx2)) \
  DVR_ON_ARM(V(max_pool2d, neon, exact, max_pool2d_neon)) \
  V(global_avg_pool, scalar, exact, global_avg_pool_scalar) \
  DVR_ON_X86(V(global_avg_pool, avx2, exact, global_avg_pool_avx2)) \
  DVR_ON_ARM(V(global_avg_pool, neon, exact, global_avg_pool_neon)) \
  V(add_rows, scalar, exact, add_rows_scalar) \
  DVR_ON_X86(V(add_rows, avx2, exact, add_rows_avx2)) \
  DVR_ON_ARM(V(add_rows, neon, exact, add_rows_neon)) \
  V(channel_gate, scalar, exact, channel_gate_scalar) \
  DVR_ON_X86(V(channel_gate, avx2, exact, channel_gate_avx2)) \
  DVR_ON_ARM(V(channel_gate, neon, exact, channel_gate_neon)) \
  V(sampling_locations, scalar, exact, sampling_locations_scalar) \
  DVR_ON_X86(V(sampling_locations, avx2, exact, sampling_locations_avx2)) \
  DVR_ON_ARM(V(sampling_locations, neon, exact, sampling_locations_neon)) \
  V(concat, scalar, exact, concat_scalar) \
  V(upsample_nearest2x, scalar, exact, upsample_nearest2x_scalar) \
  V(waypoint_pool, scalar, exact, waypoint_pool_scalar) \
  DVR_ON_X86(V(waypoint_pool, avx2, exact, waypoint_pool_avx2)) \
  DVR_ON_ARM(V(waypoint_pool, neon, exact, waypoint_pool_neon)) \
  V(bev_waypoint_pool, scalar, exact, bev_waypoint_pool_scalar) \
  DVR_ON_X86(V(bev_waypoint_pool, avx2, exact, bev_waypoint_pool_avx2)) \
  DVR_ON_ARM(V(bev_waypoint_pool, neon, exact, bev_waypoint_pool_neon)) \
  V(traj_offset, scalar, exact, traj_offset_scalar) \
  DVR_ON_X86(V(traj_offset, avx2, exact, traj_offset_avx2)) \
  DVR_ON_ARM(V(traj_offset, neon, exact, traj_offset_neon)) \
  V(scorer_combine, scalar, exact, scorer_combine_scalar) \
  V(projection_filter, scalar, exact, projection_filter_scalar) \
  V(choose_candidate, scalar, exact, choose_candidate_scalar) \
  V(gather_rows, scalar, exact, gather_rows_scalar) \
  V(transpose_rows, scalar, exact, transpose_rows_scalar) \
  V(navigation_command, scalar, exact, navigation_command_scalar) \
  V(arbiter, scalar, exact, arbiter_scalar) \
  V(patch_embed_f32, scalar, exact, patch_embed_f32_scalar) \
  DVR_ON_X86(V(patch_embed_f32, avx2, exact, patch_embed_f32_avx2)) \
  DVR_ON_X86(V(patch_embed_f32, avx512, exact, patch_embed_f32_avx512)) \
  DVR_ON_ARM(V(patch_embed_f32, neon, exact, patch_embed_f32_neon))
