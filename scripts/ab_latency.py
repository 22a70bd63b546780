#!/usr/bin/python3
"""Wall-time A/B of two diffvla builds on one machine: per-stage ratios B/A with 95 % intervals.

  scripts/ab_latency.py A B --model FILE --scene DIR [--rounds 8] [--repeat 30] [--out DIR]
                        [--bootstrap 2000] [--seed 1] [--json OUT] [-- extra `diffvla run` options]

A and B are diffvla binaries or build folders (their runtime/diffvla is used). Each round runs
`diffvla run --model FILE --scene DIR --repeat N --samples CSV` once with each binary, the order
alternating (A B, B A, A B, ...), so that a slow drift of the machine (another job, the clock, the
temperature) falls on both alike. Each run also has its own warm-up cycle (diffvla run's).

For the cycle and each stage the point estimate is median(B) / median(A) over all timed cycles of
all rounds. The 95 % interval is a two-level bootstrap: draw the rounds with replacement, then,
inside each drawn round, the cycles of its A run and of its B run with replacement, and take the
ratio of the pooled medians; the 2.5th and 97.5th percentiles of those ratios bound the interval.
Drawing rounds keeps the variation between runs (different processes, different moments of a
shared machine) in the interval, which resampling cycles alone would hide. An interval that lies
wholly above 1 means B is slower; one that contains 1 means no difference was resolved.
"""
import argparse
import csv
import json
import os
import random
import subprocess
import sys


def binary(path):
    if os.path.isdir(path):
        for cand in (os.path.join(path, "runtime", "diffvla"), os.path.join(path, "diffvla")):
            if os.path.isfile(cand):
                return os.path.abspath(cand)
        sys.exit(f"ab_latency: no runtime/diffvla in {path}")
    if not os.path.isfile(path):
        sys.exit(f"ab_latency: {path}: no such binary")
    return os.path.abspath(path)


def read_samples(path):
    """{column: [values]} of a --samples CSV: total and every <stage>_ms column."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"ab_latency: {path} has no samples")
    cols = {}
    for name in rows[0]:
        if name == "cycle":
            continue
        key = "cycle" if name == "total_ms" else (name[:-3] if name.endswith("_ms") else name)
        cols[key] = [float(r[name]) for r in rows]
    return cols


def median(v):
    s = sorted(v)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def ratio(a, b):
    ma = median(a)
    return median(b) / ma if ma > 0 else float("nan")


def percentile(sorted_v, q):
    """Linear interpolation between order statistics, q in [0, 1]."""
    pos = q * (len(sorted_v) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(sorted_v) - 1)
    return sorted_v[lo] + (sorted_v[hi] - sorted_v[lo]) * (pos - lo)


def bootstrap(rounds_a, rounds_b, iterations, rng):
    """The 95 % interval of median(B)/median(A), rounds then cycles drawn with replacement."""
    k = len(rounds_a)
    stats = []
    for _ in range(iterations):
        pa, pb = [], []
        for _ in range(k):
            r = rng.randrange(k)
            ra, rb = rounds_a[r], rounds_b[r]
            pa.extend(ra[rng.randrange(len(ra))] for _ in ra)
            pb.extend(rb[rng.randrange(len(rb))] for _ in rb)
        x = ratio(pa, pb)
        if x == x:
            stats.append(x)
    stats.sort()
    if not stats:
        return float("nan"), float("nan")
    return percentile(stats, 0.025), percentile(stats, 0.975)


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="diffvla binary or build folder (the reference)")
    ap.add_argument("b", help="diffvla binary or build folder (the change)")
    ap.add_argument("--model", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=30, help="timed cycles per run")
    ap.add_argument("--out", default="build/ab-latency", help="folder for the sample files")
    ap.add_argument("--bootstrap", type=int, default=2000, help="bootstrap resamples")
    ap.add_argument("--seed", type=int, default=1, help="seed of the bootstrap")
    ap.add_argument("--json", default=None, help="also write the table as JSON")
    args = ap.parse_args(argv)
    if args.rounds < 2 or args.repeat < 1:
        sys.exit("ab_latency: needs --rounds >= 2 and --repeat >= 1")
    bins = {"A": binary(args.a), "B": binary(args.b)}
    os.makedirs(args.out, exist_ok=True)

    samples = {"A": [], "B": []}  # per round: {column: [ms]}
    for r in range(args.rounds):
        order = ("A", "B") if r % 2 == 0 else ("B", "A")
        for who in order:
            path = os.path.join(args.out, f"round{r}_{who}.csv")
            cmd = [bins[who], "run", "--model", args.model, "--scene", args.scene, "--repeat",
                   str(args.repeat), "--samples", path] + extra
            p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if p.returncode != 0:
                sys.exit(f"ab_latency: {' '.join(cmd)} exited with {p.returncode}:\n{p.stderr}")
            samples[who].append(read_samples(path))
        print(f"round {r + 1}/{args.rounds} ({' '.join(order)}): cycle median A "
              f"{median(samples['A'][-1]['cycle']):.3f} ms, B {median(samples['B'][-1]['cycle']):.3f} ms",
              flush=True)

    columns = [c for c in samples["A"][0] if all(c in s for s in samples["A"] + samples["B"])]
    rng = random.Random(args.seed)
    rows = []
    for c in columns:
        ra = [s[c] for s in samples["A"]]
        rb = [s[c] for s in samples["B"]]
        pa = [x for v in ra for x in v]
        pb = [x for v in rb for x in v]
        lo, hi = bootstrap(ra, rb, args.bootstrap, rng)
        rows.append({"stage": c, "median_a_ms": median(pa), "median_b_ms": median(pb), "ratio": ratio(pa, pb),
                     "ci95": [lo, hi]})

    print(f"\nB/A per stage: {args.rounds} rounds x {args.repeat} cycles each; 95 % interval from a "
          f"two-level bootstrap ({args.bootstrap} resamples of rounds, then cycles)")
    print(f"  A = {bins['A']}\n  B = {bins['B']}")
    print(f"  {'stage':<14} {'A median ms':>12} {'B median ms':>12} {'B/A':>7}  {'95 % interval':<17} verdict")
    for row in rows:
        lo, hi = row["ci95"]
        verdict = "B slower" if lo > 1 else ("B faster" if hi < 1 else "no difference resolved")
        if row["median_a_ms"] <= 0:
            verdict = "too short to time"
        print(f"  {row['stage']:<14} {row['median_a_ms']:12.4f} {row['median_b_ms']:12.4f} {row['ratio']:7.3f}  "
              f"[{lo:6.3f}, {hi:6.3f}]  {verdict}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"a": bins["A"], "b": bins["B"], "rounds": args.rounds, "repeat": args.repeat,
                       "stages": rows}, f, indent=2)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
