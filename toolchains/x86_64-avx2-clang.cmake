# Native x86-64 build with Debian's clang (14) instead of g++, for the sanitizer and fuzzing preset
# (x86-asan): libFuzzer and the sanitizer runtimes come with clang (libclang-rt-14-dev), and
# clang's OpenMP is libomp (libomp-dev). Same baseline as x86_64-avx2.cmake.
set(CMAKE_C_COMPILER clang)
set(CMAKE_CXX_COMPILER clang++)
set(DVR_BASELINE_FLAGS -mavx2 -mfma -mf16c)
