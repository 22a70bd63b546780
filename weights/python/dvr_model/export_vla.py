"""Exports the VLA branch into a model file (weights/VLA.md, FORMAT.md).

Weights come from a source with rows(name, r0, r1) under their Hugging Face names
(vla_weights.SeededWeights for seeded weights, vla_weights.ArrayWeights for a state dict or a
safetensors checkpoint, see convert_hf.py); every file tensor is produced when the writer reaches
it, and the large quantised ones a few panels at a time, so memory stays bounded by about the
largest tensor whatever the config. The LLM linears are quantised (q4_0_x16 or q8_0_x16 per
tensor group: attention, FFN), the other linears packed as gemm_f32_nr16, the patch embedding as
conv2d_f32 (patch_embed_f32 reads those bytes), everything else row-major f32.

    scripts/dvr-model export-vla --config tiny --seed 1 --llm-weights q4_0 --out vla.dvr

`scripts/dvr-model export --branches e2e,vla` (export.py) puts both branches into one file.
"""

import resource
import sys
import time

import numpy as np

from dvr_model import layouts, qlayouts
from dvr_model.gguf import MAX_TENSOR_NAME_BYTES
from dvr_model.reference.vla_config import COMMANDS, sequence_layout, vla_config
from dvr_model.vla_weights import SeededWeights, param_specs

PREFIX = "vla."
KEY = "diffvla_pp.vla."
WEIGHT_CHOICES = {"q4_0": qlayouts.Q4_0_X16, "q8_0": qlayouts.Q8_0_X16}
# The CLIP encoder linears: float32 (default) or 8-bit blocks (then run on 8-bit activations).
VISION_CHOICES = {"f32": layouts.GEMM_F32_NR16, "q8_0": qlayouts.Q8_0_X16}


class VlaTensor:
    """A tensor of the file: name, layout, dtype, logical shape, byte size and a producer."""

    def __init__(self, name, layout, dtype, shape, nbytes, produce, parameters):
        self.name, self.layout, self.dtype = name, layout, dtype
        self.shape = tuple(int(d) for d in shape)
        self.nbytes, self.produce, self.parameters = int(nbytes), produce, int(parameters)


def _expect_shapes(src, cfg):
    specs = {p.name: p.shape for p in param_specs(cfg)}
    return lambda name: _check_shape(src, name, specs[name], cfg.name)


def _check_shape(src, name, shape, cfg_name):
    got = tuple(src.shape(name))
    if got != tuple(shape):
        raise ValueError(f"weight '{name}' has shape {list(got)}; the {cfg_name} config needs "
                         f"{list(shape)}")
    return name


def _rows_of_parts(src, parts):
    """rows(r0, r1) over the row-wise concatenation of several weights."""
    sizes = [src.shape(p)[0] for p in parts]
    starts = [sum(sizes[:i]) for i in range(len(sizes))]

    def rows(r0, r1):
        out = []
        for p, s0, n in zip(parts, starts, sizes):
            a, b = max(r0, s0), min(r1, s0 + n)
            if a < b:
                out.append(src.rows(p, a - s0, b - s0))
        return np.concatenate(out) if len(out) > 1 else out[0]
    return rows


def _row_major(name, src, hf, shape):
    n = int(np.prod(shape, dtype=np.int64))
    return VlaTensor(name, "row_major", "f32", shape, 4 * n,
                     lambda: src.rows(hf).reshape(shape), n)


def _linear_f32(name, src, weights, biases):
    """gemm_f32_nr16 weight of the row-wise concatenation of `weights` ([N, K] each), and the
    concatenated bias when given."""
    n = sum(src.shape(w)[0] for w in weights)
    k = src.shape(weights[0])[1]
    out = [VlaTensor(name + ".weight", layouts.GEMM_F32_NR16, "f32", (n, k),
                     4 * layouts.gemm_f32_packed_size(k, n),
                     lambda: layouts.gemm_f32_nr16(_rows_of_parts(src, weights)(0, n)), n * k)]
    if biases:
        out.append(VlaTensor(name + ".bias", "row_major", "f32", (n,), 4 * n,
                             lambda: _rows_of_parts(src, biases)(0, n), n))
    return out


def _linear_quantised(name, src, weights, layout):
    n = sum(src.shape(w)[0] for w in weights)
    k = src.shape(weights[0])[1]
    return VlaTensor(name + ".weight", layout, "u8", (n, k), qlayouts.packed_bytes(layout, n, k),
                     lambda: qlayouts.pack_rows(layout, n, k, _rows_of_parts(src, weights)),
                     n * k)


def _linear_vision(name, src, weights, biases, layout):
    """A CLIP encoder linear: gemm_f32_nr16, or a quantised weight with a float32 bias."""
    if layout == layouts.GEMM_F32_NR16:
        return _linear_f32(name, src, weights, biases)
    n = sum(src.shape(w)[0] for w in weights)
    return [_linear_quantised(name, src, weights, layout),
            VlaTensor(name + ".bias", "row_major", "f32", (n,), 4 * n,
                      lambda: _rows_of_parts(src, biases)(0, n), n)]


def file_tensors(cfg, src, attn_layout, ffn_layout, vision_layout=layouts.GEMM_F32_NR16):
    """Every VLA tensor of the file, in file order (weights/VLA.md's tensor table)."""
    hf = _expect_shapes(src, cfg)
    t = []
    v, e = "vision_model.", "vision_model.embeddings."
    d, p = cfg.vision_dim, cfg.patch_size
    patch = hf(e + "patch_embedding.weight")
    t.append(VlaTensor(PREFIX + "vision.patch_embed.weight", layouts.CONV2D_F32, "f32",
                       (d, 3, p, p), 4 * layouts.conv2d_f32_packed_size(3, d, p, p),
                       lambda: layouts.conv2d_f32(src.rows(patch)), d * 3 * p * p))
    t.append(_row_major(PREFIX + "vision.class_embedding", src, hf(e + "class_embedding"), (d,)))
    t.append(_row_major(PREFIX + "vision.position_embedding", src,
                        hf(e + "position_embedding.weight"), (1 + cfg.patches, d)))
    for part in ("weight", "bias"):
        t.append(_row_major(f"{PREFIX}vision.pre_norm.{part}", src,
                            hf(f"{v}pre_layrnorm.{part}"), (d,)))
    for i in range(cfg.vision_layers):
        h, o = f"{v}encoder.layers.{i}.", f"{PREFIX}vision.layers.{i}."
        for part in ("weight", "bias"):
            t.append(_row_major(f"{o}norm1.{part}", src, hf(f"{h}layer_norm1.{part}"), (d,)))
        qkv = [hf(f"{h}self_attn.{x}_proj.weight") for x in "qkv"]
        t += _linear_vision(o + "attn_qkv", src, qkv, [hf(f"{h}self_attn.{x}_proj.bias")
                                                         for x in "qkv"], vision_layout)
        t += _linear_vision(o + "attn_out", src, [hf(h + "self_attn.out_proj.weight")],
                            [hf(h + "self_attn.out_proj.bias")], vision_layout)
        for part in ("weight", "bias"):
            t.append(_row_major(f"{o}norm2.{part}", src, hf(f"{h}layer_norm2.{part}"), (d,)))
        t += _linear_vision(o + "mlp_fc1", src, [hf(h + "mlp.fc1.weight")],
                            [hf(h + "mlp.fc1.bias")], vision_layout)
        t += _linear_vision(o + "mlp_fc2", src, [hf(h + "mlp.fc2.weight")],
                            [hf(h + "mlp.fc2.bias")], vision_layout)
    for j in (1, 2, 3):
        a = f"driving_adapter.fc{j}"
        t += _linear_f32(f"{PREFIX}adapter.fc{j}", src, [hf(a + ".weight")], [hf(a + ".bias")])
    for j in (1, 2):
        a = f"multi_modal_projector.linear_{j}"
        t += _linear_f32(f"{PREFIX}projector.linear_{j}", src, [hf(a + ".weight")],
                         [hf(a + ".bias")])
    D = cfg.llm_dim
    t.append(_row_major(PREFIX + "llm.embed_tokens.weight", src, hf("model.embed_tokens.weight"),
                        (cfg.vocab_size, D)))
    for i in range(cfg.llm_layers):
        h, o = f"model.layers.{i}.", f"{PREFIX}llm.layers.{i}."
        t.append(_row_major(o + "attn_norm.weight", src, hf(h + "input_layernorm.weight"), (D,)))
        t.append(_linear_quantised(o + "attn_qkv", src,
                                   [hf(f"{h}self_attn.{x}_proj.weight") for x in "qkv"],
                                   attn_layout))
        t.append(_linear_quantised(o + "attn_out", src, [hf(h + "self_attn.o_proj.weight")],
                                   attn_layout))
        t.append(_row_major(o + "ffn_norm.weight", src, hf(h + "post_attention_layernorm.weight"),
                            (D,)))
        t.append(_linear_quantised(o + "ffn_gate_up", src, [hf(h + "mlp.gate_proj.weight"),
                                                            hf(h + "mlp.up_proj.weight")],
                                   ffn_layout))
        t.append(_linear_quantised(o + "ffn_down", src, [hf(h + "mlp.down_proj.weight")],
                                   ffn_layout))
    t.append(_row_major(PREFIX + "llm.norm.weight", src, hf("model.norm.weight"), (D,)))
    t.append(_row_major(PREFIX + "action_queries", src, hf("action_queries"),
                        (cfg.action_queries, D)))
    for j in (1, 2):
        a = f"waypoint_head.fc{j}"
        t += _linear_f32(f"{PREFIX}waypoint.fc{j}", src, [hf(a + ".weight")], [hf(a + ".bias")])
    for x in t:
        if len(x.name.encode()) > MAX_TENSOR_NAME_BYTES:
            raise ValueError(f"tensor name '{x.name}' is longer than {MAX_TENSOR_NAME_BYTES} bytes")
    return t


def set_rig_metadata(w, cfg_name, seed):
    """The keys a file holds whatever its branches (E2E.md's first rows): graph, config, seed and
    the camera rig of the config."""
    from dvr_model.reference.config import config as e2e_config
    rig = e2e_config(cfg_name).rig
    k = "diffvla_pp."
    w.set_string(k + "graph", "diffvla_pp")
    w.set_string(k + "config", cfg_name)
    w.set_i64(k + "seed", seed)
    w.set_string_array(k + "cameras.names", [c.name for c in rig])
    w.set_i64_array(k + "cameras.image_size", [v for c in rig for v in (c.width, c.height)])
    w.set_f32_array(k + "cameras.intrinsics", np.concatenate([c.intrinsics.reshape(-1)
                                                              for c in rig]))
    w.set_f32_array(k + "cameras.rotation_c2e", np.concatenate([c.rotation_c2e.reshape(-1)
                                                                for c in rig]))
    w.set_f32_array(k + "cameras.translation_c2e", np.concatenate([c.translation_c2e
                                                                   for c in rig]))
    return rig


def set_metadata(w, cfg, prompt, attn_layout, ffn_layout, weights_source,
                 vision_layout=layouts.GEMM_F32_NR16):
    """Every diffvla_pp.vla.* hyper-parameter of VLA.md, in the page's order."""
    prompt.check(cfg)
    for command in COMMANDS:
        sequence_layout(cfg, prompt, command)  # raises when longer than llm.max_positions
    w.set_string_array(KEY + "cameras", cfg.cameras)
    w.set_i64_array(KEY + "input_size", (cfg.input_size, cfg.input_size))
    w.set_f32_array(KEY + "image_mean", cfg.image_mean)
    w.set_f32_array(KEY + "image_std", cfg.image_std)
    w.set_i64(KEY + "vision.patch_size", cfg.patch_size)
    w.set_i64(KEY + "vision.dim", cfg.vision_dim)
    w.set_i64(KEY + "vision.heads", cfg.vision_heads)
    w.set_i64(KEY + "vision.mlp_dim", cfg.vision_mlp_dim)
    w.set_i64(KEY + "vision.layers", cfg.vision_layers)
    w.set_i64(KEY + "vision.tower_layers", cfg.vision_tower_layers)
    w.set_f32(KEY + "vision.norm_eps", cfg.vision_norm_eps)
    if vision_layout != layouts.GEMM_F32_NR16:  # absent: float32 (files stay as they were)
        w.set_string(KEY + "vision.linear_weights", vision_layout)
    w.set_i64(KEY + "adapter.hidden", cfg.adapter_hidden)
    w.set_i64(KEY + "adapter.tokens", cfg.adapter_tokens)
    w.set_i64(KEY + "projector.hidden", cfg.projector_hidden)
    w.set_i64(KEY + "llm.layers", cfg.llm_layers)
    w.set_i64(KEY + "llm.dim", cfg.llm_dim)
    w.set_i64(KEY + "llm.heads", cfg.llm_heads)
    w.set_i64(KEY + "llm.kv_heads", cfg.llm_kv_heads)
    w.set_i64(KEY + "llm.ffn_dim", cfg.llm_ffn_dim)
    w.set_i64(KEY + "llm.vocab_size", cfg.vocab_size)
    w.set_f32(KEY + "llm.rms_norm_eps", cfg.rms_norm_eps)
    w.set_f32(KEY + "llm.rope_theta", cfg.rope_theta)
    w.set_i64(KEY + "llm.max_positions", cfg.llm_max_positions)
    w.set_string(KEY + "llm.attn_weights", attn_layout)
    w.set_string(KEY + "llm.ffn_weights", ffn_layout)
    w.set_i64(KEY + "action_queries", cfg.action_queries)
    w.set_i64(KEY + "waypoint.hidden", cfg.waypoint_hidden)
    w.set_i64(KEY + "prompt.bos_id", prompt.bos_id)
    w.set_i64_array(KEY + "prompt.prefix_ids", prompt.prefix_ids)
    for c in cfg.cameras:
        w.set_i64_array(KEY + "prompt.view_tag_ids." + c, prompt.view_tag_ids[c])
    for c in COMMANDS:
        w.set_i64_array(KEY + "prompt.command_ids." + c, prompt.command_ids[c])
    w.set_string(KEY + "prompt.source", prompt.source)
    w.set_string(KEY + "weights_source", weights_source)


def max_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def add_tensors(w, tensors, progress=None, label="VLA"):
    """Adds the tensors to the writer, each produced when written, reporting progress every 5%
    of the parameters (elapsed time and peak RSS)."""
    total = max(sum(t.parameters for t in tensors), 1)
    state = {"done": 0, "shown": 0.0, "t0": None}
    for t in tensors:
        def produce(t=t):
            if state["t0"] is None:
                state["t0"] = time.time()
            data = t.produce()
            state["done"] += t.parameters
            frac = state["done"] / total
            if progress and (frac >= state["shown"] + 0.05 or state["done"] == total):
                state["shown"] = frac
                progress(f"[{label} {100 * frac:5.1f}%] {state['done'] / 1e6:9.1f} M of "
                         f"{total / 1e6:.1f} M parameters, {time.time() - state['t0']:6.1f} s, "
                         f"peak RSS {max_rss_mb():7.0f} MB  {t.name}")
            return data
        w.add_tensor(t.name, produce, layout=t.layout, shape=t.shape, dtype=t.dtype,
                     nbytes=t.nbytes)


def layouts_from_args(llm_weights, attn_weights=None):
    """(attention layout, FFN layout) from the --llm-weights / --attn-weights choices."""
    ffn = WEIGHT_CHOICES[llm_weights]
    return WEIGHT_CHOICES[attn_weights or llm_weights], ffn


def export_vla(cfg, out_path, source, prompt, attn_layout, ffn_layout, seed, progress=None,
               vision_layout=layouts.GEMM_F32_NR16):
    """A file holding only the VLA branch (plus the rig): the runtime can run it but not score
    its trajectory, which needs the E2E branch (export.export_model writes both)."""
    from dvr_model.export import export_model
    return export_model(cfg.name, ("vla",), seed, out_path, source, prompt, attn_layout,
                        ffn_layout, progress, vision_layout=vision_layout)


def add_arguments(p):
    from dvr_model.reference.vla_config import CONFIG_NAMES
    p.add_argument("--config", required=True, choices=CONFIG_NAMES)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--llm-weights", choices=sorted(WEIGHT_CHOICES), default="q4_0",
                   help="quantisation of the LLM linears (default q4_0)")
    p.add_argument("--attn-weights", choices=sorted(WEIGHT_CHOICES),
                   help="quantisation of the attention linears (default: --llm-weights)")
    p.add_argument("--vision-weights", choices=sorted(VISION_CHOICES), default="f32",
                   help="the CLIP encoder linears: f32 (default) or q8_0 (8-bit blocks, run on "
                        "8-bit activations)")
    p.add_argument("--tokenizer", help="LLaMA tokenizer.model: encode the prompt with it "
                                       "(needs python3-sentencepiece); default: synthetic ids")
    p.add_argument("--prompt-file", help="the prompt pieces as text, one '<piece>: <text>' a "
                                         "line (weights/VLA.md); needs --tokenizer")
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")


def prompt_from_args(cfg, a):
    from dvr_model.reference.vla_config import synthetic_prompt, tokenized_prompt
    if a.prompt_file and not a.tokenizer:
        raise ValueError("--prompt-file needs --tokenizer: the texts are encoded with it")
    return (tokenized_prompt(cfg, a.tokenizer, a.prompt_file) if a.tokenizer
            else synthetic_prompt(cfg))


def main(args):
    import argparse
    p = argparse.ArgumentParser(prog="scripts/dvr-model export-vla",
                                description="Export the VLA branch with seeded weights.")
    add_arguments(p)
    a = p.parse_args(args)
    cfg = vla_config(a.config)
    attn, ffn = layouts_from_args(a.llm_weights, a.attn_weights)
    export_vla(cfg, a.out, SeededWeights(cfg, a.seed), prompt_from_args(cfg, a), attn, ffn,
               a.seed, None if a.quiet else lambda m: print(m, file=sys.stderr, flush=True),
               vision_layout=VISION_CHOICES[a.vision_weights])
    return 0
