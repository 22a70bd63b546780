"""Times the PyTorch reference's E2E forward pass on a scene folder, for the runtime/reference
speed ratio that bench/e2e_full.sh prints beside the runtime's own benchmark.

    scripts/dvr-model bench-reference --config full --seed 1 --scene DIR [--threads 2] [--repeat 3]

Prints one line per pass and a final `reference_median_seconds <s>` line."""
import argparse
import statistics
import sys
import time


def main(args):
    p = argparse.ArgumentParser(prog="scripts/dvr-model bench-reference", description=__doc__)
    p.add_argument("--config", required=True, choices=("tiny", "medium", "full"))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--scene", required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--warmup", type=int, default=1, help="untimed passes first")
    a = p.parse_args(args)
    import torch
    from dvr_model import scene as scene_mod
    from dvr_model.reference import config as config_mod
    from dvr_model.reference import e2e
    torch.set_num_threads(a.threads)
    cfg = config_mod.config(a.config)
    t0 = time.perf_counter()
    model = e2e.build(cfg, a.seed)
    print(f"built the {a.config} reference in {time.perf_counter() - t0:.1f} s", flush=True)
    names = sorted(set(cfg.e2e_cameras) | {cfg.drivable_camera}, key=[c.name for c in cfg.rig].index)
    s = scene_mod.read_scene(a.scene, names)
    times = []
    with torch.no_grad():
        for _ in range(a.warmup):
            model.run(s.images, s.ego_status)
        for i in range(a.repeat):
            t0 = time.perf_counter()
            model.run(s.images, s.ego_status)
            times.append(time.perf_counter() - t0)
            print(f"pass {i + 1}: {times[-1]:.3f} s ({torch.get_num_threads()} threads)", flush=True)
    print(f"reference_median_seconds {statistics.median(times):.6f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
