"""Exports the E2E reference (seeded weights) as a model file (weights/E2E.md, FORMAT.md).

BatchNorm is folded into the preceding convolution (w' = w * g / sqrt(var + eps),
b' = beta - mean * g / sqrt(var + eps), in double precision, rounded once to f32); Linear weights
are packed as gemm_f32_nr16, convolution weights as conv2d_f32 (dvr_model.layouts); everything
else is row-major f32. Tensors are produced one at a time while the file is written.

    scripts/dvr-model export-e2e --config tiny --seed 1 --out model.dvr
"""

import sys
import time

import numpy as np
import torch.nn as nn

from dvr_model import layouts
from dvr_model.gguf import MAX_TENSOR_NAME_BYTES, ModelWriter
from dvr_model.reference import e2e
from dvr_model.reference.config import config as get_config

PREFIX = "e2e."


def set_metadata(w, cfg, seed, vocab_source):
    """Every hyper-parameter of E2E.md, in the page's order."""
    k = "diffvla_pp."
    w.set_string("general.name", f"DiffVLA++ E2E branch ({cfg.name}, seed {seed})")
    w.set_string("general.description",
                 "seeded random weights from the PyTorch reference (dvr_model.rng), not a trained "
                 "model")
    w.set_string(k + "graph", "diffvla_pp")
    w.set_string(k + "config", cfg.name)
    w.set_i64(k + "seed", seed)
    w.set_string_array(k + "cameras.names", [c.name for c in cfg.rig])
    w.set_i64_array(k + "cameras.image_size", [v for c in cfg.rig for v in (c.width, c.height)])
    w.set_f32_array(k + "cameras.intrinsics", np.concatenate([c.intrinsics.reshape(-1)
                                                              for c in cfg.rig]))
    w.set_f32_array(k + "cameras.rotation_c2e", np.concatenate([c.rotation_c2e.reshape(-1)
                                                                for c in cfg.rig]))
    w.set_f32_array(k + "cameras.translation_c2e",
                    np.concatenate([c.translation_c2e for c in cfg.rig]))
    e = k + "e2e."
    w.set_string_array(e + "cameras", cfg.e2e_cameras)
    w.set_i64_array(e + "input_size", cfg.input_size)
    w.set_f32_array(e + "image_mean", cfg.image_mean)
    w.set_f32_array(e + "image_std", cfg.image_std)
    w.set_i64(e + "dim", cfg.dim)
    for key in ("stem_channels", "stem_strides", "stage_channels", "stage_out_channels",
                "stage_layers", "stage_blocks", "stage_downsample", "out_stages"):
        w.set_i64_array(e + "backbone." + key, getattr(cfg, key))
    w.set_i64_array(e + "bev.size", cfg.bev_size)
    w.set_f32(e + "bev.extent_m", cfg.bev_extent_m)
    w.set_i64(e + "encoder.layers", cfg.encoder_layers)
    w.set_i64(e + "encoder.heads", cfg.encoder_heads)
    w.set_i64(e + "encoder.self_points", cfg.encoder_self_points)
    w.set_i64(e + "encoder.cross_points", cfg.encoder_cross_points)
    w.set_f32_array(e + "encoder.pillar_z_m", cfg.pillar_z_m)
    w.set_i64(e + "encoder.ffn_dim", cfg.encoder_ffn_dim)
    w.set_i64(e + "agents.queries", cfg.agent_queries)
    w.set_i64(e + "agents.layers", cfg.agent_layers)
    w.set_i64(e + "agents.heads", cfg.agent_heads)
    w.set_i64(e + "agents.points", cfg.agent_points)
    w.set_i64(e + "agents.ffn_dim", cfg.agent_ffn_dim)
    w.set_i64(e + "seg.classes", cfg.seg_classes)
    w.set_i64(e + "plan.vocab_size", cfg.vocab_size)
    w.set_i64(e + "plan.heads", cfg.plan_heads)
    w.set_i64(e + "plan.ffn_dim", cfg.plan_ffn_dim)
    w.set_string(e + "plan.vocab_source", vocab_source)
    w.set_string_array(e + "scorer.metrics", cfg.metrics)
    w.set_f32_array(e + "scorer.weights", cfg.ranking_weights)
    w.set_i64_array(e + "drivable.input_size", cfg.drivable_input_size)
    w.set_i64_array(e + "drivable.channels", cfg.drivable_channels)
    w.set_string(e + "drivable.camera", cfg.drivable_camera)
    w.set_f32(e + "filter.ground_z_m", cfg.ground_z_m)
    w.set_i64(e + "topk", cfg.topk)


def batch_norm_affine(bn):
    """(scale, shift) of BatchNorm in eval mode, in double: y = x * scale + shift."""
    g = bn.weight.detach().double().numpy()
    beta = bn.bias.detach().double().numpy()
    mean = bn.running_mean.detach().double().numpy()
    var = bn.running_var.detach().double().numpy()
    scale = g / np.sqrt(var + bn.eps)
    return scale, beta - mean * scale


def fold_batch_norm(conv_weight, bn):
    """(w', b') of a bias-free convolution followed by BatchNorm in eval mode, f32."""
    scale, shift = batch_norm_affine(bn)
    w = conv_weight.detach().double().numpy()
    return (w * scale[:, None, None, None]).astype(np.float32), shift.astype(np.float32)


class FileTensor:
    """A tensor of the file: its name, layout, logical shape, byte size and a producer."""

    def __init__(self, name, layout, shape, nbytes, produce, parameters):
        self.name, self.layout, self.shape = name, layout, tuple(int(d) for d in shape)
        self.nbytes, self.produce, self.parameters = int(nbytes), produce, int(parameters)


def _f32(t):
    return t.detach().numpy().astype(np.float32, copy=False)


def _row_major(name, t):
    shape = tuple(t.shape)
    return FileTensor(name, "row_major", shape, 4 * int(np.prod(shape, dtype=np.int64)),
                      lambda: _f32(t), int(np.prod(shape, dtype=np.int64)))


def _conv_tensors(name, weight_fn, bias_fn, conv):
    cout, cig, kh, kw = conv.weight.shape
    n = layouts.conv2d_f32_packed_size(cig * conv.groups, cout, kh, kw, conv.groups)
    yield FileTensor(name + ".weight", layouts.CONV2D_F32, (cout, cig, kh, kw), 4 * n,
                     lambda: layouts.conv2d_f32(weight_fn(), conv.groups), conv.weight.numel())
    yield FileTensor(name + ".bias", "row_major", (cout,), 4 * cout, bias_fn, cout)


def file_tensors(model):
    """Every tensor the file holds, in state-dict order (weights/E2E.md names)."""

    def walk(mod, path):
        if isinstance(mod, e2e.ConvBNReLU):
            yield from _conv_tensors(
                PREFIX + path, lambda: fold_batch_norm(mod.conv.weight, mod.bn)[0],
                lambda: batch_norm_affine(mod.bn)[1].astype(np.float32), mod.conv)
            return
        prefix = PREFIX + path + "." if path else PREFIX
        if isinstance(mod, nn.Conv2d):
            yield from _conv_tensors(prefix[:-1], lambda: _f32(mod.weight),
                                     lambda: _f32(mod.bias), mod)
            return
        if isinstance(mod, nn.Linear):
            n, k = mod.weight.shape
            yield FileTensor(prefix + "weight", layouts.GEMM_F32_NR16, (n, k),
                             4 * layouts.gemm_f32_packed_size(k, n),
                             lambda: layouts.gemm_f32_nr16(_f32(mod.weight)), n * k)
            yield _row_major(prefix + "bias", mod.bias)
            return
        for pname, p in mod.named_parameters(recurse=False):
            yield _row_major(prefix + pname, p)
        for bname, b in mod.named_buffers(recurse=False):
            if bname in mod._non_persistent_buffers_set:
                continue
            yield _row_major(prefix + bname, b)
        for cname, child in mod.named_children():
            yield from walk(child, path + "." + cname if path else cname)

    return list(walk(model, ""))


def export(cfg, seed, out_path, progress=None):
    """Builds the reference for cfg + seed and writes the model file. Returns the model."""
    say = progress or (lambda msg: None)
    t0 = time.time()
    model = e2e.build(cfg, seed, progress=say)
    say(f"built {cfg.name} (seed {seed}) in {time.time() - t0:.1f} s")
    w = ModelWriter()
    set_metadata(w, cfg, seed, model.vocab_source)
    tensors = file_tensors(model)
    total = sum(t.parameters for t in tensors)
    done = [0, 0.0]
    for t in tensors:
        if len(t.name.encode()) > MAX_TENSOR_NAME_BYTES:
            raise ValueError(f"tensor name '{t.name}' is longer than {MAX_TENSOR_NAME_BYTES} bytes")

        def produce(t=t):
            data = t.produce()
            done[0] += t.parameters
            if progress and (done[0] / total >= done[1] + 0.05 or done[0] == total):
                done[1] = done[0] / total
                say(f"[{100 * done[0] / total:5.1f}%] {done[0] / 1e6:8.2f} M of {total / 1e6:.2f} "
                    f"M parameters  {t.name}")
            return data
        w.add_tensor(t.name, produce, layout=t.layout, shape=t.shape, dtype="f32",
                     nbytes=t.nbytes)
    w.write(out_path)
    say(f"wrote {out_path}: {len(tensors)} tensors, {total / 1e6:.2f} M parameters, "
        f"{time.time() - t0:.1f} s")
    return model


def main(args):
    import argparse
    import torch
    p = argparse.ArgumentParser(prog="scripts/dvr-model export-e2e",
                                description="Export the E2E branch with seeded weights.")
    p.add_argument("--config", required=True, choices=("tiny", "medium", "full"))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(args)
    torch.set_num_threads(2)
    export(get_config(a.config), a.seed, a.out,
           progress=None if a.quiet else lambda m: print(m, file=sys.stderr, flush=True))
    return 0
