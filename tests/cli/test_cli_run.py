"""`diffvla run` on a model file with both branches and the sample scene: the three VLA rates,
the result JSON, and the errors for bad options.

Usage: test_cli_run.py DIFFVLA MODEL SCENE_DIR WORK_DIR
"""
import json
import os
import subprocess
import sys

DIFFVLA, MODEL, SCENE, WORK = sys.argv[1:5]
os.makedirs(WORK, exist_ok=True)
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def run(*args, expect=0):
    cmd = [DIFFVLA, "run", "--model", MODEL, "--scene", SCENE, "--threads", "2", *args]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != expect:
        print(" ".join(cmd), "\n", p.stdout, p.stderr)
    check(p.returncode == expect, f"{' '.join(args)}: exit {p.returncode}, expected {expect}")
    return p


def run_json(name, *args):
    out = os.path.join(WORK, name + ".json")
    if os.path.exists(out):
        os.remove(out)
    p = run("--json", out, *args)
    check(os.path.exists(out), f"{name}: no JSON written")
    return p, (json.load(open(out)) if os.path.exists(out) else {})


p_every, every = run_json("every", "--repeat", "2")
p_off, off = run_json("off", "--vla", "off", "--repeat", "2")
p_async, asy = run_json("async", "--vla", "async", "--repeat", "6", "--cycle-ms", "30",
                        "--vla-every", "2")

# Every cycle: the VLA trajectory is scored and the arbiter decides between the two scores.
arb, vla = every.get("arbiter", {}), every.get("vla", {})
check(vla.get("rate") == "every_cycle", "every: rate")
check(vla.get("scored") is True and vla.get("available") is True, "every: VLA scored and offered")
check(len(vla.get("trajectory", [])) == 8, "every: 8 VLA poses")
check(vla.get("command") in ("left", "straight", "right", "unknown"), "every: command")
check(isinstance(arb.get("vla_score"), float) and isinstance(arb.get("e2e_score"), float),
      "every: both scores reported")
if isinstance(arb.get("vla_score"), float) and isinstance(arb.get("e2e_score"), float):
    want = "vla" if arb["vla_score"] > arb["e2e_score"] else "e2e"
    check(arb.get("source") == want, f"every: source {arb.get('source')} for scores "
          f"{arb['vla_score']} vs {arb['e2e_score']}")
    if want == "vla":
        check(every["choice"]["trajectory"] == vla["trajectory"], "every: VLA trajectory returned")
check("VLA trajectory:" in p_every.stdout and "arbiter" in p_every.stdout, "every: text output")

# Off: the E2E branch alone, whose choice scores exactly what the combined plan's E2E side scored.
check(off.get("vla", {}).get("rate") == "off" and off["vla"].get("scored") is False, "off: no VLA")
check(off.get("arbiter", {}).get("source") == "e2e", "off: E2E choice")
check(off.get("arbiter", {}).get("e2e_score") == arb.get("e2e_score"),
      "off: the E2E score equals the combined plan's s^E2E")

# Asynchronous: a static scene, so no ego motion, and the VLA result of a finished pass scores
# bit for bit what the every-cycle plan scored.
av = asy.get("vla", {})
check(av.get("rate") == "asynchronous", "async: rate")
check(av.get("available") is True and av.get("result", {}).get("pass", -1) >= 0,
      "async: a VLA result was used by the last cycle")
check(av.get("result", {}).get("age_ms", -1) > 0, "async: the result's age is reported")
check(av.get("result", {}).get("ego_motion") == {"dx_m": 0.0, "dy_m": 0.0, "dyaw_rad": 0.0},
      "async: no ego motion on a single frame")
check(av.get("rank_score") == vla.get("rank_score"), "async: same s^VLA as every cycle")
check(av.get("trajectory") == vla.get("trajectory"), "async: same VLA trajectory as every cycle")
check(av.get("command") == vla.get("command"), "async: command of the pass")
check("none yet" in p_async.stdout, "async: the first cycle has no VLA result yet")

# Bad options: usage errors (exit 2) naming the option.
for args, needle in [(["--vla", "sometimes"], "--vla must be"),
                     (["--vla-every", "3"], "need --vla async"),
                     (["--vla", "async", "--staleness", "-1"], "--staleness"),
                     (["--vla", "async", "--vla-threads", "0"], "--vla-threads")]:
    p = run(*args, expect=2)
    check(needle in p.stderr, f"{args}: message mentions {needle!r}: {p.stderr.strip()[:200]}")

if failures:
    print(f"{len(failures)} check(s) failed")
    sys.exit(1)
print("all checks passed")
