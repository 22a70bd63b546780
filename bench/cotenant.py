#!/usr/bin/env python3
"""The planning cycle beside co-tenants: runs `diffvla run` on a model and scene while other
processes load the machine, and reports the cycle's latency distribution per load, engine and
thread count.

Loads (each at --factor x the usable cores, default 1 and 3):
  quiet   nothing else
  spin    plain busy loops
  omp     one process whose OpenMP threads run short parallel regions back to back (their
          threads spin between regions and at barriers, as another runtime's would)
  build   a parallel-build-like load: that many loops each starting short processes one after the
          other (a Python start-up and a little arithmetic each)
  stream  memory streamers (a triad over 3 x 64 MiB)
  mix     omp + build together (many runnable processes beside another process's spinning
          threads: the mix that once made the former engine's 2-thread cycle take seconds)

Usage:
  /usr/bin/python3 bench/cotenant.py --diffvla build/x86-release/runtime/diffvla \\
      --model build/default/model.dvr --scene build/default/scene [--engines pool,openmp] \\
      [--threads 1,2] [--loads quiet,spin,omp,build,stream,mix] [--factors 1,3] [--repeat 40] \\
      [--timeout 150] [--run-args '--priority 10'] [--json OUT]

`--engines openmp` runs the former engine (`diffvla run --engine openmp`: one OpenMP region and a
barrier per node) for comparison. Each run's cycle distribution comes from `diffvla run --json`
(latency_ms.cycle: nearest-rank order statistics); a run that does not finish within --timeout
seconds is reported as such. Quote the figures with the CPU (`lscpu`) and the load average.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def usable_cores():
    return len(os.sched_getaffinity(0))


def build_load_tool(out_dir):
    exe = os.path.join(out_dir, "cotenant_load")
    src = os.path.join(HERE, "cotenant", "load.c")
    if not os.path.exists(exe) or os.path.getmtime(exe) < os.path.getmtime(src):
        subprocess.run(["gcc", "-O2", "-fopenmp", src, "-o", exe], check=True)
    return exe


class Load:
    """Starts a load's processes; stop() ends them all."""

    def __init__(self, kind, n, tool):
        self.procs, self.threads, self.stop_flag = [], [], threading.Event()
        env = dict(os.environ, OMP_WAIT_POLICY="active")
        if kind in ("spin", "stream"):
            arg = ["64"] if kind == "stream" else []
            for _ in range(n):
                self.procs.append(subprocess.Popen([tool, kind, *arg]))
        if kind in ("omp", "mix"):
            self.procs.append(subprocess.Popen([tool, "omp", str(n)], env=env))
        if kind in ("build", "mix"):
            for _ in range(n):
                t = threading.Thread(target=self._short_processes, daemon=True)
                t.start()
                self.threads.append(t)

    def _short_processes(self):
        while not self.stop_flag.is_set():
            subprocess.run([sys.executable, "-c", "sum(i * i for i in range(200000))"],
                           stdout=subprocess.DEVNULL)

    def stop(self):
        self.stop_flag.set()
        for p in self.procs:
            p.send_signal(signal.SIGKILL)
        for p in self.procs:
            p.wait()
        for t in self.threads:
            t.join()


def run_cycles(args, engine, threads, work):
    out = os.path.join(work, "run.json")
    if os.path.exists(out):
        os.remove(out)
    cmd = [args.diffvla, "run", "--model", args.model, "--scene", args.scene, "--repeat",
           str(args.repeat), "--threads", str(threads), "--vla", "off", "--json", out]
    if engine != "pool":
        cmd += ["--engine", engine]
    cmd += args.run_args.split()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        return {"timeout_s": args.timeout}
    if p.returncode != 0 or not os.path.exists(out):
        return {"error": (p.stderr or p.stdout).strip()[-300:]}
    return json.load(open(out))["latency_ms"]["cycle"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--diffvla", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--engines", default="pool,openmp")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--loads", default="quiet,spin,omp,build,stream,mix")
    ap.add_argument("--factors", default="1,3")
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--timeout", type=float, default=150)
    ap.add_argument("--settle", type=float, default=2.0, help="seconds a load runs before timing")
    ap.add_argument("--run-args", default="",
                    help="more `diffvla run` options for every run, e.g. '--priority 10'")
    ap.add_argument("--json")
    args = ap.parse_args()
    cores = usable_cores()
    work = tempfile.mkdtemp(prefix="dvr_cotenant_")
    tool = build_load_tool(work)
    rows = []
    print(f"{cores} usable cores; {args.repeat} cycles per run; times in ms", flush=True)
    print(f"{'load':>8} {'x':>2} {'engine':>7} {'thr':>3} {'median':>9} {'p90':>9} {'p99':>9} "
          f"{'max':>9}  {'load avg':>8}", flush=True)
    for load in args.loads.split(","):
        for factor in ([1] if load == "quiet" else [int(f) for f in args.factors.split(",")]):
            running = None if load == "quiet" else Load(load, factor * cores, tool)
            try:
                time.sleep(0 if running is None else args.settle)
                for engine in args.engines.split(","):
                    for threads in [int(t) for t in args.threads.split(",")]:
                        d = run_cycles(args, engine, threads, work)
                        la = os.getloadavg()[0]
                        row = {"load": load, "factor": factor if running else 0, "engine": engine,
                               "threads": threads, "load_average": la, **d}
                        rows.append(row)
                        if "median" in d:
                            print(f"{load:>8} {row['factor']:>2} {engine:>7} {threads:>3} "
                                  f"{d['median']:9.3f} {d['p90']:9.3f} {d['p99']:9.3f} "
                                  f"{d['max']:9.3f}  {la:8.1f}", flush=True)
                        else:
                            what = (f"did not finish in {d['timeout_s']:.0f} s" if "timeout_s" in d
                                    else "error: " + d.get("error", "?"))
                            print(f"{load:>8} {row['factor']:>2} {engine:>7} {threads:>3}  {what}",
                                  flush=True)
            finally:
                if running:
                    running.stop()
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cores": cores, "repeat": args.repeat, "rows": rows}, f, indent=1)
        print("wrote", args.json)


if __name__ == "__main__":
    main()
