list(APPEND DVR_KERNEL_SOURCES arbiter/arbiter_scalar.cpp)
