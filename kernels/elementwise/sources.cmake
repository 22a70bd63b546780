list(APPEND DVR_KERNEL_SOURCES elementwise/elementwise_scalar.cpp elementwise/rope_scalar.cpp
     elementwise/rope_table.cpp)
list(APPEND DVR_KERNEL_SOURCES_x86_64 elementwise/elementwise_avx2.cpp
     elementwise/elementwise_avx512.cpp elementwise/rope_avx2.cpp)
dvr_isa_sources(avx2 elementwise/elementwise_avx2.cpp elementwise/rope_avx2.cpp)
dvr_isa_sources(avx512 elementwise/elementwise_avx512.cpp)
list(APPEND DVR_KERNEL_SOURCES_aarch64 elementwise/elementwise_neon.cpp elementwise/rope_neon.cpp)
dvr_isa_sources(neon elementwise/elementwise_neon.cpp elementwise/rope_neon.cpp)
