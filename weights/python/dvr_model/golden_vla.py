"""Golden outputs of the VLA reference on the sample scene (tests/golden/vla_<config>).

    scripts/dvr-model golden-vla --config tiny --out tests/golden/vla_tiny

exports the combined model (E2E + VLA, LLM linears in --llm-weights, default q4_0) to hash it,
renders the sample scene for the config's rig, runs the E2E reference (its BEV, agents and
choice) and the VLA reference with the LLM on the weights the file stores (dequantised), scores
the VLA trajectory through the E2E planning head and writes OUT/golden.dvr (a model-format file:
tensors plus `golden.*` metadata) and OUT/README.md. The tiny golden stores every tensor in full;
medium stores slices (SLICE_ROWS rows spread over each token axis), the action-query rows and the
trajectory in full, and sha256 / statistics of everything.

It also runs the VLA once more with the runtime's 8-bit activation quantisation emulated in front
of every LLM linear (quantize_q8_rows' rule) and reports how far that moves the outputs: the
README quotes it as the expected runtime-vs-golden difference of the quantised path.
"""

import os
import sys
import tempfile
import time

import numpy as np

from dvr_model import scene as scene_mod
from dvr_model.golden import file_digest, scene_digest, sha256, slice_rows
from dvr_model.gguf import ModelWriter

GOLDEN_FILE = "golden.dvr"
FULL_TENSOR_CONFIGS = ("tiny",)
SLICE_ROWS = 8
SLICE_CHANNELS = 128
TENSORS = ("vla_input", "clip_features", "adapter_out", "visual_tokens", "llm_input",
           "llm_hidden", "action_hidden", "waypoint_raw", "traj_vla")
_RENAME = {"input": "vla_input", "traj": "traj_vla"}


def emulate_activation_quantisation(model, vision=False):
    """Forward pre-hooks on the LLM linears (and, with `vision`, the CLIP encoder linears) that
    replace each input row by its q8 rows value (kernels/qgemm/qgemm.h): per block of 32,
    d = amax / 127, q = rint(clamp(x / d, -127, 127)), x' = q d. Returns the hook handles."""
    import torch

    def hook(module, inputs):
        x = inputs[0]
        shape = x.shape
        b = x.reshape(-1, shape[-1] // 32, 32)
        d = b.abs().amax(dim=-1, keepdim=True) / 127.0
        safe = torch.where(d == 0, torch.ones_like(d), d)
        q = torch.round(torch.clamp(b / safe, -127.0, 127.0))
        return (torch.where(d == 0, torch.zeros_like(b), q * d).reshape(shape),)
    handles = []
    for layer in model.model.layers:
        for name in ("self_attn.q_proj", "self_attn.k_proj", "self_attn.v_proj",
                     "self_attn.o_proj", "mlp.gate_proj", "mlp.up_proj", "mlp.down_proj"):
            handles.append(layer.get_submodule(name).register_forward_pre_hook(hook))
    if vision:
        from dvr_model.reference import vla
        for lin in vla.vision_linears(model):
            handles.append(lin.register_forward_pre_hook(hook))
    return handles


def relative_rms(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.sqrt(((a - b) ** 2).mean() / max((b ** 2).mean(), 1e-300)))


def run(cfg_name, seed, attn_layout, ffn_layout, progress, tolerance=True, vision_layout=None):
    import torch
    from dvr_model.export import export_model
    from dvr_model.reference import e2e, vla
    from dvr_model.reference.config import config as e2e_config
    from dvr_model.reference.vla_config import synthetic_prompt, vla_config
    from dvr_model.vla_weights import SeededWeights
    from dvr_model.export_vla import VISION_CHOICES
    torch.set_num_threads(2)
    vision_layout = vision_layout or VISION_CHOICES["f32"]
    vision_q = vision_layout != VISION_CHOICES["f32"]
    ecfg, vcfg = e2e_config(cfg_name), vla_config(cfg_name)
    prompt = synthetic_prompt(vcfg)
    res = {"timings": {}}
    with tempfile.TemporaryDirectory() as tmp:
        model_path = os.path.join(tmp, "model.dvr")
        t0 = time.perf_counter()
        export_model(cfg_name, ("e2e", "vla"), seed, model_path, SeededWeights(vcfg, seed),
                     prompt, attn_layout, ffn_layout, vision_layout=vision_layout)
        res["timings"]["export"] = time.perf_counter() - t0
        res["model_sha"] = file_digest(model_path)
        res["model_bytes"] = os.path.getsize(model_path)
        scene_dir = os.path.join(tmp, "scene")
        scene_mod.write_sample_scene(scene_dir, ecfg.rig)
        names = [c.name for c in ecfg.rig
                 if c.name in set(ecfg.e2e_cameras) | {ecfg.drivable_camera} | set(vcfg.cameras)]
        s = scene_mod.read_scene(scene_dir, names)
    res["scene"] = s
    res["scene_sha"] = scene_digest(s, list(s.images))
    e2e_model = e2e.build(ecfg, seed)
    t0 = time.perf_counter()
    e_out = e2e_model.run(s.images, s.ego_status)
    res["timings"]["e2e_forward"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = vla.build(vcfg, seed)
    vla.use_stored_llm_weights(model, attn_layout, ffn_layout)
    vla.use_stored_vision_weights(model, vision_layout)
    res["timings"]["vla_build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = model.run(s.images, s.ego_status, prompt)
    res["timings"]["vla_forward"] = time.perf_counter() - t0
    progress(f"VLA forward pass ({cfg_name}, torch {torch.__version__}, "
             f"{torch.get_num_threads()} threads): {res['timings']['vla_forward']:.2f} s")
    out = {_RENAME.get(k, k): v for k, v in out.items()}
    f, scores, rank = vla.score_with_e2e(e2e_model, e_out, out["traj_vla"], s.ego_status)
    out.update(vla_plan_features=f, vla_scores=scores, vla_rank_score=rank)
    out["arbiter"] = vla.arbitrate(rank, e_out["choice_score"])
    res["out"], res["e2e"], res["prompt"] = out, e_out, prompt
    if tolerance:
        handles = emulate_activation_quantisation(model, vision=vision_q)
        q_out = model.run(s.images, s.ego_status, prompt)
        for h in handles:
            h.remove()
        _, q_scores, q_rank = vla.score_with_e2e(e2e_model, e_out, q_out["traj"], s.ego_status)
        res["act_quant"] = {
            "action_hidden_rel_rms": relative_rms(q_out["action_hidden"], out["action_hidden"]),
            "llm_hidden_rel_rms": relative_rms(q_out["llm_hidden"], out["llm_hidden"]),
            "traj_max_abs": float(np.abs(q_out["traj"] - out["traj_vla"]).max()),
            "scores_max_abs": float(np.abs(q_scores - scores).max()),
            "rank_abs": abs(q_rank - rank),
            "arbiter_same": vla.arbitrate(q_rank, e_out["choice_score"]) == out["arbiter"],
        }
        if vision_q:  # the float32 stages after the 8-bit CLIP linears move too
            for name in ("clip_features", "adapter_out", "visual_tokens", "llm_input"):
                res["act_quant"][name + "_rel_rms"] = relative_rms(q_out[name], out[name])
        progress(f"activation quantisation emulated: {res['act_quant']}")
    return res


def write_golden(cfg_name, seed, attn_layout, ffn_layout, out_dir, res, command,
                 vision_layout=None):
    import torch
    from dvr_model.reference.vla_config import vla_config
    vcfg = vla_config(cfg_name)
    full = cfg_name in FULL_TENSOR_CONFIGS
    out, e_out, s, layout = res["out"], res["e2e"], res["scene"], res["out"]["layout"]
    w = ModelWriter()
    g = "golden."
    w.set_string("general.name", f"DiffVLA++ VLA reference outputs ({cfg_name}, seed {seed})")
    w.set_string(g + "config", cfg_name)
    w.set_i64(g + "seed", seed)
    w.set_string(g + "command", command)
    w.set_string(g + "torch_version", torch.__version__)
    w.set_string(g + "numpy_version", np.__version__)
    w.set_string(g + "model_file_sha256", res["model_sha"])
    w.set_string(g + "scene_sha256", res["scene_sha"])
    w.set_string(g + "llm.attn_weights", attn_layout)
    w.set_string(g + "llm.ffn_weights", ffn_layout)
    w.set_string(g + "vision.linear_weights", vision_layout or "gemm_f32_nr16")
    # The emulated activation quantisation's effect (README "Tolerances"), for the tests.
    for k, v in sorted((res.get("act_quant") or {}).items()):
        if not isinstance(v, bool):
            w.set_f64(g + "act_quant." + k, float(v))
    w.set_string(g + "contents", "full" if full else "slices")
    w.set_string(g + "navigation_command", out["command"])
    w.set_f64(g + "vla_rank_score", out["vla_rank_score"])
    w.set_i64(g + "e2e_choice_index", e_out["choice_index"])
    w.set_f64(g + "e2e_choice_score", e_out["choice_score"])
    w.set_string(g + "arbiter", out["arbiter"])
    for name in TENSORS + ("vla_plan_features", "vla_scores"):
        a = out[name]
        w.set_string(g + "sha256." + name, sha256(a))
        a64 = np.asarray(a, np.float64)
        w.set_f32_array(g + "stats." + name, [a64.mean(), np.sqrt((a64 ** 2).mean()), a64.min(),
                                              a64.max()])
    w.add_tensor("ego_status", s.ego_status)
    w.add_tensor("sequence.kind", layout.kind)
    w.add_tensor("sequence.token_ids", layout.token_ids)
    w.add_tensor("sequence.source_row", layout.source_row)
    w.add_tensor("sequence.positions", layout.positions)
    if full:
        for name in TENSORS:
            w.add_tensor(name, np.ascontiguousarray(out[name], np.float32))
    else:
        tokens = slice_rows(vcfg.patches, SLICE_ROWS)
        visual = slice_rows(vcfg.adapter_tokens, SLICE_ROWS)
        ch_d = slice_rows(vcfg.vision_dim, SLICE_CHANNELS)
        ch_D = slice_rows(vcfg.llm_dim, SLICE_CHANNELS)
        for name, idx in (("clip_tokens", tokens), ("visual_tokens", visual),
                          ("vision_channels", ch_d), ("llm_channels", ch_D)):
            w.add_tensor("slice." + name, idx)

        def cut(a, rows, cols):
            return np.ascontiguousarray(a[:, rows][:, :, cols])
        w.add_tensor("clip_features.slice", cut(out["clip_features"], tokens, ch_d))
        w.add_tensor("adapter_out.slice", cut(out["adapter_out"], visual, ch_d))
        w.add_tensor("visual_tokens.slice", cut(out["visual_tokens"], visual, ch_D))
        for name in ("action_hidden", "waypoint_raw", "traj_vla"):
            w.add_tensor(name, np.ascontiguousarray(out[name], np.float32))
    w.add_tensor("vla_plan_features", np.ascontiguousarray(out["vla_plan_features"]))
    w.add_tensor("vla_scores", np.ascontiguousarray(out["vla_scores"]))
    w.add_tensor("e2e_choice_traj", np.ascontiguousarray(e_out["choice_traj"], np.float32))
    os.makedirs(out_dir, exist_ok=True)
    w.write(os.path.join(out_dir, GOLDEN_FILE))
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write(readme(cfg_name, seed, attn_layout, ffn_layout, command, res, full,
                       vision_layout or "gemm_f32_nr16"))


def readme(cfg_name, seed, attn_layout, ffn_layout, command, res, full,
           vision_layout="gemm_f32_nr16"):
    import torch
    from dvr_model.reference.vla_config import vla_config
    vcfg = vla_config(cfg_name)
    out, e_out, L = res["out"], res["e2e"], res["out"]["layout"].length
    V, T, t, D = len(vcfg.cameras), vcfg.patches, vcfg.adapter_tokens, vcfg.llm_dim
    S, d = vcfg.input_size, vcfg.vision_dim
    llm = "q8_0" if ffn_layout.startswith("q8") else "q4_0"
    lines = [
        f"# VLA reference outputs: `{cfg_name}` config, seed {seed}",
        "",
        "Produced by the PyTorch reference (`weights/python/dvr_model/reference/vla.py`, the E2E",
        "branch by `reference/e2e.py`) with",
        "",
        "```",
        f"scripts/dvr-model {command}",
        "```",
        "",
        f"(torch {torch.__version__}, numpy {np.__version__}, 2 threads). The model it ran is the "
        "file",
        f"`scripts/dvr-model export --config {cfg_name} --branches e2e,vla --seed {seed} "
        f"--llm-weights {llm}"
        + (" --vision-weights q8_0" if vision_layout.startswith("q8") else "")
        + " --out model.dvr`",
        f"writes ({res['model_bytes'] / 1e6:.2f} MB, sha256 `golden.model_file_sha256`), with the "
        f"LLM linears in `{attn_layout}` (attention) / `{ffn_layout}` (FFN) and the CLIP "
        f"encoder linears in `{vision_layout}`"
        + (" (dequantised like the LLM's: `reference.vla.use_stored_vision_weights`)."
           if vision_layout.startswith("q8") else "."),
        "",
        "**The quantised LLM runs on the weights the file stores**: every LLM linear weight is",
        "replaced by its dequantised packed form (`q · d`,",
        "`reference.vla.use_stored_llm_weights`), so this is what the runtime computes, up to its",
        "own rounding and its 8-bit activation quantisation (below). Everything else is float32",
        "as stored.",
        "",
        "## Scene",
        "",
        f"The sample scene `scripts/dvr-model scene --config {cfg_name} --out DIR` renders, "
        "not stored here"
        + (" (it is `tests/golden/e2e_tiny/scene`)." if cfg_name == "tiny" else "."),
        "Its pixels, drivable masks and ego status hash to `golden.scene_sha256`. Navigation",
        f"command (current frame of `ego.json`): `{out['command']}`.",
        "",
        "## `golden.dvr`",
        "",
        "A model-format file (weights/FORMAT.md), row-major tensors, shapes as in weights/VLA.md.",
        "",
        "| tensor | shape | what |",
        "|---|---|---|",
        f"| `sequence.kind`, `.token_ids`, `.source_row`, `.positions` | [{L}] i32 | the LLM "
        "input sequence (VLA.md \"Sequence\"): kind 0 text / 1 visual / 2 action query; the "
        "token id (−1 if none); view · t + token or the query index (−1 if none); RoPE position |",
    ]
    if full:
        lines += [
            f"| `vla_input` | [{V}, {S}, {S}, 3] | preprocessed views, HWC |",
            f"| `clip_features` | [{V}, {T}, {d}] | CLIP features (block {vcfg.vision_layers} "
            "output, class token dropped) |",
            f"| `adapter_out` | [{V}, {t}, {d}] | driving adapter output |",
            f"| `visual_tokens` | [{V}, {t}, {D}] | projector output |",
            f"| `llm_input` | [{L}, {D}] | the sequence's input embeddings |",
            f"| `llm_hidden` | [{L}, {D}] | final RMSNorm output, every element |",
        ]
    else:
        lines += [
            f"| `slice.clip_tokens`, `slice.visual_tokens` | [{SLICE_ROWS}] i32 | token rows "
            "kept below (evenly spread) |",
            f"| `slice.vision_channels`, `slice.llm_channels` | [{SLICE_CHANNELS}] i32 | "
            "channels kept below |",
            f"| `clip_features.slice` | [{V}, {SLICE_ROWS}, {SLICE_CHANNELS}] | "
            "`clip_features[:, clip_tokens][:, :, vision_channels]` |",
            f"| `adapter_out.slice`, `visual_tokens.slice` | [{V}, {SLICE_ROWS}, "
            f"{SLICE_CHANNELS}] | the adapter output at (visual_tokens, vision_channels), the "
            "projector output at (visual_tokens, llm_channels) |",
        ]
    lines += [
        f"| `action_hidden` | [8, {D}] | final RMSNorm output at the action queries |",
        "| `waypoint_raw` | [8, 3] | waypoint head output before tanh · π |",
        "| `traj_vla` | [8, 3] | the VLA trajectory |",
        f"| `vla_plan_features` | [{len(out['vla_plan_features'])}] | f^VLA (E2E planning head "
        "steps 1–4 on `traj_vla`) |",
        "| `vla_scores` | [8] | its sub-scores in `e2e.scorer.metrics` order |",
        "| `e2e_choice_traj` | [8, 3] | the E2E choice (network drivable mask) |",
        "| `ego_status` | [32] | the scene's ego status vector |",
        "",
        "Metadata: `golden.vla_rank_score`, `golden.e2e_choice_index`, `golden.e2e_choice_score`,",
        "`golden.arbiter` (`vla` or `e2e`), `golden.navigation_command`; `golden.sha256.<tensor>` "
        "(sha256 of",
        "the full f32 tensor, for the reference's own regressions) and `golden.stats.<tensor>` =",
        "[mean, rms, min, max] of the full tensor.",
        "",
        f"Result: s^VLA = {out['vla_rank_score']:.6f}, s^E2E = {e_out['choice_score']:.6f} "
        f"(entry {e_out['choice_index']}) → the arbiter picks **{out['arbiter']}**.",
        "",
        "## Tolerances for the runtime",
        "",
        "The runtime's LLM linears multiply 8-bit activation rows (`quantize_q8_rows`: per 32",
        "values, step amax / 127) by the packed weights; the golden uses float activations. The",
        "reference run once more with that activation quantisation emulated in front of every LLM",
        "linear gives the size of the difference to expect:",
        "",
    ]
    q = res.get("act_quant")
    if q:
        lines += [
            "| quantity | emulated − golden |",
            "|---|---|",
            *[f"| `{n}`, relative rms | {q[n + '_rel_rms']:.2e} |"
              for n in ("clip_features", "adapter_out", "visual_tokens", "llm_input")
              if n + "_rel_rms" in q],
            f"| `llm_hidden` (all rows), relative rms | {q['llm_hidden_rel_rms']:.2e} |",
            f"| `action_hidden`, relative rms | {q['action_hidden_rel_rms']:.2e} |",
            f"| `traj_vla`, max abs (m / rad) | {q['traj_max_abs']:.2e} |",
            f"| `vla_scores`, max abs | {q['scores_max_abs']:.2e} |",
            f"| `vla_rank_score`, abs | {q['rank_abs']:.2e} |",
            f"| arbiter decision unchanged | {q['arbiter_same']} |",
            "",
            "Each activation moves by at most half a step (amax / 254 in its block of 32): an rms",
            "error of (amax / rms) / (127 √12) relative to the block, 0.4–1 % for the blocks of",
            "an LLM (heavy-tailed SwiGLU products at the top of that range), accumulating over the",
            "quantised GEMMs on the path (4 per layer). A runtime comparison should",
            "allow a few times the figures above on the LLM outputs (say 5×, for other thread",
            "counts and summation orders), and about 1e-5 relative on the float32 stages before",
            "the LLM (`clip_features`, `adapter_out`, `visual_tokens`: summation order only),",
            "more over many CLIP blocks.",
        ]
    lines += [
        "",
        "## Times",
        "",
        f"On this machine (2 threads, shared): model export {res['timings']['export']:.1f} s, "
        f"E2E forward {res['timings']['e2e_forward']:.2f} s, VLA build "
        f"{res['timings']['vla_build']:.1f} s, VLA forward {res['timings']['vla_forward']:.2f} s.",
        "",
    ]
    return "\n".join(lines)


def main(args):
    import argparse
    from dvr_model.export_vla import VISION_CHOICES, WEIGHT_CHOICES, layouts_from_args
    p = argparse.ArgumentParser(prog="scripts/dvr-model golden-vla",
                                description="Run the VLA reference on the sample scene and store "
                                            "its outputs.")
    p.add_argument("--config", required=True, choices=("tiny", "medium"))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--llm-weights", choices=sorted(WEIGHT_CHOICES), default="q4_0")
    p.add_argument("--attn-weights", choices=sorted(WEIGHT_CHOICES))
    p.add_argument("--vision-weights", choices=sorted(VISION_CHOICES), default="f32",
                   help="the CLIP encoder linears (q8_0: emulate the runtime's 8-bit "
                        "activations there too in the tolerance run)")
    p.add_argument("--no-tolerance", action="store_true",
                   help="skip the emulated activation-quantisation run")
    p.add_argument("--out", required=True, help="output folder")
    a = p.parse_args(args)
    attn, ffn = layouts_from_args(a.llm_weights, a.attn_weights)

    def say(msg):
        print(msg, file=sys.stderr, flush=True)
    command = f"golden-vla --config {a.config} --seed {a.seed} --llm-weights {a.llm_weights}"
    if a.attn_weights:
        command += f" --attn-weights {a.attn_weights}"
    if a.vision_weights != "f32":
        command += f" --vision-weights {a.vision_weights}"
    command += f" --out {a.out}"
    vision = VISION_CHOICES[a.vision_weights]
    res = run(a.config, a.seed, attn, ffn, say, tolerance=not a.no_tolerance,
              vision_layout=vision)
    write_golden(a.config, a.seed, attn, ffn, a.out, res, command, vision)
    out = res["out"]
    say(f"wrote {os.path.join(a.out, GOLDEN_FILE)}: s^VLA {out['vla_rank_score']:.6f}, s^E2E "
        f"{res['e2e']['choice_score']:.6f}, arbiter {out['arbiter']}")
    return 0
