# Cross build for Cortex-A76/A78-class aarch64 cores (ARMv8.2-A with the dot-product extension):
# the whole binary may use dotprod, and is scheduled for Cortex-A76. The i8mm kernels keep their own
# per-file flags and are still chosen at run time. Everything else is as in aarch64-linux-gnu.cmake.
if(NOT DEFINED DVR_BASELINE_FLAGS)
  set(DVR_BASELINE_FLAGS -march=armv8.2-a+dotprod -mtune=cortex-a76)
endif()
include("${CMAKE_CURRENT_LIST_DIR}/aarch64-linux-gnu.cmake")
