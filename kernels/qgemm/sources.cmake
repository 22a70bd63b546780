list(APPEND DVR_KERNEL_SOURCES qgemm/qgemm_pack.cpp qgemm/qgemm_scalar.cpp)
list(APPEND DVR_KERNEL_SOURCES_x86_64
  qgemm/qgemm_avx2.cpp qgemm/qgemm_avx2_vnni.cpp qgemm/qgemm_avx512.cpp)
dvr_isa_sources(avx2 qgemm/qgemm_avx2.cpp)
dvr_isa_sources(avx2_vnni qgemm/qgemm_avx2_vnni.cpp)
dvr_isa_sources(avx512 qgemm/qgemm_avx512.cpp)
list(APPEND DVR_KERNEL_SOURCES_aarch64
  qgemm/qgemm_neon.cpp qgemm/qgemm_neon_dotprod.cpp qgemm/qgemm_neon_i8mm.cpp)
dvr_isa_sources(neon qgemm/qgemm_neon.cpp)
dvr_isa_sources(neon_dotprod qgemm/qgemm_neon_dotprod.cpp)
dvr_isa_sources(neon_i8mm qgemm/qgemm_neon_i8mm.cpp)
