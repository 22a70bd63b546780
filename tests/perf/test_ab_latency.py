#!/usr/bin/python3
"""scripts/ab_latency.py on one binary against itself, with few short runs: it runs, reports the
cycle and the stages of the model, with positive ratios and ordered intervals.

  test_ab_latency.py DIFFVLA MODEL SCENE OUT_DIR
"""
import json
import os
import subprocess
import sys


def main():
    diffvla, model, scene, out = sys.argv[1:5]
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    report = os.path.join(out, "ab.json")
    cmd = ["/usr/bin/python3", os.path.join(root, "scripts", "ab_latency.py"), diffvla, diffvla, "--model", model,
           "--scene", scene, "--rounds", "2", "--repeat", "3", "--bootstrap", "200", "--out", out, "--json", report,
           "--", "--threads", "1"]
    subprocess.run(cmd, check=True)
    with open(report, encoding="utf-8") as f:
        doc = json.load(f)
    stages = {row["stage"]: row for row in doc["stages"]}
    for name in ("cycle", "backbone", "vla_llm", "arbiter"):
        assert name in stages, f"no row for {name}: {sorted(stages)}"
    for name, row in stages.items():
        lo, hi = row["ci95"]
        if row["median_a_ms"] > 0 and row["median_b_ms"] > 0:
            assert row["ratio"] > 0 and 0 < lo <= hi, f"{name}: {row}"
    print("ok")


if __name__ == "__main__":
    main()
