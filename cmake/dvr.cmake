# Build helpers shared by every folder of the project.

# DVR_ARCH: x86_64 or aarch64, from the (possibly cross) target processor.
macro(dvr_detect_target_arch)
  string(TOLOWER "${CMAKE_SYSTEM_PROCESSOR}" _dvr_proc)
  if(_dvr_proc MATCHES "^(x86_64|amd64)$")
    set(DVR_ARCH x86_64)
  elseif(_dvr_proc MATCHES "^(aarch64|arm64)$")
    set(DVR_ARCH aarch64)
  else()
    message(FATAL_ERROR "Unsupported target processor '${CMAKE_SYSTEM_PROCESSOR}': "
                        "DiffVLA++ Runtime targets x86_64 and aarch64")
  endif()
  message(STATUS "DiffVLA++ Runtime target architecture: ${DVR_ARCH}")
endmacro()

# Flags for the project's own code: exact arithmetic (no contraction, no fast-math) and
# warnings as errors. Third-party code (GoogleTest) never gets these.
set(DVR_COMMON_OPTIONS
  -ffp-contract=off -fno-fast-math -fno-math-errno
  -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wcast-align -Wno-psabi
  -Werror)

function(dvr_project_target target)
  target_compile_options(${target} PRIVATE ${DVR_COMMON_OPTIONS})
  target_compile_options(${target} PRIVATE ${DVR_BASELINE_FLAGS})
  target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR})
endfunction()

# Per-file instruction-set flags: a kernel file written for one ISA level is compiled with exactly
# that level's flags, so the rest of the binary keeps the baseline and the choice is made at run time.
set(DVR_ISA_FLAGS_avx2 -mavx2 -mfma -mf16c)
set(DVR_ISA_FLAGS_avx2_vnni -mavx2 -mfma -mf16c -mavxvnni)
set(DVR_ISA_FLAGS_avx512 -mavx2 -mfma -mf16c -mavx512f -mavx512bw -mavx512vl -mavx512dq -mavx512vnni)
set(DVR_ISA_FLAGS_neon "")
set(DVR_ISA_FLAGS_neon_dotprod -march=armv8.2-a+dotprod)
set(DVR_ISA_FLAGS_neon_i8mm -march=armv8.2-a+dotprod+i8mm)

function(dvr_isa_sources level)
  set_source_files_properties(${ARGN} PROPERTIES COMPILE_OPTIONS "${DVR_ISA_FLAGS_${level}}")
endfunction()

macro(dvr_find_dependencies)
  find_package(Threads REQUIRED)
  find_package(OpenMP REQUIRED COMPONENTS CXX)

  # A cross build takes libpng, libjpeg, OpenCV, oneDNN and Google Benchmark from the sysroot that the toolchain
  # file points at (toolchains/aarch64-linux-gnu.cmake sets DVR_SYSROOT and DVR_SYSROOT_READY).
  if(CMAKE_CROSSCOMPILING AND NOT DVR_KERNELS_ONLY AND DEFINED DVR_SYSROOT_READY
     AND NOT DVR_SYSROOT_READY)
    message(FATAL_ERROR "No arm64 sysroot at ${DVR_SYSROOT}: run scripts/arm64_sysroot.sh "
                        "(or configure with -DDVR_KERNELS_ONLY=ON for the kernels alone)")
  endif()

  if(NOT DVR_KERNELS_ONLY)
  # Scene images are decoded with libpng and libjpeg(-turbo) directly (runtime/scene.cpp).
  find_package(PNG)
  find_package(JPEG)
  if(NOT PNG_FOUND OR NOT JPEG_FOUND)
    if(CMAKE_CROSSCOMPILING AND DEFINED DVR_SYSROOT)
      message(FATAL_ERROR "libpng or libjpeg (headers and libraries) not found in the sysroot "
                          "${DVR_SYSROOT}: a sysroot made before they were added lacks them; run "
                          "scripts/arm64_sysroot.sh again")
    endif()
    message(FATAL_ERROR "libpng or libjpeg not found: install libpng-dev and libjpeg62-turbo-dev")
  endif()
  # jconfig.h lives in the multiarch directory (usr/include/<triplet>), which a cross compiler does
  # not search inside the sysroot; natively it is an implicit directory and adds no flag.
  find_path(DVR_JPEG_CONFIG_INCLUDE jconfig.h PATH_SUFFIXES ${CMAKE_LIBRARY_ARCHITECTURE} REQUIRED)
  set_property(TARGET JPEG::JPEG APPEND PROPERTY INTERFACE_INCLUDE_DIRECTORIES ${DVR_JPEG_CONFIG_INCLUDE})

  # OpenCV draws the pictures of `diffvla run --viz` (runtime/viz.cpp) and nothing else; several
  # tests use it to make and check images. DVR_WITH_OPENCV defaults to whether it is found.
  find_path(DVR_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4)
  set(_dvr_opencv_found ON)
  if(NOT DVR_OPENCV_INCLUDE)
    set(_dvr_opencv_found OFF)
  endif()
  foreach(_m imgcodecs imgproc core)
    find_library(DVR_OPENCV_${_m} opencv_${_m})
    if(NOT DVR_OPENCV_${_m})
      set(_dvr_opencv_found OFF)
    endif()
  endforeach()
  option(DVR_WITH_OPENCV "Draw pictures (diffvla run --viz) and build the tests that use OpenCV"
         ${_dvr_opencv_found})
  if(DVR_WITH_OPENCV AND NOT _dvr_opencv_found)
    message(FATAL_ERROR "DVR_WITH_OPENCV is ON but OpenCV (core, imgproc, imgcodecs) was not found "
                        "(configure with -DDVR_WITH_OPENCV=OFF to build without pictures)")
  endif()
  if(DVR_WITH_OPENCV)
    message(STATUS "OpenCV: ${DVR_OPENCV_INCLUDE}: pictures (--viz) and the OpenCV-based tests are built")
    add_library(dvr_opencv INTERFACE)
    target_include_directories(dvr_opencv SYSTEM INTERFACE ${DVR_OPENCV_INCLUDE})
    foreach(_m imgcodecs imgproc core)
      target_link_libraries(dvr_opencv INTERFACE ${DVR_OPENCV_${_m}})
    endforeach()
    target_compile_definitions(dvr_opencv INTERFACE DVR_WITH_OPENCV=1)
    # What the pictures use: drawing (imgproc) only; the picture file is written with libpng /
    # libjpeg, so diffvla never loads imgcodecs and its dependency closure.
    add_library(dvr_opencv_draw INTERFACE)
    target_include_directories(dvr_opencv_draw SYSTEM INTERFACE ${DVR_OPENCV_INCLUDE})
    target_link_libraries(dvr_opencv_draw INTERFACE ${DVR_OPENCV_imgproc} ${DVR_OPENCV_core})
    target_compile_definitions(dvr_opencv_draw INTERFACE DVR_WITH_OPENCV=1)
  else()
    message(STATUS "OpenCV: not used (DVR_WITH_OPENCV=OFF): no pictures (--viz); the tests that "
                   "need OpenCV are not built")
  endif()
  endif()

  if(DVR_WITH_ONEDNN)
    find_path(DVR_DNNL_INCLUDE oneapi/dnnl/dnnl.hpp REQUIRED)
    find_library(DVR_DNNL_LIB dnnl REQUIRED)
    add_library(dvr_dnnl INTERFACE)
    target_include_directories(dvr_dnnl SYSTEM INTERFACE ${DVR_DNNL_INCLUDE})
    target_link_libraries(dvr_dnnl INTERFACE ${DVR_DNNL_LIB})
    target_compile_definitions(dvr_dnnl INTERFACE DVR_WITH_ONEDNN=1)
  endif()

  if(DVR_BUILD_BENCH)
    find_path(DVR_BENCHMARK_INCLUDE benchmark/benchmark.h REQUIRED)
    find_library(DVR_BENCHMARK_LIB benchmark REQUIRED)
    add_library(dvr_benchmark INTERFACE)
    target_include_directories(dvr_benchmark SYSTEM INTERFACE ${DVR_BENCHMARK_INCLUDE})
    target_link_libraries(dvr_benchmark INTERFACE ${DVR_BENCHMARK_LIB} Threads::Threads)
  endif()

  if(DVR_BUILD_TESTS)
    # GoogleTest is built from Debian's sources for the target, so the cross build needs no
    # prebuilt arm64 test libraries.
    set(DVR_GTEST_SRC /usr/src/googletest CACHE PATH "GoogleTest source tree")
    set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)
    set(BUILD_GMOCK OFF CACHE BOOL "" FORCE)
    add_subdirectory(${DVR_GTEST_SRC} ${CMAKE_BINARY_DIR}/_deps/googletest EXCLUDE_FROM_ALL)
  endif()
endmacro()

# The baseline every file of the project is compiled for; a toolchain file may set it.
if(NOT DEFINED DVR_BASELINE_FLAGS)
  string(TOLOWER "${CMAKE_SYSTEM_PROCESSOR}" _dvr_proc0)
  if(_dvr_proc0 MATCHES "^(x86_64|amd64)$")
    set(DVR_BASELINE_FLAGS -mavx2 -mfma -mf16c)
  else()
    set(DVR_BASELINE_FLAGS "")
  endif()
endif()
