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

# Latency: one distribution per stage over the timed cycles, the first cycle on its own, and
# every cycle's times in the --samples file; provenance names the build, the CPU and the model.
samples_csv = os.path.join(WORK, "samples.csv")
p_lat, lat = run_json("latency", "--vla", "off", "--repeat", "7", "--samples", samples_csv)
lm = lat.get("latency_ms", {})
cyc = lm.get("cycle", {})
keys = ["samples", "min", "median", "p90", "p99", "p99_9", "max"]
check(sorted(cyc) == sorted(keys), f"latency: cycle keys {sorted(cyc)}")
check(cyc.get("samples") == 7, f"latency: 7 samples, got {cyc.get('samples')}")
if all(isinstance(cyc.get(k), float) for k in keys[1:]):
    order = [cyc[k] for k in keys[1:]]
    check(order == sorted(order) and order[0] > 0, f"latency: min <= ... <= max: {order}")
check(isinstance(lm.get("first_cycle"), float) and lm["first_cycle"] > 0, "latency: first cycle")
stages = lm.get("stages", {})
check({"backbone", "scorer", "filter"} <= set(stages), f"latency: stages {sorted(stages)}")
check(all(v.get("samples") == 7 for v in stages.values()), "latency: 7 samples per stage")
check("mean" not in json.dumps(lm), "latency: no mean beside the order statistics")
prov = lat.get("provenance", {})
for k in ["version", "revision", "compiler", "flags", "cpu", "cpu_features", "level", "profile",
          "threads", "affinity", "model_metadata_crc32"]:
    check(k in prov, f"provenance: {k}")
check(prov.get("threads") == 2 and "-ffp-contract=off" in prov.get("flags", ""),
      f"provenance: threads and flags {prov.get('threads')} {prov.get('flags')}")
check(len(prov.get("model_metadata_crc32", "")) == 8, "provenance: the model's CRC as 8 hex digits")
rows = open(samples_csv).read().splitlines() if os.path.exists(samples_csv) else []
check(len(rows) == 8 and rows[0].startswith("cycle,total_ms,"), f"samples: header + 7 rows: {rows[:2]}")
if len(rows) == 8:
    header = rows[0].split(",")
    check(len(header) == 2 + len(stages), f"samples: one column per stage {header}")
    totals = sorted(float(r.split(",")[1]) for r in rows[1:])
    check(totals[0] == cyc.get("min") or abs(totals[0] - cyc.get("min", 0)) < 1e-5,
          f"samples: the smallest total {totals[0]} is the cycle minimum {cyc.get('min')}")
    check(abs(totals[3] - cyc.get("median", 0)) < 1e-5, "samples: the 4th of 7 is the median")
check("p99.9" in p_lat.stdout and "first cycle after compile" in p_lat.stdout, "latency: text table")

# The worker-thread options change where and how the threads wait, never the bits of the plan.
p_pin, pinned = run_json("pinned", "--vla", "off", "--repeat", "2", "--cpus", "0", "--spin-us", "0")
check(pinned.get("chosen") == off.get("chosen") and pinned.get("topk") == off.get("topk"),
      "pinned: 2 threads on CPU 0 that sleep at once give the same plan")
check(pinned.get("provenance", {}).get("threads") == 2, "pinned: 2 threads reported")
p_res, resident = run_json("resident", "--vla", "off", "--repeat", "2", "--no-warm-up", "--no-prefault",
                           "--no-huge-pages", *(["--lock-memory"] if os.geteuid() == 0 else []))
check(resident.get("chosen") == off.get("chosen"), "residency options: the same plan")
p_omp, omp = run_json("openmp", "--vla", "off", "--repeat", "2", "--engine", "openmp")
check(omp.get("chosen") == off.get("chosen") and omp.get("topk") == off.get("topk"),
      "--engine openmp: the same plan as the worker pool")
p = run("--repeat", "1", "--cpus", "1023", expect=1)
check("CPU 1023 is not one this process may run on" in p.stderr, f"--cpus 1023: {p.stderr.strip()[:200]}")

# Deadlines: a 1 us deadline is passed in the first stage. Reported, the cycle still plans; with
# --stop-at-deadline the cycle fails with its status and no plan (exit 3).
p_dl, late = run_json("late", "--vla", "off", "--repeat", "3", "--deadline-ms", "0.001")
dl = late.get("deadline", {})
check(dl.get("overrun") is True and dl.get("stage") and dl.get("over_ms", 0) > 0,
      f"deadline: overrun reported with stage and time: {dl}")
check(late.get("chosen") == off.get("chosen"), "deadline without stop: the same plan")
check(late.get("latency_ms", {}).get("deadline", {}).get("overruns") == 3, "deadline: 3 of 3 late")
check("deadline  passed in stage" in p_dl.stdout, "deadline: text line")
out_stop = os.path.join(WORK, "stopped.json")
p_st = run("--json", out_stop, "--vla", "off", "--repeat", "1", "--deadline-ms", "0.001",
           "--stop-at-deadline", expect=3)
st = json.load(open(out_stop)) if os.path.exists(out_stop) else {}
check(st.get("status", {}).get("code") == "deadline_exceeded" and st.get("chosen") is None,
      f"stop at deadline: failed status, no plan: {st.get('status')}")
check("deadline" in st.get("status", {}).get("reason", ""), "stop at deadline: the reason says so")

# The picture: a PNG where the build has OpenCV (--version says), else a one-line refusal before
# any work.
pictures = "pictures  yes" in subprocess.run([DIFFVLA, "--version"], capture_output=True,
                                              text=True).stdout
viz = os.path.join(WORK, "viz.png")
if os.path.exists(viz):
    os.remove(viz)
if pictures:
    run("--vla", "off", "--repeat", "1", "--viz", viz)
    check(os.path.exists(viz) and open(viz, "rb").read(8) == b"\x89PNG\r\n\x1a\n", "--viz writes a PNG")
else:
    print("skip: --viz writes no picture in a build without OpenCV; checking the refusal instead")
    p = run("--vla", "off", "--repeat", "1", "--viz", viz, expect=1)
    check(p.stderr.strip() == "diffvla: error: this build has no OpenCV: pictures are not available"
          and "plan " not in p.stdout and not os.path.exists(viz), f"--viz refused: {p.stderr[:200]}")

# Bad options: usage errors (exit 2) naming the option.
for args, needle in [(["--vla", "sometimes"], "--vla must be"),
                     (["--vla-every", "3"], "need --vla async"),
                     (["--vla", "async", "--staleness", "-1"], "--staleness"),
                     (["--vla", "async", "--vla-threads", "0"], "--vla-threads"),
                     (["--cpus", "1,1"], "listed twice"), (["--cpus", "0-x"], "--cpus"),
                     (["--spin-us", "-1"], "--spin-us"), (["--priority", "0"], "--priority"),
                     (["--stop-at-deadline"], "needs --deadline-ms"),
                     (["--deadline-ms", "0"], "--deadline-ms"),
                     (["--engine", "tbb"], "--engine"),
                     (["--engine", "openmp", "--cpus", "0"], "--engine openmp")]:
    p = run(*args, expect=2)
    check(needle in p.stderr, f"{args}: message mentions {needle!r}: {p.stderr.strip()[:200]}")

if failures:
    print(f"{len(failures)} check(s) failed")
    sys.exit(1)
print("all checks passed")
