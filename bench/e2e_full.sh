#!/usr/bin/env bash
# The full-size E2E cycle: exports the full model (seeded weights, ~350 MB, into build/, never
# committed) and renders its sample scene, runs the runtime's benchmark on them (per stage, 1 and
# 2 threads, both profiles, arena against its lower bound), then times the PyTorch reference on
# the same model and scene right after, and prints the runtime / reference ratio.
#
# Usage: bench/e2e_full.sh [build dir, default build/x86-release] [--skip-reference]
set -euo pipefail
REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${1:-$REPO_ROOT/build/x86-release}
OUT=$REPO_ROOT/build/bench-e2e-full
mkdir -p "$OUT"
export PYTHONPATH=$REPO_ROOT/weights/python

if [[ ! -f $OUT/model.dvr ]]; then
  echo "==== exporting the full-size E2E model"
  /usr/bin/python3 -m dvr_model export-e2e --config full --seed 1 --out "$OUT/model.dvr"
fi
if [[ ! -f $OUT/scene/ego.json ]]; then
  echo "==== rendering the full-size sample scene"
  /usr/bin/python3 -m dvr_model scene --config full --out "$OUT/scene"
fi

echo "==== runtime (bench_e2e)"
DVR_BENCH_E2E_MODEL=$OUT/model.dvr DVR_BENCH_E2E_SCENE=$OUT/scene \
  "$BUILD/bench/bench_e2e" --benchmark_filter='BM_e2e_model' --benchmark_counters_tabular=true \
  --benchmark_out="$OUT/bench_e2e.json" --benchmark_out_format=json | tee "$OUT/bench_e2e.txt"

if [[ ${2:-} == --skip-reference ]]; then exit 0; fi
echo "==== PyTorch reference, same model and scene, 2 threads"
/usr/bin/python3 -m dvr_model bench-reference --config full --seed 1 --scene "$OUT/scene" \
  --threads 2 --repeat 3 | tee "$OUT/reference.txt"

/usr/bin/python3 - "$OUT/bench_e2e.json" "$OUT/reference.txt" <<'PY'
import json, sys
runs = json.load(open(sys.argv[1]))["benchmarks"]
ref = [float(l.split()[1]) for l in open(sys.argv[2]) if l.startswith("reference_median_seconds")][0]
for b in runs:
    if b["name"].startswith("BM_e2e_model/exact/2"):
        ms = b["cycle_ms"]
        print(f"runtime exact, 2 threads: {ms:.1f} ms per cycle; reference: {ref * 1e3:.1f} ms; "
              f"reference / runtime = {ref * 1e3 / ms:.2f}x")
PY
