"""The output contract and the input checks seen from `diffvla run` (weights/E2E.md "Output
contract", docs/SCENE_FORMAT.md): a cycle that cannot give a finite, validated plan exits 3 with a
status and a reason and never prints or writes a trajectory; bad command lines are refused before
any work.

Usage: test_cli_fail_closed.py DIFFVLA MODEL SCENE_DIR WORK_DIR   (MODEL: both branches, tiny)
"""
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np

from dvr_model.gguf import Kind, ModelFile, ModelWriter

DIFFVLA, MODEL, SCENE, WORK = sys.argv[1:5]
os.makedirs(WORK, exist_ok=True)
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def diffvla(*args, expect):
    p = subprocess.run([DIFFVLA, *args], capture_output=True, text=True, timeout=600)
    if expect is not None and p.returncode != expect:
        print(" ".join(args), "\n", p.stdout, p.stderr)
        check(False, f"{' '.join(args)}: exit {p.returncode}, expected {expect}")
    return p


# Writes a copy of `src` whose tensor `name` is edited by `edit(numpy array) -> array` and whose
# metadata values in `meta` replace the stored ones: everything else as it is, every checksum that
# of the new bytes (so only the runtime's own checks can refuse it).
def copy_model(src, dst, name=None, edit=None, meta=None):
    m = ModelFile(src)
    w = ModelWriter()
    setters = {Kind.U32: w.set_u32, Kind.I64: w.set_i64, Kind.F32: w.set_f32,
               Kind.F64: w.set_f64, Kind.BOOL: w.set_bool, Kind.STRING: w.set_string,
               (Kind.ARRAY, Kind.I64): w.set_i64_array, (Kind.ARRAY, Kind.F32): w.set_f32_array,
               (Kind.ARRAY, Kind.STRING): w.set_string_array}
    for key, value in m.metadata.items():
        if key.startswith("dvr.") or key in ("general.architecture", "general.alignment"):
            continue
        setters[m.kinds[key]](key, (meta or {}).get(key, value))
    for t in m.tensors:
        data = np.frombuffer(m.tensor_bytes(t), dtype=np.uint8).copy()
        if t.name == name:
            data = np.ascontiguousarray(edit(data.view(np.float32).copy())).view(np.uint8)
        w.add_tensor(t.name, data, layout=t.layout, shape=t.shape, dtype=t.dtype, nbytes=t.nbytes)
    w.write(dst)


def scene_copy(name, edit_calibration=None, edit_ego=None):
    d = os.path.join(WORK, name)
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(SCENE, d)
    for file, edit in (("calibration.json", edit_calibration), ("ego.json", edit_ego)):
        if edit:
            path = os.path.join(d, file)
            doc = json.load(open(path))
            edit(doc)
            json.dump(doc, open(path, "w"))
    return d


def run_json(name, model, scene, *args, expect):
    out = os.path.join(WORK, name + ".json")
    if os.path.exists(out):
        os.remove(out)
    p = diffvla("run", "--model", model, "--scene", scene, "--repeat", "1", "--json", out, *args,
                expect=expect)
    return p, (json.load(open(out)) if os.path.exists(out) else {})


def expect_failed_cycle(name, p, doc, code):
    check(f"FAILED ({code})" in p.stdout, f"{name}: prints the failed status {code}")
    check("trajectory (x m" not in p.stdout, f"{name}: prints no trajectory")
    check(doc.get("status", {}).get("code") == code and doc["status"].get("ok") is False,
          f"{name}: JSON status {doc.get('status')}")
    check(doc.get("chosen", "missing") is None, f"{name}: JSON has no chosen plan")
    check(bool(doc.get("status", {}).get("reason")), f"{name}: JSON gives a reason")


# The reference run: status ok, a plan.
p, doc = run_json("ok", MODEL, SCENE, expect=0)
check(doc.get("status", {}).get("code") == "ok", "ok: status ok")
check(len(doc.get("chosen", {}).get("trajectory", [])) == 8, "ok: 8 poses")
filt = doc.get("filter", {})
check(filt.get("valid") == filt.get("candidates") and filt.get("informative", 0) > 0,
      f"ok: every candidate valid, some judged by the filter: {filt}")

# 1. Weights holding inf (every checksum right) make every candidate non-finite. Verified, the
# file is refused at open, naming the tensor; unverified, the cycle fails closed.
bad = os.path.join(WORK, "inf_offset_bias.dvr")


def two_infs(a):
    a[0] = np.inf
    a[1] = -np.inf
    return a


copy_model(MODEL, bad, "e2e.plan.offset.fc1.bias", two_infs)
p = diffvla("run", "--model", bad, "--scene", SCENE, "--repeat", "1", expect=1)
check("e2e.plan.offset.fc1.bias" in p.stderr and "finite" in p.stderr,
      f"inf weights: refused at open naming the tensor: {p.stderr.strip()[:300]}")
p = diffvla("inspect", bad, expect=1)
check("e2e.plan.offset.fc1.bias" in p.stdout and "not finite" in p.stdout,
      f"inspect lists the non-finite tensor: {p.stdout[-300:]}")
p = diffvla("inspect", MODEL, expect=0)
check("metadata  checksum ok" in p.stdout and "model format version 2" in p.stdout,
      "inspect reports the metadata checksum and the format version")
p, doc = run_json("inf_weights", bad, SCENE, "--no-verify", expect=3)
expect_failed_cycle("inf weights, --no-verify", p, doc, "no_valid_candidate")
p, doc = run_json("inf_weights_off", bad, SCENE, "--no-verify", "--vla", "off", expect=3)
expect_failed_cycle("inf weights, --no-verify, E2E alone", p, doc, "no_valid_candidate")

# A small mutation campaign: seeded non-finite or huge values in random f32 weight tensors (read
# unverified, so the plan computes with them). Every run either returns a plan whose trajectory,
# score and top-k are all finite, or fails the cycle with no plan; never anything else.
rng = np.random.default_rng(7)
src = ModelFile(MODEL)
f32 = [t.name for t in src.tensors if t.dtype == 0 and t.nbytes >= 4]
e2e_f32 = [n for n in f32 if n.startswith("e2e.")]
outcomes = {}
for trial in range(16):
    pool = e2e_f32 if trial % 2 == 0 else f32
    name = pool[int(rng.integers(len(pool)))]
    value = [np.inf, -np.inf, np.nan, 3e38][trial % 4]
    count = int(rng.integers(1, 4))

    def poison(a, value=value, count=count):
        a[rng.integers(0, a.size, size=count)] = value
        return a

    mutated = os.path.join(WORK, "mutated.dvr")
    copy_model(MODEL, mutated, name, poison)
    p, doc = run_json("mutated", mutated, SCENE, "--no-verify", expect=None)
    outcomes[p.returncode] = outcomes.get(p.returncode, 0) + 1
    what = f"mutation {trial} ({count} x {value} in {name})"
    check(p.returncode in (0, 3), f"{what}: exit {p.returncode}: {p.stderr.strip()[:200]}")
    if p.returncode == 0:
        chosen = doc.get("chosen") or {}
        vals = [v for q in chosen.get("trajectory", []) for v in q] + [chosen.get("score")]
        for c in doc.get("topk", []):
            vals += [c.get("rank_score")] + list(c.get("sub_scores", {}).values())
            vals += [v for q in c.get("trajectory", []) for v in q]
        # The writer prints a non-finite value as null; 1.0 reads back as the int 1.
        check(len(chosen.get("trajectory", [])) == 8 and
              all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals),
              f"{what}: a plan with a non-finite value")
    else:
        expect_failed_cycle(what, p, doc, doc.get("status", {}).get("code", "?"))
print("mutation outcomes (exit code: runs):", outcomes)

# Hyper-parameters that are not finite as f32 or implausible, in a file whose checksums are right.
k = "diffvla_pp.e2e."
for key, value in [(k + "bev.extent_m", float("inf")), (k + "bev.extent_m", 1e6),
                   (k + "scorer.weights", [float("nan")] * 8), (k + "encoder.pillar_z_m", [1e30]),
                   (k + "image_mean", [0.5, float("inf"), 0.5]), (k + "filter.ground_z_m", -100.0),
                   ("diffvla_pp.vla.llm.rope_theta", 0.5), ("diffvla_pp.vla.llm.rms_norm_eps", -1e-5)]:
    edited = os.path.join(WORK, "hyper.dvr")
    if isinstance(value, list) and len(value) == 8:
        value = value[:len(src.metadata[key])]
    copy_model(MODEL, edited, meta={key: value})
    p = diffvla("plan", edited, expect=1)
    check(key in p.stderr, f"{key} = {value}: refused naming the key: {p.stderr.strip()[:300]}")

# A front camera that sees no waypoint (looking straight up: every ground point is behind it)
# leaves the drivable-area filter nothing to judge: no plan from a filter that is effectively off.
def look_up(cal):
    for c in cal["cameras"]:
        if c["name"] == "CAM_F0":
            c["rotation_c2e"] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]


p, doc = run_json("filter_off", MODEL, scene_copy("scene_up", edit_calibration=look_up), expect=3)
expect_failed_cycle("front camera looking up", p, doc, "filter_inactive")
check(doc.get("filter", {}).get("informative") == 0, "front camera looking up: 0 judged")

# Non-finite ego status (1e39 is inf as float32) is refused.
def fast(ego):
    ego["history"][1]["velocity"][0] = 1e39


p = diffvla("run", "--model", MODEL, "--scene", scene_copy("scene_ego", edit_ego=fast),
            "--repeat", "1", expect=1)
check("velocity" in p.stderr and "history" in p.stderr,
      f"ego 1e39: refused naming the field: {p.stderr.strip()[:300]}")

# Command lines refused before any work (exit 2, no plan compiled), naming the option.
base = ["run", "--model", MODEL, "--scene", SCENE]
for args, needle in [(["--budget", "0"], "--budget"),
                     (["--budget", "0.5"], "--budget"),
                     (["--budget", "0x10"], "--budget"),
                     (["--threads", "2", "--threads", "1"], "given twice"),
                     (["--threads", "+2"], "--threads"),
                     (["--threads", "5000"], "--threads"),
                     (["--vla", "async", "--cycle-ms", "1e300"], "--cycle-ms"),
                     (["--vla", "async", "--staleness", "nan"], "--staleness"),
                     (["--vla", "async", "--threads", "2", "--vla-threads", "2"], "--vla-threads"),
                     (["--viz", os.path.join(WORK, "out.bmpx")], "--viz"),
                     (["--repeat", "0"], "--repeat")]:
    p = diffvla(*base, *args, expect=2)
    check(needle in p.stderr, f"{args}: message mentions {needle!r}: {p.stderr.strip()[:200]}")
    check("plan " not in p.stdout, f"{args}: refused before compiling")
# Output paths are checked before the run.
p = diffvla(*base, "--json", os.path.join(WORK, "no", "such", "dir", "r.json"), expect=1)
check("does not exist" in p.stderr and "plan " not in p.stdout,
      f"--json into a missing folder: refused up front: {p.stderr.strip()[:200]}")
p = diffvla(*base, "--json", WORK, expect=1)
check("directory" in p.stderr, f"--json naming a folder: {p.stderr.strip()[:200]}")
# More threads than cores: a warning.
p = diffvla(*base, "--repeat", "1", "--threads", str(os.cpu_count() * 4), expect=0)
check("warning" in p.stderr and "cores" in p.stderr, f"oversubscription warned: {p.stderr[:200]}")
# Help per command and the version.
check("usage" in diffvla("run", "--help", expect=0).stdout, "run --help prints the usage")
check(diffvla("--version", expect=0).stdout.startswith("diffvla "), "--version")

if failures:
    print(f"{len(failures)} check(s) failed")
    sys.exit(1)
print("all checks passed")
