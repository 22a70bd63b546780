# Google Benchmark suites. Every binary links the peak probes (bench_util) so that kernel rates are
# quoted as fractions of peaks measured in the same run.
# The peak probes: one file per ISA level, each compiled with that level's flags.
if(DVR_ARCH STREQUAL "x86_64")
  set(DVR_PEAK_PROBES peak_probe_avx2.cpp peak_probe_avx2_vnni.cpp peak_probe_avx512.cpp)
  dvr_isa_sources(avx2 peak_probe_avx2.cpp)
  dvr_isa_sources(avx2_vnni peak_probe_avx2_vnni.cpp)
  dvr_isa_sources(avx512 peak_probe_avx512.cpp)
else()
  set(DVR_PEAK_PROBES peak_probe_neon.cpp peak_probe_neon_dotprod.cpp)
  dvr_isa_sources(neon_dotprod peak_probe_neon_dotprod.cpp)
endif()
add_library(dvr_bench_util STATIC bench_util.cpp ${DVR_PEAK_PROBES})
dvr_project_target(dvr_bench_util)
target_link_libraries(dvr_bench_util PUBLIC dvr_kernels dvr_benchmark OpenMP::OpenMP_CXX)

function(dvr_add_bench name)
  add_executable(${name} ${ARGN})
  dvr_project_target(${name})
  target_link_libraries(${name} PRIVATE dvr_bench_util)
  if(TARGET dvr_dnnl)
    target_link_libraries(${name} PRIVATE dvr_dnnl)
  endif()
endfunction()

dvr_add_bench(bench_peak bench_peak.cpp)
dvr_add_bench(bench_gemm_f32 bench_gemm_f32.cpp)
dvr_add_bench(bench_elementwise bench_elementwise.cpp)
dvr_add_bench(bench_image bench_image.cpp)
dvr_add_bench(bench_attention bench_attention.cpp)
dvr_add_bench(bench_qgemm bench_qgemm.cpp)
dvr_add_bench(bench_msda bench_msda.cpp)
# The scalar references of MSDA and BEV sampling a second time, with GCC's auto-vectoriser off and
# their entry points renamed (*_novec): at -O2 GCC vectorises their channel loops for the baseline
# ISA, so the library's "scalar" variants are partly SIMD. bench_msda times both, so the speed-up
# over the reference is quoted against the code as built and against plain scalar code. Benchmark
# use only; the results are the same bits (explicit std::fma, no contraction).
add_library(dvr_bench_novec STATIC ${PROJECT_SOURCE_DIR}/kernels/msda/msda_scalar.cpp
                                   ${PROJECT_SOURCE_DIR}/kernels/bev_sample/bev_sample_scalar.cpp)
dvr_project_target(dvr_bench_novec)
target_compile_options(dvr_bench_novec PRIVATE -fno-tree-vectorize -fno-tree-slp-vectorize)
target_compile_definitions(dvr_bench_novec PRIVATE
  msda_scalar=msda_scalar_novec msda_cameras_scalar=msda_cameras_scalar_novec
  bev_sample_scalar=bev_sample_scalar_novec bev_sample_table_scalar=bev_sample_table_scalar_novec
  bev_sample_table_build=bev_sample_table_build_novec)
target_link_libraries(dvr_bench_novec PUBLIC dvr_kernels)
target_link_libraries(bench_msda PRIVATE dvr_bench_novec)
dvr_add_bench(bench_model_file bench_model_file.cpp)
target_link_libraries(bench_model_file PRIVATE dvr_weights)
dvr_add_bench(bench_conv2d_f32 bench_conv2d_f32.cpp)
dvr_add_bench(bench_patch_embed_f32 bench_patch_embed_f32.cpp)
dvr_add_bench(bench_e2e bench_e2e.cpp)
target_link_libraries(bench_e2e PRIVATE dvr_scene)
dvr_add_bench(bench_vla bench_vla.cpp)
target_link_libraries(bench_vla PRIVATE dvr_scene)
