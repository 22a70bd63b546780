#!/usr/bin/env bash
# Regenerates the seed corpus of the fuzz targets (tests/fuzz/corpus/<target>), e.g. after a change
# of the model format: model files and images with dvr_fuzz_make_seeds of the x86-asan build, the
# JSON seeds from the golden scene, the command lines below. scripts/test.sh also adds freshly
# generated model seeds to its scratch copy of the corpus, so stale committed seeds cost coverage,
# never a failure.
#
# Usage: tests/fuzz/make_seeds.sh [BUILD_DIR] [CORPUS_DIR]
#   BUILD_DIR   default build/x86-asan (dvr_fuzz_make_seeds is built first)
#   CORPUS_DIR  default tests/fuzz/corpus
set -euo pipefail
REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
build=${1:-$REPO_ROOT/build/x86-asan}
corpus=${2:-$REPO_ROOT/tests/fuzz/corpus}
scene=$REPO_ROOT/tests/golden/e2e_tiny/scene
cmake --build "$build" --target dvr_fuzz_make_seeds
gen=$build/tests/fuzz/dvr_fuzz_make_seeds

rm -rf "$corpus/fuzz_model_file" "$corpus/fuzz_scene" "$corpus/fuzz_cli"
mkdir -p "$corpus/fuzz_model_file" "$corpus/fuzz_scene" "$corpus/fuzz_cli"
"$gen" models "$corpus/fuzz_model_file"

# fuzz_scene: the first byte picks the reader (see fuzz_scene.cpp).
"$gen" images "$corpus/fuzz_scene"
{ printf '\x00'; cat "$scene/calibration.json"; } > "$corpus/fuzz_scene/json-calibration"
{ printf '\x00'; printf '[1, -2.5e3, "a\\u00e9\\n", true, false, null, {"k": [0.5]}]'; } > "$corpus/fuzz_scene/json-values"
{ printf '\x01'; cat "$scene/calibration.json"; } > "$corpus/fuzz_scene/calibration"
{ printf '\x02'; cat "$scene/ego.json"; } > "$corpus/fuzz_scene/ego"

# fuzz_cli: argv split at NUL bytes.
cli() { local name=$1; shift; printf '%s\0' "$@" | head -c -1 > "$corpus/fuzz_cli/$name"; }
cli inspect inspect model.dvr --no-verify
cli plan plan model.dvr --budget 64M --threads 2 --profile exact --level avx2 --json --profiling
cli run run --model model.dvr --scene scene --scene-mask --repeat 3 --json out.json --viz out.png
cli run-vla run --model=model.dvr --vla async --vla-every 4 --vla-threads 1 --staleness 2000 --cycle-ms 100
cli gen gen --config mlp-tiny --out m.dvr --seed 7
cli gen-list gen --list
cli cpu cpu
ls -l "$corpus"/*
