"""Golden outputs of the E2E reference on the sample scene (tests/golden/).

    scripts/dvr-model golden --config tiny --out tests/golden/e2e_tiny

renders the sample scene for the config's rig, reads it back from the PNGs, exports the model
(to hash it), runs the reference and writes OUT/golden.dvr (a model-format file: tensors plus
`golden.*` metadata, readable with ModelFile in C++ and dvr_model.ModelFile in Python) and
OUT/README.md. The tiny golden stores every output in full and keeps the scene in OUT/scene; the
other configs store slices, statistics and hashes only, and their scene is rendered to a temporary
folder (or --scene) and identified by its hash.
"""

import hashlib
import os
import sys
import tempfile
import time

import numpy as np

from dvr_model import scene as scene_mod
from dvr_model.gguf import ModelWriter

GOLDEN_FILE = "golden.dvr"
FULL_TENSOR_CONFIGS = ("tiny",)
SLICE_ROWS = 32


def sha256(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def scene_digest(s, names):
    """sha256 over the pixels of the named cameras, their drivable masks and the ego status."""
    h = hashlib.sha256()
    for n in names:
        h.update(n.encode())
        h.update(np.ascontiguousarray(s.images[n]).tobytes())
        if n in s.drivable_masks:
            h.update(np.packbits(s.drivable_masks[n]).tobytes())
    h.update(s.ego_status.tobytes())
    return h.hexdigest()


def file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 24), b""):
            h.update(chunk)
    return h.hexdigest()


def slice_rows(n, count=SLICE_ROWS, extra=()):
    """`count` evenly spread row indices of an n-row tensor plus `extra`, sorted, unique."""
    spread = (np.arange(count, dtype=np.int64) * n) // count + n // (2 * count)
    return np.unique(np.concatenate([spread, np.asarray(extra, np.int64)])).astype(np.int32)


def run(cfg, seed, scene_dir, progress):
    """Exports the model (hashing the file), runs the reference on the scene folder. Returns
    (outputs, supplied-mask choice, scene, model file sha256, forward seconds)."""
    import torch
    from dvr_model.export_e2e import export
    from dvr_model.reference import e2e
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        model_path = os.path.join(tmp, "model.dvr")
        model = export(cfg, seed, model_path)
        model_sha = file_digest(model_path)
    names = sorted(set(cfg.e2e_cameras) | {cfg.drivable_camera},
                   key=[c.name for c in cfg.rig].index)
    s = scene_mod.read_scene(scene_dir, names)
    for n in names:
        c, ref = s.cameras[n], cfg.camera(n)
        if ((c.width, c.height) != (ref.width, ref.height)
                or not np.array_equal(c.intrinsics, ref.intrinsics)
                or not np.array_equal(c.rotation_c2e, ref.rotation_c2e)
                or not np.array_equal(c.translation_c2e, ref.translation_c2e)):
            raise ValueError(f"{scene_dir}: camera {n}'s calibration differs from the {cfg.name} "
                             "rig the model was exported with")
    t0, c0 = time.perf_counter(), time.process_time()
    out = model.run(s.images, s.ego_status)
    seconds = time.perf_counter() - t0
    progress(f"forward pass ({cfg.name}, torch {torch.__version__}, "
             f"{torch.get_num_threads()} threads): {seconds:.2f} s wall, "
             f"{time.process_time() - c0:.2f} s CPU")
    supplied = None
    if cfg.drivable_camera in s.drivable_masks:
        supplied = e2e.choose(cfg, out["traj_pred"], out["rank_score"],
                              s.drivable_masks[cfg.drivable_camera])
    return out, supplied, s, model_sha, seconds


OUTPUTS = ("bev", "agent_boxes", "agent_logits", "agent_features", "seg_logits", "plan_features",
           "traj_pred", "scores", "rank_score", "drivable_logits")
INPUTS = ("input", "drivable_input", "neck_values")


def write_golden(cfg, seed, out_dir, scene_dir, out, supplied, s, model_sha, seconds, command):
    import torch
    full = cfg.name in FULL_TENSOR_CONFIGS
    w = ModelWriter()
    g = "golden."
    w.set_string("general.name", f"DiffVLA++ E2E reference outputs ({cfg.name}, seed {seed})")
    w.set_string(g + "config", cfg.name)
    w.set_i64(g + "seed", seed)
    w.set_string(g + "command", command)
    w.set_string(g + "torch_version", torch.__version__)
    w.set_string(g + "numpy_version", np.__version__)
    w.set_string(g + "model_file_sha256", model_sha)
    w.set_string(g + "scene_sha256", scene_digest(s, list(s.images)))
    w.set_string(g + "vocab_source", out_vocab_source(cfg))
    w.set_string(g + "contents", "full" if full else "slices")

    def choice(prefix, c):
        w.set_i64(g + prefix + "choice_index", c["choice_index"])
        w.set_f64(g + prefix + "choice_score", c["choice_score"])
        w.set_i64(g + prefix + "kept", int(c["keep"].sum()))
        w.set_bool(g + prefix + "all_dropped", bool(c["all_dropped"]))
        w.add_tensor(prefix + "keep", c["keep"].astype(np.uint8))
        w.add_tensor(prefix + "topk", c["topk"].astype(np.int32))
        w.add_tensor(prefix + "choice_traj", np.ascontiguousarray(c["choice_traj"], np.float32))

    for name in OUTPUTS + INPUTS:
        a = out[name]
        w.set_string(g + "sha256." + name, sha256(a))
        a64 = a.astype(np.float64)
        w.set_f32_array(g + "stats." + name, [a64.mean(), np.sqrt((a64 ** 2).mean()), a64.min(),
                                              a64.max()])
    w.add_tensor("ego_status", s.ego_status)
    choice("", out)
    if supplied is not None:
        choice("supplied_mask.", supplied)
    if full:
        for name in OUTPUTS + INPUTS:
            w.add_tensor(name, np.ascontiguousarray(out[name]))
    else:
        rows, cols = cfg.bev_size
        cells = slice_rows(rows * cols)
        entries = slice_rows(cfg.vocab_size, extra=np.concatenate(
            [out["topk"], [out["choice_index"]]] + ([supplied["topk"]] if supplied else [])))
        w.add_tensor("slice.bev_cells", cells)
        w.add_tensor("slice.vocab_entries", entries)
        w.add_tensor("bev.cells", out["bev"].reshape(rows * cols, -1)[cells])
        w.add_tensor("seg_logits.cells", out["seg_logits"].reshape(rows * cols, -1)[cells])
        for name in ("agent_boxes", "agent_logits", "agent_features", "rank_score"):
            w.add_tensor(name, np.ascontiguousarray(out[name]))
        for name in ("plan_features", "traj_pred", "scores"):
            w.add_tensor(name + ".entries", np.ascontiguousarray(out[name][entries]))
        w.add_tensor("drivable_logits.every8",
                     np.ascontiguousarray(out["drivable_logits"][::8, ::8]))
    os.makedirs(out_dir, exist_ok=True)
    w.write(os.path.join(out_dir, GOLDEN_FILE))
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write(readme(cfg, seed, command, torch.__version__, out, supplied, scene_dir, full))


def out_vocab_source(cfg):
    from dvr_model.reference.config import vocabulary
    return vocabulary(cfg.vocab_size)[1]


def readme(cfg, seed, command, torch_version, out, supplied, scene_dir, full):
    rows, cols = cfg.bev_size
    lines = [
        f"# E2E reference outputs: `{cfg.name}` config, seed {seed}",
        "",
        "Produced by the PyTorch reference (`weights/python/dvr_model/reference/e2e.py`) with",
        "",
        "```",
        f"scripts/dvr-model {command}",
        "```",
        "",
        f"(torch {torch_version}, numpy {np.__version__}, 2 threads). The model it ran is exactly",
        "the file",
        f"`scripts/dvr-model export-e2e --config {cfg.name} --seed {seed} --out model.dvr`",
        "writes (its sha256 is `golden.model_file_sha256`). Vocabulary: "
        f"`{out_vocab_source(cfg)}`.",
        "",
        "## Scene",
        "",
    ]
    if full:
        lines += ["The sample scene (docs/SCENE_FORMAT.md) is stored in `scene/`; `python3 -m "
                  f"dvr_model scene --config {cfg.name} --out DIR` renders the same pixels "
                  "(`golden.scene_sha256`)."]
    else:
        lines += [f"Not stored: `scripts/dvr-model scene --config {cfg.name} --out DIR` renders "
                  "it; its pixels, drivable masks and ego status hash to `golden.scene_sha256`."]
    lines += [
        "",
        "## `golden.dvr`",
        "",
        "A model-format file (weights/FORMAT.md): read it with `dvr::ModelFile` or",
        "`dvr_model.ModelFile`. Tensor layouts are row-major; shapes as in weights/E2E.md",
        "(\"Outputs the runtime exposes\").",
        "",
        "| tensor | shape | what |",
        "|---|---|---|",
    ]
    if full:
        for name in OUTPUTS:
            lines.append(f"| `{name}` | {list(out[name].shape)} | E2E.md output |")
        lines += [
            f"| `input` | {list(out['input'].shape)} | preprocessed camera inputs, NHWC, "
            "in `e2e.cameras` order |",
            f"| `drivable_input` | {list(out['drivable_input'].shape)} | preprocessed input of "
            "the drivable-area net, HWC |",
            f"| `neck_values` | {list(out['neck_values'].shape)} | per-camera value maps of the "
            "neck (levels concatenated) |",
        ]
    else:
        lines += [
            "| `slice.bev_cells` | [n] i32 | BEV cells (q = r * C + c) kept below |",
            "| `slice.vocab_entries` | [m] i32 | vocabulary entries kept below (evenly spread, "
            "plus the top-k and the choices) |",
            f"| `bev.cells`, `seg_logits.cells` | [n, {cfg.dim}], [n, {cfg.seg_classes}] | "
            "those cells |",
            "| `plan_features.entries`, `traj_pred.entries`, `scores.entries` | [m, ...] | those "
            "entries |",
            "| `agent_boxes`, `agent_logits`, `agent_features`, `rank_score` | full | |",
            "| `drivable_logits.every8` | | `drivable_logits[::8, ::8]` |",
        ]
    lines += [
        "| `ego_status` | [32] | the scene's ego status vector |",
        "| `keep` | [V] u8 | filter result with the network's mask (logit > 0) |",
        "| `topk` | [k] i32 | best surviving entries, best first (ties: lower index) |",
        "| `choice_traj` | [8, 3] | `traj_pred[choice_index]` |",
        "| `supplied_mask.keep`, `.topk`, `.choice_traj` | | the same with the scene's "
        f"`drivable/{cfg.drivable_camera}.png` as the caller-supplied mask |",
        "",
        "Metadata: `golden.choice_index`, `golden.choice_score`, `golden.kept`,",
        "`golden.all_dropped` (and the same under `golden.supplied_mask.`);",
        "`golden.sha256.<output>` (sha256 of the full f32 tensor, for the reference's own",
        "regressions), `golden.stats.<output>` = [mean, rms, min, max] of the full tensor.",
        "",
        "Result on this scene: network mask keeps "
        f"{int(out['keep'].sum())} of {cfg.vocab_size} (all dropped: {bool(out['all_dropped'])}),"
        f" choice {out['choice_index']} (score {out['choice_score']:.6f})"
        + (f"; supplied mask keeps {int(supplied['keep'].sum())}, choice "
           f"{supplied['choice_index']} (score {supplied['choice_score']:.6f})."
           if supplied else "."),
        "",
    ]
    return "\n".join(lines)


def main(args):
    import argparse
    from dvr_model.reference.config import CONFIG_NAMES, config
    p = argparse.ArgumentParser(prog="scripts/dvr-model golden",
                                description="Run the E2E reference on the sample scene and store "
                                            "its outputs.")
    p.add_argument("--config", required=True, choices=CONFIG_NAMES)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scene", help="where to render the sample scene (default: OUT/scene for the "
                                   "tiny config, a temporary folder otherwise)")
    a = p.parse_args(args)
    cfg = config(a.config)

    def say(msg):
        print(msg, file=sys.stderr, flush=True)
    command = f"golden --config {a.config} --seed {a.seed} --out {a.out}"
    with tempfile.TemporaryDirectory() as tmp:
        scene_dir = a.scene or (os.path.join(a.out, "scene") if a.config in FULL_TENSOR_CONFIGS
                                else os.path.join(tmp, "scene"))
        t0 = time.perf_counter()
        scene_mod.write_sample_scene(scene_dir, cfg.rig)
        say(f"rendered the sample scene into {scene_dir} in {time.perf_counter() - t0:.1f} s")
        out, supplied, s, model_sha, seconds = run(cfg, a.seed, scene_dir, say)
        write_golden(cfg, a.seed, a.out, scene_dir, out, supplied, s, model_sha, seconds, command)
    say(f"wrote {os.path.join(a.out, GOLDEN_FILE)}: choice {out['choice_index']}, kept "
        f"{int(out['keep'].sum())}/{cfg.vocab_size}"
        + (f"; supplied mask: choice {supplied['choice_index']}, kept "
           f"{int(supplied['keep'].sum())}" if supplied else ""))
    return 0
