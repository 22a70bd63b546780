# Native x86-64 build. Baseline: AVX2 + FMA + F16C (Haswell and later, Zen and later).
# AVX-VNNI and AVX-512 kernels are compiled per file with their own flags and chosen at run time.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR x86_64)
set(CMAKE_C_COMPILER gcc)
set(CMAKE_CXX_COMPILER g++)
set(DVR_BASELINE_FLAGS -mavx2 -mfma -mf16c)
