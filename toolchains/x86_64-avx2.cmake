# Native x86-64 build. Baseline: AVX2 + FMA + F16C (Haswell and later, Zen and later).
# AVX-VNNI and AVX-512 kernels are compiled per file with their own flags and chosen at run time.
# (No CMAKE_SYSTEM_NAME here: this is a native build, and setting it would mark it as a cross build.)
set(CMAKE_C_COMPILER gcc)
set(CMAKE_CXX_COMPILER g++)
set(DVR_BASELINE_FLAGS -mavx2 -mfma -mf16c)
