# Cross build for aarch64 Linux ECUs with Debian's aarch64-linux-gnu-g++. Baseline: ARMv8-A with
# NEON (Cortex-A53/A55/A72 and later). dotprod and i8mm kernels are compiled per file with their own
# flags and chosen at run time. Tests run on the build host through qemu-user.
#
# Target libraries (oneDNN, OpenCV, Google Benchmark) and the arm64 C/C++ runtime come from a
# sysroot unpacked from Debian's arm64 packages by scripts/arm64_sysroot.sh (build/sysroot-arm64).
# The compiler keeps its own libc and libstdc++ headers and link libraries (/usr/aarch64-linux-gnu);
# at run time qemu loads the sysroot's libc, libstdc++ and libgomp, built from the same sources.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# Debian's multiarch layout inside the sysroot: usr/lib/aarch64-linux-gnu.
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)

if(NOT DEFINED DVR_BASELINE_FLAGS)
  set(DVR_BASELINE_FLAGS -march=armv8-a)
endif()

set(DVR_SYSROOT "${CMAKE_CURRENT_LIST_DIR}/../build/sysroot-arm64" CACHE PATH
    "arm64 sysroot made by scripts/arm64_sysroot.sh")
get_filename_component(DVR_SYSROOT "${DVR_SYSROOT}" ABSOLUTE)
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES DVR_SYSROOT)
set(DVR_SYSROOT_READY OFF)
if(EXISTS "${DVR_SYSROOT}/.sysroot-complete")
  set(DVR_SYSROOT_READY ON)
endif()

set(CMAKE_FIND_ROOT_PATH "${DVR_SYSROOT}" /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

# The sysroot's libraries need further libraries (OpenCV's imgcodecs pulls in GDAL and its
# closure, some of it in usr/lib); the linker finds those through -rpath-link. Nothing is recorded
# in the binaries: on the target, and under qemu -L, the loader finds them in these directories.
# They are the target's standard directories, so CMake records no build RPATH into them either.
set(_dvr_rpath_link "")
foreach(_d lib/aarch64-linux-gnu usr/lib/aarch64-linux-gnu lib usr/lib)
  string(APPEND _dvr_rpath_link " -Wl,-rpath-link,${DVR_SYSROOT}/${_d}")
  list(APPEND CMAKE_PLATFORM_IMPLICIT_LINK_DIRECTORIES "${DVR_SYSROOT}/${_d}")
endforeach()
set(CMAKE_EXE_LINKER_FLAGS_INIT "${_dvr_rpath_link}")
set(CMAKE_SHARED_LINKER_FLAGS_INIT "${_dvr_rpath_link}")
set(CMAKE_MODULE_LINKER_FLAGS_INIT "${_dvr_rpath_link}")

# qemu-aarch64 -L: the sysroot when it is there (its own libc, ld-linux, libstdc++, libgomp and all
# target libraries); otherwise, for a kernels-only build, the cross toolchain's runtime. qemu's
# default CPU ("max") has dotprod and i8mm, so every kernel level runs; QEMU_CPU in the environment
# picks another model (e.g. QEMU_CPU=cortex-a72 for a core without dotprod).
if(DVR_SYSROOT_READY)
  set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L "${DVR_SYSROOT}")
else()
  set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu)
endif()
