#!/usr/bin/env bash
# Consumers of the installed package, and the deployable aarch64 artefact.
#
#   host     installs build/x86-release to a scratch prefix, checks what it holds (headers, both
#            libraries, the SONAME and the exported symbols of libdiffvla.so, the CMake and
#            pkg-config files, nothing of the tests) and builds the examples against that prefix
#            alone: plan_cycle.c with pkg-config (shared, and --static from a copy of the prefix
#            without the shared library), plan_cycle.cpp and plan_cycle.c with find_package(diffvla)
#   aarch64  the same from build/aarch64-release with the cross compilers, run under qemu-aarch64
#   deploy   the aarch64-deploy build (build/aarch64-deploy): the ELF NEEDED entries of its
#            binaries (only libc, libm, libstdc++, libgcc_s, libgomp and the loader may appear;
#            the preset links them fully static, so none do), and its binaries run under
#            qemu-aarch64 WITHOUT a sysroot (-L): the examples, and the runner on the golden scene
# Every example prints its cycle's result as exact bits; all outputs, on both architectures and
# from the static artefact, must be byte-identical, and the static runner's chosen trajectory must
# equal the x86 runner's. The tiny DiffVLA++ model (both branches, seed 1) is exported once.
#
# Usage: scripts/test_install.sh [host] [aarch64] [deploy]   (none: all three, in that order)
# The builds must exist (scripts/test.sh makes them; `cmake --build --preset aarch64-deploy` for
# deploy). Work files: build/test-install/. Exits non-zero, naming the check, on any failure.
set -euo pipefail

REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO_ROOT"
WORK=$REPO_ROOT/build/test-install
SYSROOT=$REPO_ROOT/build/sysroot-arm64
SCENE=$REPO_ROOT/tests/golden/e2e_tiny/scene
PY=/usr/bin/python3
# The deployable closure: what a dynamically linked artefact may need at most.
ALLOWED_NEEDED=(libc.so.6 libm.so.6 libstdc++.so.6 libgomp.so.1 libgcc_s.so.1 ld-linux-aarch64.so.1)

die() { printf 'test_install: FAILED: %s\n' "$*" >&2; exit 1; }
log() { printf '[test_install] %s\n' "$*"; }

steps=("$@")
[[ ${#steps[@]} -eq 0 ]] && steps=(host aarch64 deploy)
for s in "${steps[@]}"; do
  case $s in
    host | aarch64 | deploy) ;;
    *) echo "usage: scripts/test_install.sh [host] [aarch64] [deploy]" >&2; exit 2 ;;
  esac
done

# Every example build, by its path under build/test-install/<arch>/.
EXAMPLES=(plan_cycle_c_pc plan_cycle_c_pc_static examples/plan_cycle_cpp
          examples/plan_cycle_cpp_static examples/plan_cycle_c)
MODEL=$WORK/model.dvr
EXPECTED=$WORK/expected.txt  # the first example's output; every other one must match it
mkdir -p "$WORK"
if [[ ! -s $MODEL ]]; then
  log "exporting the tiny DiffVLA++ model (e2e + vla, seed 1)"
  PYTHONPATH=$REPO_ROOT/weights/python "$PY" -m dvr_model export --config tiny --branches e2e,vla \
    --seed 1 --llm-weights q4_0 --quiet --out "$MODEL.tmp" || die "the model export failed"
  mv "$MODEL.tmp" "$MODEL"
fi

# check_output NAME FILE: FILE (an example's output) is a plan and equals the expected output.
check_output() {
  local name=$1 out=$2
  grep -qx 'status ok' "$out" || die "$name: no plan: $(head -1 "$out")"
  grep -q '^pose 0 ' "$out" || die "$name: no trajectory in its output"
  if [[ ! -f $EXPECTED ]]; then
    cp "$out" "$EXPECTED"
    log "$name: reference output ($(grep -c '^pose' "$out") poses, $(grep chosen_index "$out"))"
  elif ! cmp -s "$EXPECTED" "$out"; then
    diff "$EXPECTED" "$out" >&2 || true
    die "$name: its output differs from the first example's ($EXPECTED)"
  else
    log "$name: identical output"
  fi
}

# run_example NAME OUT COMMAND...: runs an example on the model; it must exit 0.
run_example() {
  local name=$1 out=$2 rc=0
  shift 2
  "$@" "$MODEL" > "$out" 2> "$out.err" || rc=$?
  if [[ $rc -ne 0 ]]; then
    cat "$out" "$out.err" >&2
    die "$name exited with $rc"
  fi
  check_output "$name" "$out"
}

# check_prefix PREFIX READELF NM: the installed tree holds what it should, and nothing else.
check_prefix() {
  local prefix=$1 readelf=$2 nm=$3 f soname exported bad
  for f in include/diffvla/diffvla.h include/diffvla/diffvla.hpp lib/libdiffvla.a \
           lib/libdiffvla.so lib/cmake/diffvla/diffvlaConfig.cmake \
           lib/cmake/diffvla/diffvlaConfigVersion.cmake lib/cmake/diffvla/diffvlaTargets.cmake \
           lib/pkgconfig/diffvla.pc bin/diffvla; do
    [[ -e $prefix/$f ]] || die "$prefix: $f was not installed"
  done
  local allowed='include/diffvla/[^/]+\.hp?p?|lib/libdiffvla\.(a|so(\.[0-9]+)*)'
  allowed+='|lib/cmake/diffvla/[^/]+\.cmake|lib/pkgconfig/diffvla\.pc|bin/diffvla'
  bad=$(find "$prefix" -type f -o -type l | sed "s|^$prefix/||" | grep -Ev "^($allowed)\$" || true)
  [[ -z $bad ]] || die "$prefix: unexpected installed files: $bad"
  soname=$("$readelf" -d "$prefix/lib/libdiffvla.so" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
  [[ $soname == libdiffvla.so.1 ]] ||
    die "libdiffvla.so: SONAME '$soname', expected libdiffvla.so.1"
  [[ -e $prefix/lib/$soname ]] || die "$prefix/lib/$soname (the SONAME's link) is missing"
  # Defined dynamic symbols, without the version node itself (an absolute symbol named DIFFVLA_1).
  exported=$("$nm" -D --defined-only "$prefix/lib/libdiffvla.so" | awk '$2 != "A" { print $3 }')
  [[ -n $exported ]] || die "libdiffvla.so exports nothing"
  bad=$(grep -v '^dvr_' <<< "$exported" || true)
  [[ -z $bad ]] ||
    die "libdiffvla.so exports symbols outside the C API: $(head -5 <<< "$bad" | tr '\n' ' ')"
  grep -qx 'dvr_open_file@@DIFFVLA_1' <<< "$exported" ||
    die "libdiffvla.so does not export dvr_open_file@@DIFFVLA_1"
  log "$prefix: SONAME $soname, $(wc -l <<< "$exported") exported dvr_* symbols"
}

# pc PREFIX ARGS...: pkg-config over PREFIX's package files alone.
pc() { PKG_CONFIG_PATH="" PKG_CONFIG_LIBDIR=$1/lib/pkgconfig pkg-config "${@:2}"; }

# build_examples ARCH PREFIX CC CMAKE_ARGS...: builds every example against PREFIX alone.
build_examples() {
  local arch=$1 prefix=$2 cc=$3 dir=$WORK/$1
  shift 3
  rm -rf "$dir/examples" "$dir/static-prefix"
  mkdir -p "$dir"
  pc "$prefix" --exists diffvla || die "pkg-config finds no diffvla in $prefix"
  local static_libs
  static_libs=$(pc "$prefix" --static --libs diffvla)
  [[ $static_libs == *-lgomp*-lstdc++* ]] ||
    die "pkg-config --static --libs diffvla lacks -lgomp / -lstdc++: $static_libs"
  # shellcheck disable=SC2046  # pkg-config's flags are words
  "$cc" -std=c99 -Wall -Wextra -Wpedantic -Werror "$REPO_ROOT/examples/plan_cycle.c" \
    $(pc "$prefix" --cflags --libs diffvla) -Wl,-rpath,"$prefix/lib" -o "$dir/plan_cycle_c_pc" ||
    die "$arch: plan_cycle.c does not build with pkg-config"
  # An integrator with the static library alone: pkg-config --static brings the rest.
  cp -a "$prefix" "$dir/static-prefix"
  rm -f "$dir/static-prefix"/lib/libdiffvla.so*
  # shellcheck disable=SC2046
  "$cc" -std=c99 -Wall -Wextra -Wpedantic -Werror "$REPO_ROOT/examples/plan_cycle.c" \
    $(pc "$dir/static-prefix" --cflags --static --libs diffvla) -o "$dir/plan_cycle_c_pc_static" ||
    die "$arch: plan_cycle.c does not build with pkg-config --static"
  cmake -S "$REPO_ROOT/examples" -B "$dir/examples" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_EXPORT_COMPILE_COMMANDS=ON "$@" > "$dir/examples-configure.log" ||
    { cat "$dir/examples-configure.log" >&2; die "$arch: examples/ does not configure"; }
  cmake --build "$dir/examples" -j2 > "$dir/examples-build.log" ||
    { cat "$dir/examples-build.log" >&2; die "$arch: the CMake examples do not build"; }
  if grep -q -- "-I$REPO_ROOT" "$dir/examples/compile_commands.json"; then
    die "$arch: the CMake examples were compiled with an include path into the source tree"
  fi
}

# needed FILE: the ELF NEEDED entries of FILE, one a line.
needed() { "$1" -d "$2" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'; }

step_host() {
  local prefix=$WORK/x86/prefix dir=$WORK/x86 e
  rm -f "$EXPECTED"
  [[ -x build/x86-release/runtime/diffvla ]] ||
    die "no x86-release build (cmake --build --preset x86-release)"
  rm -rf "$prefix"
  cmake --install build/x86-release --prefix "$prefix" > "$WORK/x86-install.log" ||
    { cat "$WORK/x86-install.log" >&2; die "cmake --install build/x86-release failed"; }
  check_prefix "$prefix" readelf nm
  build_examples x86 "$prefix" cc -DCMAKE_PREFIX_PATH="$prefix"
  needed readelf "$dir/plan_cycle_c_pc" | grep -qx libdiffvla.so.1 ||
    die "x86: plan_cycle_c_pc does not need libdiffvla.so.1"
  for e in plan_cycle_c_pc_static examples/plan_cycle_cpp_static examples/plan_cycle_c; do
    if needed readelf "$dir/$e" | grep -q libdiffvla; then die "x86: $e needs libdiffvla.so"; fi
  done
  for e in "${EXAMPLES[@]}"; do
    run_example "x86 ${e##*/}" "$dir/${e##*/}.out" "$dir/$e"
  done
  # The runner's result on the golden scene, for the deploy step.
  "$prefix/bin/diffvla" run --model "$MODEL" --scene "$SCENE" --threads 2 \
    --json "$WORK/x86-run.json" > "$WORK/x86-run.log" 2>&1 ||
    { cat "$WORK/x86-run.log" >&2; die "x86: the installed diffvla run failed"; }
}

step_aarch64() {
  local prefix=$WORK/aarch64/prefix dir=$WORK/aarch64 e
  [[ -f $EXPECTED ]] || die "aarch64: run the host step first (its output is the reference)"
  [[ -f build/aarch64-release/runtime/diffvla ]] || die "no aarch64-release build"
  rm -rf "$prefix"
  cmake --install build/aarch64-release --prefix "$prefix" > "$WORK/aarch64-install.log" ||
    { cat "$WORK/aarch64-install.log" >&2; die "cmake --install build/aarch64-release failed"; }
  check_prefix "$prefix" aarch64-linux-gnu-readelf aarch64-linux-gnu-nm
  # The project's toolchain file as the consumer's; diffvla_DIR, since the toolchain confines
  # package searches to the sysroot.
  build_examples aarch64 "$prefix" aarch64-linux-gnu-gcc \
    -DCMAKE_TOOLCHAIN_FILE="$REPO_ROOT/toolchains/aarch64-linux-gnu.cmake" \
    -Ddiffvla_DIR="$prefix/lib/cmake/diffvla"
  for e in "${EXAMPLES[@]}"; do
    aarch64-linux-gnu-readelf -h "$dir/$e" | grep -q AArch64 ||
      die "aarch64: $e is not an AArch64 binary"
    run_example "aarch64 ${e##*/}" "$dir/${e##*/}.out" qemu-aarch64 -L "$SYSROOT" "$dir/$e"
  done
}

# chosen JSON: the status, chosen plan and top-k of a `diffvla run --json` file, canonical.
chosen() {
  "$PY" -c 'import json, sys
j = json.load(open(sys.argv[1]))
keys = ("status", "chosen", "arbiter", "topk")
print(json.dumps({k: j.get(k) for k in keys}, sort_keys=True))' "$1"
}

step_deploy() {
  local build=$REPO_ROOT/build/aarch64-deploy list bin n size
  [[ -f $EXPECTED && -f $WORK/x86-run.json ]] ||
    die "deploy: run the host step first (its output is the reference)"
  list=$build/deploy_binaries.txt
  [[ -f $list ]] || die "no aarch64-deploy build (cmake --preset aarch64-deploy;" \
    "cmake --build --preset aarch64-deploy)"
  [[ -s $list ]] || die "$list lists no binaries"
  while read -r bin; do
    [[ -f $bin ]] || die "deploy: $bin was not built"
    aarch64-linux-gnu-readelf -h "$bin" | grep -q AArch64 ||
      die "deploy: $bin is not an AArch64 binary"
    while read -r n; do
      [[ -z $n ]] && continue
      [[ " ${ALLOWED_NEEDED[*]} " == *" $n "* ]] ||
        die "deploy: ${bin##*/} needs $n (allowed: ${ALLOWED_NEEDED[*]})"
    done < <(needed aarch64-linux-gnu-readelf "$bin")
    size=$(stat -c %s "$bin")
    if aarch64-linux-gnu-readelf -l "$bin" | grep -q 'INTERP'; then
      log "deploy: ${bin##*/}: $size bytes, dynamic, NEEDED:" \
        "$(needed aarch64-linux-gnu-readelf "$bin" | tr '\n' ' ')"
    else
      log "deploy: ${bin##*/}: $size bytes, static (no interpreter, no NEEDED)"
    fi
  done < "$list"
  # No sysroot: qemu gets no -L and no QEMU_LD_PREFIX; a binary needing a shared library fails.
  while read -r bin; do
    case ${bin##*/} in
      plan_cycle*)
        run_example "deploy ${bin##*/} (qemu, no sysroot)" "$WORK/deploy-${bin##*/}.out" \
          env -u QEMU_LD_PREFIX qemu-aarch64 "$bin" ;;
      diffvla)
        env -u QEMU_LD_PREFIX qemu-aarch64 "$bin" run --model "$MODEL" --scene "$SCENE" \
          --threads 2 --json "$WORK/deploy-run.json" > "$WORK/deploy-run.log" 2>&1 ||
          { cat "$WORK/deploy-run.log" >&2; die "deploy: the static diffvla failed under qemu"; }
        [[ $(chosen "$WORK/deploy-run.json") == "$(chosen "$WORK/x86-run.json")" ]] ||
          die "deploy: the static diffvla's result differs from x86's ($WORK/deploy-run.json)"
        log "deploy: diffvla run (qemu, no sysroot): the same status, plan and top-k as x86" ;;
    esac
  done < "$list"
  grep -q '/diffvla$' "$list" ||
    die "deploy: the runner is not in the artefact (configured with DVR_WITH_OPENCV=ON?)"
}

for s in "${steps[@]}"; do
  log "---- $s"
  "step_$s"
done
log "all checks passed: ${steps[*]}"
