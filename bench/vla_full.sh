#!/usr/bin/env bash
# The full-size VLA branch: exports the full DiffVLA++ model (E2E + VLA, seeded weights, seed 1)
# with 4-bit and with 8-bit LLM weights into build/bench-vla-full (about 5.4 and 8.7 GB; generated,
# never committed), renders the full-size sample scene, and runs bench_vla on each file: per-stage
# milliseconds (CLIP per view, adapter + projector, LLM layer 0 and the whole prefill, waypoint
# head, scoring, arbiter) at 2 and 1 threads, prefill tokens/s, the share of the int8 peak measured
# in the same run, arena / mapped weights / peak RSS. Then prints a summary of both files.
#
# Usage: bench/vla_full.sh [build dir, default build/x86-release] [options]
#   --weights "q4_0 q8_0"   which LLM quantisations (default both, in that order)
#   --threads 2,1           thread counts (DVR_BENCH_VLA_THREADS)
#   --branches all|vla      the every-cycle plan (default) or the VLA trajectory alone
#   --vision-weights q8_0   also store the CLIP encoder linears 8-bit (files model_<w>_q8vision.dvr)
#   --clean                 delete each model file after its benchmark run
# Exporting one file takes about 3-5 minutes and one benchmark process (a warm-up cycle plus one
# cycle per thread count) about 3-5 minutes on a 2-core Zen 5. A model file is deleted before the
# next export when the disk would otherwise be left with less than 4 GB.
set -euo pipefail
REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=$REPO_ROOT/build/x86-release
if [[ $# -gt 0 && $1 != --* ]]; then
  BUILD=$1
  shift
fi
WEIGHTS="q4_0 q8_0"
THREADS=2,1
BRANCHES=all
VISION=f32
CLEAN=0
while [[ $# -gt 0 ]]; do
  case $1 in
    --weights) WEIGHTS=$2; shift 2 ;;
    --threads) THREADS=$2; shift 2 ;;
    --branches) BRANCHES=$2; shift 2 ;;
    --vision-weights) VISION=$2; shift 2 ;;
    --clean) CLEAN=1; shift ;;
    *) echo "vla_full.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
OUT=$REPO_ROOT/build/bench-vla-full
mkdir -p "$OUT"
export PYTHONPATH=$REPO_ROOT/weights/python
BENCH=$BUILD/bench/bench_vla
if [[ ! -x $BENCH ]]; then
  echo "vla_full.sh: $BENCH not found: cmake --build $BUILD --target bench_vla" >&2
  exit 1
fi

free_gb() { df -Pk "$OUT" | awk 'NR == 2 { printf "%d", $4 / 1048576 }'; }
# Approximate file sizes (weights/VLA.md): E2E + VLA full.
need_gb() { case $1 in q4_0) echo 6 ;; q8_0) echo 9 ;; *) echo 9 ;; esac; }  # f32 CLIP

echo "==== disk: $(free_gb) GB free under $OUT"
if [[ ! -f $OUT/scene/ego.json ]]; then
  echo "==== rendering the full-size sample scene"
  /usr/bin/python3 -m dvr_model scene --config full --out "$OUT/scene"
fi

RESULTS=()
for w in $WEIGHTS; do
  MODEL=$OUT/model_$w.dvr
  [[ $VISION == f32 ]] || MODEL=$OUT/model_${w}_${VISION}vision.dvr
  if [[ ! -f $MODEL ]]; then
    need=$(($(need_gb "$w") + 4))
    if [[ $(free_gb) -lt $need ]]; then
      for other in "$OUT"/model_*.dvr; do
        [[ -f $other ]] || continue
        echo "==== disk: $(free_gb) GB free, $need needed: deleting $other"
        rm -f "$other"
      done
    fi
    if [[ $(free_gb) -lt $need ]]; then
      echo "vla_full.sh: $(free_gb) GB free, exporting the $w model needs about $need" >&2
      exit 1
    fi
    echo "==== exporting the full-size E2E + VLA model, LLM weights $w (several minutes)"
    start=$SECONDS
    /usr/bin/python3 -m dvr_model export --config full --branches e2e,vla --seed 1 \
      --llm-weights "$w" --vision-weights "$VISION" --quiet --out "$MODEL"
    echo "exported $MODEL ($(stat -c %s "$MODEL") bytes) in $((SECONDS - start)) s"
  fi
  TAG=$(basename "$MODEL" .dvr)
  TAG=${TAG#model_}
  echo "==== runtime (bench_vla), $TAG, threads $THREADS, branches $BRANCHES"
  DVR_BENCH_VLA_MODEL=$MODEL DVR_BENCH_VLA_SCENE=$OUT/scene DVR_BENCH_VLA_THREADS=$THREADS \
    DVR_BENCH_VLA_BRANCHES=$BRANCHES \
    "$BENCH" --benchmark_counters_tabular=true \
    --benchmark_out="$OUT/bench_vla_$TAG.json" --benchmark_out_format=json \
    | tee "$OUT/bench_vla_$TAG.txt"
  RESULTS+=("$OUT/bench_vla_$TAG.json")
  if [[ $CLEAN == 1 ]]; then
    echo "==== deleting $MODEL"
    rm -f "$MODEL"
  fi
done

echo "==== summary"
/usr/bin/python3 - "${RESULTS[@]}" <<'PY' | tee "$OUT/summary.txt"
import json, sys

MiB = 1 << 20
rows = [
    ("cycle_ms", "cycle (ms)", "{:.0f}"),
    ("vla_preprocess_ms", "VLA preprocess, all views (ms)", "{:.1f}"),
    ("vla_vision_ms", "CLIP tower, all views (ms)", "{:.0f}"),
    ("clip_per_view_ms", "CLIP per view (ms)", "{:.0f}"),
    ("pct_fp32_peak_clip", "CLIP % of fp32 peak", "{:.1f}"),
    ("vla_adapter_ms", "adapter + projector (ms)", "{:.0f}"),
    ("seq_len", "prefill tokens", "{:.0f}"),
    ("llm_layer0_ms", "LLM layer 0 at seq_len tokens (ms)", "{:.0f}"),
    ("llm_layer0_tok/s", "LLM layer 0 tokens/s", "{:.0f}"),
    ("llm_layer_mean_ms", "LLM layer mean, layers 0..N-2 (ms)", "{:.0f}"),
    ("llm_layer_last_ms", "LLM last layer, query rows (ms)", "{:.0f}"),
    ("prefill_ms", "LLM prefill, all layers (ms)", "{:.0f}"),
    ("prefill_tok/s", "prefill tokens/s", "{:.1f}"),
    ("llm_int8_GOP", "prefill int8 GOP (plan)", "{:.0f}"),
    ("prefill_int8_GOP/s", "prefill int8 GOP/s", "{:.0f}"),
    ("int8_peak_GOP/s", "measured int8 peak GOP/s", "{:.0f}"),
    ("pct_int8_peak_prefill", "prefill % of int8 peak", "{:.1f}"),
    ("pct_int8_peak_layer0", "layer 0 % of int8 peak", "{:.1f}"),
    ("pct_int8_peak_qgemm", "qlinear nodes alone % of int8 peak", "{:.1f}"),
    ("vla_waypoint_ms", "waypoint head (ms)", "{:.2f}"),
    ("vla_scoring_ms", "VLA scoring (ms)", "{:.2f}"),
    ("arbiter_ms", "arbiter (ms)", "{:.3f}"),
    ("e2e_stages_ms", "E2E stages besides preprocess (ms)", "{:.0f}"),
    ("preprocess_ms", "preprocess, both branches (ms)", "{:.0f}"),
    ("arena_B", "arena (MiB)", "mib"),
    ("arena_lower_bound_B", "arena lower bound (MiB)", "mib"),
    ("kv_all_layers_B", "K/V tensors, all layers summed (MiB)", "mib"),
    ("constants_B", "compile-time constants (MiB)", "mib"),
    ("weights_mapped_B", "weights mapped (MiB)", "mib"),
    ("budget_B", "budget (MiB, 0 = none)", "mib"),
    ("peak_rss_B", "peak RSS of the process (MiB)", "mib"),
]
runs = []
for path in sys.argv[1:]:
    for b in json.load(open(path))["benchmarks"]:
        if b.get("error_occurred"):
            print(f"{b['name']}: ERROR {b.get('error_message')}")
            continue
        runs.append(b)
if not runs:
    sys.exit(0)
names = [r["name"].replace("BM_vla_model/", "").replace("/iterations:1/real_time", "") for r in runs]
w = max(len(n) for n in names)
print(f"{'':38s}" + "".join(f"{n:>{w + 2}s}" for n in names))
for key, title, fmt in rows:
    cells = []
    for r in runs:
        v = r.get(key)
        if v is None:
            cells.append("-")
        elif fmt == "mib":
            cells.append(f"{v / MiB:.1f}")
        else:
            cells.append(fmt.format(v))
    print(f"{title:38s}" + "".join(f"{c:>{w + 2}s}" for c in cells))
for n, r in zip(names, runs):
    print(f"{n}: {r.get('label', '')}")
PY
