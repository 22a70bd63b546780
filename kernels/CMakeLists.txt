# Kernel library: pure compute over raw buffers. Each family folder lists its sources in
# sources.cmake: DVR_KERNEL_SOURCES for files built at the baseline, and dvr_isa_sources(<level> ...)
# for files written for one ISA level (appended to DVR_KERNEL_SOURCES_<arch>).
set(DVR_KERNEL_SOURCES core/level.cpp core/cpu_features.cpp registry.cpp)
set(DVR_KERNEL_SOURCES_x86_64 "")
set(DVR_KERNEL_SOURCES_aarch64 "")

file(GLOB _dvr_families LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
list(SORT _dvr_families)
foreach(_f ${_dvr_families})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_f}/sources.cmake)
    include(${CMAKE_CURRENT_SOURCE_DIR}/${_f}/sources.cmake)
  endif()
endforeach()

add_library(dvr_kernels STATIC ${DVR_KERNEL_SOURCES} ${DVR_KERNEL_SOURCES_${DVR_ARCH}})
dvr_project_target(dvr_kernels)
