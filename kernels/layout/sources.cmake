list(APPEND DVR_KERNEL_SOURCES layout/layout_scalar.cpp)
