#!/usr/bin/env bash
# The main job on the embedded default: installs the host dependencies, builds the x86-64 release
# runtime, exports the tiny DiffVLA++ model (both branches, seeded weights) and renders the sample
# scene, then plans one cycle within a memory budget (E2E branch, VLA branch, the scoring of the
# VLA trajectory and the arbiter in one plan) and prints the chosen trajectory, the arbiter's
# decision with both scores, the sub-scores of the top candidates and the timings (also written to
# build/default/result.json and result.png).
#
# Usage: scripts/run_default.sh [--skip-deps] [extra `diffvla run` options, e.g. --threads 1]
set -euo pipefail
REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO_ROOT"

skip_deps=0
if [[ ${1:-} == --skip-deps ]]; then
  skip_deps=1
  shift
fi
if [[ $skip_deps -eq 0 ]]; then
  scripts/install_deps.sh --no-sysroot
fi

echo "==== build (x86-release)"
cmake --preset x86-release >/dev/null
cmake --build --preset x86-release --target diffvla

DIFFVLA=build/x86-release/runtime/diffvla
OUT=build/default
mkdir -p "$OUT"

echo "==== export the default model (tiny DiffVLA++: E2E + VLA, seeded weights) and render the sample scene"
export PYTHONPATH=$REPO_ROOT/weights/python
/usr/bin/python3 -m dvr_model export --config tiny --branches e2e,vla --seed 1 --llm-weights q4_0 \
  --out "$OUT/model.dvr"
/usr/bin/python3 -m dvr_model scene --config tiny --out "$OUT/scene"

echo "==== run"
"$DIFFVLA" run --model "$OUT/model.dvr" --scene "$OUT/scene" --budget 4M --threads 2 \
  --json "$OUT/result.json" --viz "$OUT/result.png" "$@"
