#!/usr/bin/python3
"""The latency-regression gate: instruction counts per stage against a stored baseline.

Runs count_stages (tests/perf/count_stages.cpp) under `valgrind --tool=callgrind` with collection
off at the start, sums the per-run dumps of each stage and compares every stage with the baseline
file. It fails when a stage grew or shrank by more than the threshold (a shrink too, so that the
baseline is refreshed on purpose; a change smaller than the baseline's min_change_instructions, a
fraction of a microsecond, is shown but never fails), when the stages differ, when the counts were
not made the way the baseline's were (valgrind, compiler, flags, C library, level, profile,
threads), and when valgrind or the callgrind header is missing.

  perf_gate.py --driver BIN --model FILE --scene DIR --baseline FILE [--work DIR]
               [--threshold PCT] [--min-change N] [--runs N] [--update]

--runs N counts N times and fails unless every run gives the same numbers. --update writes the
baseline from this run (printing the old and the new counts) instead of comparing.
"""
import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import time

# What the counts depend on: a baseline is only comparable with counts made the same way.
COMPARED = ("valgrind", "compiler", "flags", "libc", "level", "profile", "threads")
# Recorded for the reader; a difference is reported but is no failure by itself.
# The host CPU only matters through what valgrind's emulated CPU passes on to the C library's
# choice of memcpy and the like, which the fixed ISA level does not cover.
NOTED = ("config", "model_metadata_crc32", "model", "scene", "host_cpu")


def fail(msg):
    print("perf gate: FAIL: " + msg, flush=True)
    sys.exit(1)


def valgrind_version():
    exe = shutil.which("valgrind")
    if not exe:
        fail("valgrind is not installed (Debian package valgrind; scripts/install_deps.sh installs it): "
             "the instruction counts cannot be checked")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True).stdout.strip()
    return exe, out


def parse_dump(path):
    """The trigger and the total Ir of one callgrind dump file (None when not a stage dump)."""
    trigger, total = None, None
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("desc: Trigger: Client Request: "):
                trigger = line[len("desc: Trigger: Client Request: "):].strip()
            elif line.startswith("totals:") or (total is None and line.startswith("summary:")):
                total = int(line.split()[1])
    if trigger is None or not trigger.startswith("stage:"):
        return None, None
    if total is None:
        fail(f"{path}: a callgrind dump without a totals or summary line")
    return trigger, total


def count_once(args, work, valgrind):
    if os.path.isdir(work):
        for old in glob.glob(os.path.join(work, "callgrind.out*")):
            os.remove(old)
    os.makedirs(work, exist_ok=True)
    out_file = os.path.join(work, "callgrind.out")
    cmd = [valgrind, "--tool=callgrind", "--collect-atstart=no", "--dump-line=no", "--dump-instr=no",
           "--callgrind-out-file=" + out_file, args.driver, "--model", args.model, "--scene", args.scene,
           "--level", args.level, "--profile", args.profile]
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.monotonic() - t0
    if p.returncode != 0:
        sys.stdout.write(p.stderr[-4000:])
        fail(f"count_stages exited with {p.returncode} under callgrind: " + " ".join(cmd))
    try:
        info = json.loads(p.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        sys.stdout.write(p.stdout[-2000:] + p.stderr[-2000:])
        fail("count_stages printed no JSON summary")
    by_trigger = {}
    for path in glob.glob(out_file + "*"):
        trigger, total = parse_dump(path)
        if trigger is not None:
            if trigger in by_trigger:
                fail(f"two callgrind dumps for {trigger}")
            by_trigger[trigger] = total
    stages = {}
    for run in info["runs"]:
        if run["trigger"] not in by_trigger:
            fail(f"no callgrind dump for {run['trigger']} (found {len(by_trigger)} stage dumps in {work})")
        stages[run["stage"]] = stages.get(run["stage"], 0) + by_trigger[run["trigger"]]
    for stage, n in stages.items():
        if n <= 0:
            fail(f"stage {stage}: {n} instructions counted: callgrind did not collect")
    info["stages"] = stages
    return info, seconds


def table(old, new):
    names = list(new) + [s for s in old if s not in new]
    print(f"  {'stage':<14} {'baseline':>15} {'now':>15} {'change':>9}")
    for s in names:
        o, n = old.get(s), new.get(s)
        ch = f"{(n - o) / o * 100:+8.3f}%" if o and n is not None else "       -"
        print(f"  {s:<14} {o if o is not None else '-':>15} {n if n is not None else '-':>15} {ch:>9}")
    to, tn = sum(old.values()), sum(new.values())
    ch = f"{(tn - to) / to * 100:+8.3f}%" if to else "       -"
    print(f"  {'total':<14} {to:>15} {tn:>15} {ch:>9}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--driver", required=True, help="the count_stages binary")
    ap.add_argument("--model", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--baseline", required=True)
    ap.add_argument("--work", default=None, help="folder for callgrind's files (default: beside the model)")
    ap.add_argument("--level", default="avx2")
    ap.add_argument("--profile", default="exact")
    ap.add_argument("--threshold", type=float, default=None,
                    help="percent per stage, either direction (default: the baseline's, else 2)")
    ap.add_argument("--min-change", type=int, default=None,
                    help="instructions a stage may change by whatever the percentage (default: the baseline's, "
                         "else 1000)")
    ap.add_argument("--runs", type=int, default=1, help="count this many times; all must agree")
    ap.add_argument("--update", action="store_true", help="write the baseline from this run")
    args = ap.parse_args()

    valgrind, vg_version = valgrind_version()
    work = args.work or os.path.splitext(args.model)[0] + "_callgrind"
    runs = []
    for k in range(max(1, args.runs)):
        info, seconds = count_once(args, work, valgrind)
        print(f"perf gate: count {k + 1}: {sum(info['stages'].values())} instructions in "
              f"{len(info['stages'])} stages ({seconds:.1f} s under callgrind)", flush=True)
        runs.append(info)
    for k, r in enumerate(runs[1:], 2):
        if r["stages"] != runs[0]["stages"]:
            table(runs[0]["stages"], r["stages"])
            fail(f"count {k} differs from count 1: the counts are not deterministic")

    now = runs[0]
    measured = {"valgrind": vg_version, "compiler": now["compiler"], "flags": now["flags"], "libc": now["libc"],
                "level": now["level"], "profile": now["profile"], "threads": now["threads"],
                "config": now["config"], "model_metadata_crc32": now["model_metadata_crc32"],
                "host_cpu": now["host_cpu"],
                "model": os.path.basename(args.model), "scene": os.path.relpath(args.scene, os.path.dirname(
                    os.path.abspath(args.baseline)))}
    old = None
    if os.path.exists(args.baseline):
        with open(args.baseline, encoding="utf-8") as f:
            old = json.load(f)

    if args.update:
        threshold = args.threshold if args.threshold is not None else (old or {}).get("threshold_percent", 2.0)
        min_change = args.min_change if args.min_change is not None else (old or {}).get(
            "min_change_instructions", 1000)
        doc = {"what": "instructions per stage of one planning cycle (callgrind Ir), tests/perf/README.md",
               "measured_with": measured, "threshold_percent": threshold, "min_change_instructions": min_change,
               "stages": now["stages"]}
        with open(args.baseline, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
            f.write("\n")
        print(f"perf gate: wrote {args.baseline}")
        table(old["stages"] if old else {}, now["stages"])
        if old:
            for key in COMPARED + NOTED:
                if old["measured_with"].get(key) != measured[key]:
                    print(f"  {key}: {old['measured_with'].get(key)!r} -> {measured[key]!r}")
        return 0

    if old is None:
        fail(f"no baseline {args.baseline}: make it with --update (and commit it)")
    threshold = args.threshold if args.threshold is not None else old.get("threshold_percent", 2.0)
    min_change = args.min_change if args.min_change is not None else old.get("min_change_instructions", 1000)
    base = old["measured_with"]
    refresh = ("refresh the baseline with\n    /usr/bin/python3 " + " ".join(sys.argv) + " --update\n"
               "  and commit it saying why the counts moved")
    mismatch = [f"{k}: baseline {base.get(k)!r}, now {measured[k]!r}" for k in COMPARED if base.get(k) != measured[k]]
    if mismatch:
        fail("these counts were not made the way the baseline's were, so they are not comparable:\n  " +
             "\n  ".join(mismatch) + "\n" + refresh)
    notes = [f"{k}: baseline {base.get(k)!r}, now {measured[k]!r}" for k in NOTED if base.get(k) != measured[k]]

    print(f"perf gate: {os.path.basename(args.baseline)} ({now['config']}, level {now['level']}, "
          f"{now['compiler']}, threshold {threshold:g} % per stage and at least {min_change} instructions)")
    table(old["stages"], now["stages"])
    problems = []
    for s in sorted(set(old["stages"]) | set(now["stages"])):
        if s not in now["stages"]:
            problems.append(f"stage {s} is in the baseline but not in the plan")
        elif s not in old["stages"]:
            problems.append(f"stage {s} is in the plan but not in the baseline")
    for s, n in now["stages"].items():
        o = old["stages"].get(s)
        if not o:
            continue
        pct = (n - o) / o * 100
        if abs(n - o) < min_change:
            continue
        if pct > threshold:
            problems.append(f"stage {s} grew by {pct:+.2f} % ({o} -> {n} instructions; threshold {threshold:g} %)")
        elif pct < -threshold:
            problems.append(f"stage {s} shrank by {pct:+.2f} % ({o} -> {n} instructions; threshold {threshold:g} %)")
    for n in notes:
        print("  note: " + n)
    if problems:
        fail("the instruction counts moved:" + "\n  ".join([""] + problems) + "\n  for a change that is meant (an improvement too), " + refresh)
    print("perf gate: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
