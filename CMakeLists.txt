cmake_minimum_required(VERSION 3.22)
project(diffvla_runtime VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(DVR_BUILD_TESTS "Build the GoogleTest suites" ON)
option(DVR_BUILD_BENCH "Build the Google Benchmark suites" ON)
option(DVR_WITH_ONEDNN "Link oneDNN for the fast profile and side-by-side benchmarks" ON)
# libFuzzer targets (tests/fuzz); clang only. The code outside kernels/ is then compiled with
# coverage instrumentation (-fsanitize=fuzzer-no-link), so that the test suite and the fuzz
# targets share one build (the x86-asan preset).
option(DVR_BUILD_FUZZERS "Build the libFuzzer targets (clang only)" OFF)
# Kernels and their tests only: needs nothing but the compiler, OpenMP and GoogleTest's sources.
option(DVR_KERNELS_ONLY "Build only kernels/ and the kernel tests" OFF)
# Fully static executables (-static): a deployable binary with no shared-library closure. Libraries
# are then looked up as archives first, and no shared library is built.
option(DVR_STATIC_EXECUTABLES "Link the executables fully static" OFF)
# The C API examples (examples/), built against the package targets of this build.
option(DVR_BUILD_EXAMPLES "Build the C API examples" OFF)
if(DVR_KERNELS_ONLY)
  set(DVR_WITH_ONEDNN OFF)
  set(DVR_BUILD_BENCH OFF)
endif()

include(cmake/dvr.cmake)
if(DVR_BUILD_FUZZERS AND NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "DVR_BUILD_FUZZERS needs clang (libFuzzer); configure with the x86-asan preset")
endif()
dvr_detect_target_arch()
if(DVR_STATIC_EXECUTABLES)
  set(CMAKE_FIND_LIBRARY_SUFFIXES .a .so)
  add_link_options("$<$<STREQUAL:$<TARGET_PROPERTY:TYPE>,EXECUTABLE>:-static>")
endif()
dvr_find_dependencies()

add_subdirectory(kernels)
# Coverage for the fuzzers from here on: the file, scene and command-line code they feed. The
# kernels see no fuzz input, and instrumenting them would double their (sanitizer) compile time.
if(DVR_BUILD_FUZZERS)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(NOT DVR_KERNELS_ONLY)
  add_subdirectory(weights)
  add_subdirectory(graph)
  add_subdirectory(runtime)
  include(cmake/package.cmake)
  if(DVR_BUILD_EXAMPLES)
    add_subdirectory(examples)
  endif()
  if(DVR_STATIC_EXECUTABLES)
    dvr_write_deploy_list()
  endif()
endif()

if(DVR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DVR_BUILD_BENCH)
  add_subdirectory(bench)
endif()
