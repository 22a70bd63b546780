#!/usr/bin/env bash
# Runs every test of the project: installs the dependencies, builds the x86-release preset
# natively and the aarch64-release preset cross, and runs both test suites (aarch64 under
# qemu-aarch64). Prints the time of each phase and exits non-zero if anything failed.
#
# Usage: scripts/test.sh [--skip-deps]
#   --skip-deps  do not run scripts/install_deps.sh (packages and the sysroot are already there)
# Builds and test runs use two jobs: the reference machine, like CI, has two cores.
# shellcheck disable=SC2317  # the phase functions are called through phase()
set -uo pipefail

REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO_ROOT" || exit 1
LOG_DIR=$REPO_ROOT/build/test-logs
mkdir -p "$LOG_DIR"

skip_deps=0
for arg in "$@"; do
  case $arg in
    --skip-deps) skip_deps=1 ;;
    *) echo "usage: scripts/test.sh [--skip-deps]" >&2; exit 2 ;;
  esac
done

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

total_start=$SECONDS
deps_ok=1
if [[ $skip_deps -eq 1 ]]; then
  skipped "install dependencies" "--skip-deps"
else
  phase "install dependencies" scripts/install_deps.sh || deps_ok=0
fi

if [[ $deps_ok -eq 1 ]]; then
  # Native first: it finds most problems, and fastest.
  build_and_test x86-release
  build_and_test aarch64-release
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
