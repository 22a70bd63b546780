list(APPEND DVR_KERNEL_SOURCES rows/rows_scalar.cpp)
