#!/usr/bin/env bash
# Runs every test of the project: installs the dependencies, builds the x86-release preset
# natively and the aarch64-release preset cross, and runs both test suites (aarch64 under
# qemu-aarch64); installs both builds and builds and runs the C API examples against each install
# (scripts/test_install.sh), builds the fully static aarch64-deploy artefact and runs it under
# qemu-aarch64 without a sysroot; then builds the x86-asan preset (clang, AddressSanitizer +
# UndefinedBehaviorSanitizer), runs each libFuzzer target for a bounded time and the whole test
# suite under the sanitizers. Prints the time of each phase and exits non-zero if anything failed.
#
# Usage: scripts/test.sh [--skip-deps] [--quick]
#   --skip-deps  do not run scripts/install_deps.sh (packages and the sysroot are already there)
#   --quick      leave out the sanitizer build, its tests and the fuzz runs (for local iteration;
#                CI runs everything)
# Environment: DVR_FUZZ_SECONDS, the time each fuzz target runs (default 60).
# Builds and test runs use two jobs: the reference machine, like CI, has two cores.
# shellcheck disable=SC2317  # the phase functions are called through phase()
set -uo pipefail

REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO_ROOT" || exit 1
LOG_DIR=$REPO_ROOT/build/test-logs
mkdir -p "$LOG_DIR"

skip_deps=0
quick=0
for arg in "$@"; do
  case $arg in
    --skip-deps) skip_deps=1 ;;
    --quick) quick=1 ;;
    *) echo "usage: scripts/test.sh [--skip-deps] [--quick]" >&2; exit 2 ;;
  esac
done
FUZZ_TARGETS=(fuzz_model_file fuzz_scene fuzz_cli)
FUZZ_SECONDS=${DVR_FUZZ_SECONDS:-60}

phase_names=()
phase_results=()
phase_seconds=()
failed=0
tests_passed=0
tests_failed=0

# phase NAME COMMAND... : runs COMMAND, records its result and wall time.
phase() {
  local name=$1 start rc
  shift
  printf '\n==== %s: %s\n' "$name" "$*"
  start=$SECONDS
  "$@"
  rc=$?
  phase_names+=("$name")
  phase_seconds+=($((SECONDS - start)))
  if [[ $rc -eq 0 ]]; then
    phase_results+=(ok)
  else
    phase_results+=("FAILED (exit $rc)")
    failed=1
  fi
  return $rc
}

# phase_ok NAME: the phase NAME ran and passed.
phase_ok() {
  local i
  for i in "${!phase_names[@]}"; do
    [[ ${phase_names[$i]} == "$1" && ${phase_results[$i]} == ok ]] && return 0
  done
  return 1
}

skipped() {
  phase_names+=("$1")
  phase_seconds+=(0)
  phase_results+=("skipped: $2")
}

configure_and_build() {
  cmake --preset "$1" && cmake --build --preset "$1"
}

# Runs ctest for a preset and adds its pass/fail counts to the totals.
run_tests() {
  local preset=$1 log=$LOG_DIR/ctest-$1.log rc summary total fails
  ctest --preset "$preset" 2>&1 | tee "$log"
  rc=${PIPESTATUS[0]}
  summary=$(grep -E '^[0-9]+% tests passed, [0-9]+ tests? failed out of [0-9]+' "$log" | tail -1)
  if [[ -n $summary ]]; then
    fails=$(sed -E 's/.* ([0-9]+) tests? failed out of ([0-9]+).*/\1/' <<< "$summary")
    total=$(sed -E 's/.* failed out of ([0-9]+).*/\1/' <<< "$summary")
    tests_passed=$((tests_passed + total - fails))
    tests_failed=$((tests_failed + fails))
  elif [[ $rc -eq 0 ]]; then
    rc=1  # ctest ran nothing it could report on
  fi
  return "$rc"
}

build_and_test() {
  local preset=$1
  if phase "build $preset" configure_and_build "$preset"; then
    phase "test $preset" run_tests "$preset"
  else
    skipped "test $preset" "the build failed"
  fi
}

# The installed package's consumers (scripts/test_install.sh): the examples against an x86 and an
# aarch64 install, then the fully static aarch64 artefact (the aarch64-deploy preset) under qemu
# without a sysroot. Each needs the x86 step's outputs.
install_and_deploy() {
  if ! phase_ok "build x86-release" || ! phase_ok "build aarch64-release"; then
    skipped "install, examples, deploy" "a build failed"
    return
  fi
  phase "install, examples x86" scripts/test_install.sh host || {
    skipped "install, examples aarch64" "the x86 step failed"
    return
  }
  phase "install, examples aarch64" scripts/test_install.sh aarch64
  if phase "build aarch64-deploy" configure_and_build aarch64-deploy; then
    phase "test aarch64-deploy" scripts/test_install.sh deploy
  else
    skipped "test aarch64-deploy" "the build failed"
  fi
}

# Runs one libFuzzer target of the x86-asan build for FUZZ_SECONDS on a scratch copy of its seed
# corpus (the repository is never written), with freshly generated model seeds added so that a
# change of the format does not leave the fuzzer on stale ones. A crash, a leak, a timeout (10 s
# per input) or going over 2 GB fails the run; the crashing input is kept in build/fuzz/<target>.
# Prints the executions and the coverage reached.
run_fuzzer() {
  local target=$1 build=$REPO_ROOT/build/x86-asan work=$REPO_ROOT/build/fuzz/$1
  local log=$LOG_DIR/$1.log rc
  rm -rf "$work"
  mkdir -p "$work/corpus" "$work/artifacts"
  cp -R "$REPO_ROOT/tests/fuzz/corpus/$target/." "$work/corpus/"
  if [[ $target == fuzz_model_file ]]; then
    mkdir -p "$work/generated"
    "$build/tests/fuzz/dvr_fuzz_make_seeds" models "$work/generated" || return 1
    cp "$work/generated"/* "$work/corpus/"
  fi
  echo "$target: $(find "$work/corpus" -type f | wc -l) seed inputs, ${FUZZ_SECONDS} s"
  # One process, one job: the machine has two cores and the other phases use them in turn.
  (cd "$work" && UBSAN_OPTIONS=print_stacktrace=1 "$build/tests/fuzz/$target" \
     -max_total_time="$FUZZ_SECONDS" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
     -artifact_prefix="$work/artifacts/" corpus) > "$log" 2>&1
  rc=$?
  # The status lines after the seeds and at the end ("#N DONE cov: C ft: F corp: ...") and the
  # final statistics.
  grep -E '^#[0-9]+[[:space:]]+(INITED|DONE)' "$log"
  grep -E '^stat::(number_of_executed_units|average_exec_per_sec|new_units_added|peak_rss_mb)' "$log"
  if [[ $rc -ne 0 ]]; then
    echo "$target failed (exit $rc); the end of $log:"
    tail -60 "$log"
    ls -l "$work/artifacts"
  fi
  return "$rc"
}

total_start=$SECONDS
deps_ok=1
if [[ $skip_deps -eq 1 ]]; then
  skipped "install dependencies" "--skip-deps"
else
  phase "install dependencies" scripts/install_deps.sh || deps_ok=0
fi

if [[ $deps_ok -eq 1 ]]; then
  # Native first: it finds most problems, and fastest. The sanitizer build is the slowest to
  # compile; its fuzz runs come before its test suite because a crash there shows in seconds.
  build_and_test x86-release
  build_and_test aarch64-release
  install_and_deploy
  if [[ $quick -eq 1 ]]; then
    skipped "build x86-asan" "--quick"
    skipped "fuzz, test x86-asan" "--quick"
  elif phase "build x86-asan" configure_and_build x86-asan; then
    for t in "${FUZZ_TARGETS[@]}"; do
      phase "fuzz $t" run_fuzzer "$t"
    done
    phase "test x86-asan" run_tests x86-asan
  else
    skipped "fuzz, test x86-asan" "the build failed"
  fi
else
  skipped "builds and tests" "the dependencies could not be installed"
fi

printf '\n==== summary (logs in %s)\n' "${LOG_DIR#"$REPO_ROOT"/}"
for i in "${!phase_names[@]}"; do
  printf '  %-28s %6d s  %s\n' "${phase_names[$i]}" "${phase_seconds[$i]}" "${phase_results[$i]}"
done
printf '  %-28s %6d s\n' "total" $((SECONDS - total_start))
echo "tests: $tests_passed passed, $tests_failed failed"
exit $failed
