# Google Benchmark suites. Every binary links the peak probes (bench_util) so that kernel rates are
# quoted as fractions of peaks measured in the same run.
add_library(dvr_bench_util STATIC bench_util.cpp)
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
