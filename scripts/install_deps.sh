#!/usr/bin/env bash
# Installs everything the project builds and tests with, from Debian 12 packages, then builds the
# arm64 sysroot for the aarch64 cross build (scripts/arm64_sysroot.sh).
#
# Usage: scripts/install_deps.sh [--no-sysroot]
# Packages already installed are not asked for again; a machine that has them all needs no network.
set -euo pipefail

REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

# amd64 packages, all installed with --no-install-recommends. OpenCV is taken module by module:
# libopencv-dev would pull in some 200 packages.
PACKAGES=(
  # native and cross toolchains, build tools, the test emulator
  g++ make cmake ninja-build binutils
  g++-aarch64-linux-gnu qemu-user
  # the sanitizer and fuzzing build (x86-asan): clang, its sanitizer runtimes and libFuzzer
  # (only recommended by clang, so named), and clang's OpenMP runtime
  clang libclang-rt-14-dev libomp-dev
  # libraries (the aarch64 build takes their arm64 builds from the sysroot)
  libpng-dev libjpeg62-turbo-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libdnnl-dev libbenchmark-dev googletest
  # the instruction-count gate (tests/perf): callgrind and its client-request header
  valgrind
  # the PyTorch reference model and export tools run on /usr/bin/python3
  python3 python3-numpy python3-torch
  python3-sentencepiece
)

log() { printf '[install-deps] %s\n' "$*"; }
die() { printf '[install-deps] error: %s\n' "$*" >&2; exit 1; }

with_sysroot=1
for arg in "$@"; do
  case $arg in
    --no-sysroot) with_sysroot=0 ;;
    *) die "unknown argument '$arg' (usage: scripts/install_deps.sh [--no-sysroot])" ;;
  esac
done

as_root() {
  if [[ $(id -u) -eq 0 ]]; then
    "$@"
  elif command -v sudo >/dev/null; then
    sudo "$@"
  else
    die "installing packages needs root (or sudo): $*"
  fi
}

start=$SECONDS
# Installed packages show as "ii"; packages dpkg has never seen are not printed at all.
declare -A installed=()
while read -r status name; do
  [[ $status == ii ]] && installed[${name%%:*}]=1
done < <(dpkg-query -W -f='${db:Status-Abbrev} ${Package}\n' "${PACKAGES[@]}" 2>/dev/null || true)
missing=()
for p in "${PACKAGES[@]}"; do
  [[ -n ${installed[$p]:-} ]] || missing+=("$p")
done

if [[ ${#missing[@]} -eq 0 ]]; then
  log "all ${#PACKAGES[@]} packages are installed"
else
  log "installing ${#missing[@]} package(s): ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # arm64 package lists are needed by arm64_sysroot.sh; adding the architecture now makes one
  # `apt-get update` fetch both. No arm64 package is installed.
  if ! dpkg --print-foreign-architectures | grep -qx arm64; then
    as_root dpkg --add-architecture arm64
  fi
  log "apt-get update"
  as_root apt-get update -qq || die "apt-get update failed"
  as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" ||
    die "apt-get install failed for: ${missing[*]}"
  log "installed in $((SECONDS - start)) s"
fi

# What the build and the tests call, checked by name so that a failure says what is missing.
for tool in g++ clang++ make cmake ninja aarch64-linux-gnu-g++ qemu-aarch64 readelf dpkg-deb; do
  command -v "$tool" >/dev/null || die "'$tool' is not on PATH after installing the packages"
done
[[ -f $(clang++ -print-file-name=libclang_rt.fuzzer-x86_64.a) ]] ||
  die "clang's libFuzzer runtime is missing (libclang-rt-14-dev)"
[[ -f /usr/src/googletest/CMakeLists.txt ]] || die "GoogleTest sources missing in /usr/src/googletest"
[[ -f /usr/include/oneapi/dnnl/dnnl.hpp ]] || die "oneDNN headers missing (libdnnl-dev)"
[[ -f /usr/include/png.h && -f /usr/include/jpeglib.h ]] || die "libpng / libjpeg headers missing (libpng-dev, libjpeg62-turbo-dev)"
[[ -f /usr/include/opencv4/opencv2/imgcodecs.hpp ]] || die "OpenCV headers missing"
[[ -f /usr/include/benchmark/benchmark.h ]] || die "Google Benchmark headers missing"
/usr/bin/python3 -c 'import numpy, torch' 2>/dev/null ||
  die "/usr/bin/python3 cannot import numpy and torch (python3-numpy, python3-torch)"

if [[ $with_sysroot -eq 1 ]]; then
  "$REPO_ROOT/scripts/arm64_sysroot.sh"
fi
log "done in $((SECONDS - start)) s"
