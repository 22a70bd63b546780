list(APPEND DVR_KERNEL_SOURCES gemm/gemm_f32_scalar.cpp)
