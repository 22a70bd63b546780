# Cross build for aarch64 Linux ECUs. Baseline: ARMv8-A with NEON (Cortex-A53/A55/A72 and later).
# dotprod and i8mm kernels are compiled per file with their own flags and chosen at run time.
# Tests run on the build host through qemu-user (CMAKE_CROSSCOMPILING_EMULATOR).
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)

if(NOT DEFINED DVR_BASELINE_FLAGS)
  set(DVR_BASELINE_FLAGS -march=armv8-a)
endif()

# Target libraries (oneDNN, OpenCV, Google Benchmark) come from a sysroot unpacked from Debian's
# arm64 packages (scripts/arm64_sysroot.sh); libc and libstdc++ from the cross toolchain.
set(DVR_SYSROOT "${CMAKE_CURRENT_LIST_DIR}/../build/sysroot-arm64" CACHE PATH "arm64 sysroot")
set(CMAKE_FIND_ROOT_PATH "${DVR_SYSROOT}" /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64;-L;/usr/aarch64-linux-gnu)
