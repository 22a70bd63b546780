"""The VLA branch's parameters by their Hugging Face names (weights/VLA.md), the seeded
initialisation of each, and weight sources the exporter reads rows from.

Parameter names are those of CLIPVisionModel (`vision_model.*`), LlavaForConditionalGeneration's
projector (`multi_modal_projector.*`) and LlamaForCausalLM (`model.*`); the driving adapter, the
action queries and the waypoint head have the project's own names. Each parameter's seeded values
are the dvr_model.rng stream named "vla." + its name, uniform in its init range, so a tensor (or
any range of its rows) can be generated on its own, in any order, without building the model.

Standard library and numpy only.
"""

import dataclasses
import math

import numpy as np

from dvr_model import rng, safetensors

GAIN = math.sqrt(3.0)  # U(+-sqrt(3) / sqrt(fan_in)) keeps a linear layer's output variance
STREAM_PREFIX = "vla."
_GEN_CHUNK = 1 << 16   # values generated per step (fits the L2 cache)


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str      # Hugging Face / reference state-dict key
    shape: tuple
    lo: float
    hi: float


def _linear(specs, name, n_out, n_in, bias=True, residual_layers=None):
    """Linear weight U(+-g / sqrt(fan_in)), g = sqrt(3), divided by sqrt(2 L) for the two
    residual-branch outputs of each of L pre-norm blocks (keeps the residual stream O(1) over
    depth); bias U(+-1 / sqrt(fan_in))."""
    b = GAIN / math.sqrt(n_in)
    if residual_layers:
        b /= math.sqrt(2.0 * residual_layers)
    specs.append(ParamSpec(name + ".weight", (n_out, n_in), -b, b))
    if bias:
        c = 1.0 / math.sqrt(n_in)
        specs.append(ParamSpec(name + ".bias", (n_out,), -c, c))


def _layer_norm(specs, name, n):
    specs.append(ParamSpec(name + ".weight", (n,), 0.9, 1.1))
    specs.append(ParamSpec(name + ".bias", (n,), -0.1, 0.1))


def param_specs(cfg):
    """Every parameter of the reference: the CLIP tower in full (its last block and
    post_layernorm exist for name compatibility but are not exported)."""
    s = []
    d, p, v = cfg.vision_dim, cfg.patch_size, "vision_model."
    s.append(ParamSpec(v + "embeddings.class_embedding", (d,), -0.5, 0.5))
    b = GAIN / math.sqrt(3 * p * p)
    s.append(ParamSpec(v + "embeddings.patch_embedding.weight", (d, 3, p, p), -b, b))
    s.append(ParamSpec(v + "embeddings.position_embedding.weight", (1 + cfg.patches, d), -0.5, 0.5))
    _layer_norm(s, v + "pre_layrnorm", d)
    L = cfg.vision_tower_layers
    for i in range(L):
        e = f"{v}encoder.layers.{i}."
        for proj in ("k_proj", "v_proj", "q_proj"):
            _linear(s, e + "self_attn." + proj, d, d)
        _linear(s, e + "self_attn.out_proj", d, d, residual_layers=L)
        _layer_norm(s, e + "layer_norm1", d)
        _linear(s, e + "mlp.fc1", cfg.vision_mlp_dim, d)
        _linear(s, e + "mlp.fc2", d, cfg.vision_mlp_dim, residual_layers=L)
        _layer_norm(s, e + "layer_norm2", d)
    _layer_norm(s, v + "post_layernorm", d)
    h, t = cfg.adapter_hidden, cfg.adapter_tokens
    _linear(s, "driving_adapter.fc1", h, cfg.patches)
    _linear(s, "driving_adapter.fc2", h, h)
    _linear(s, "driving_adapter.fc3", t, h)
    _linear(s, "multi_modal_projector.linear_1", cfg.projector_hidden, d)
    _linear(s, "multi_modal_projector.linear_2", cfg.llm_dim, cfg.projector_hidden)
    D, hd, N = cfg.llm_dim, cfg.llm_head_dim, cfg.llm_layers
    s.append(ParamSpec("model.embed_tokens.weight", (cfg.vocab_size, D), -0.5, 0.5))
    for i in range(N):
        e = f"model.layers.{i}."
        _linear(s, e + "self_attn.q_proj", cfg.llm_heads * hd, D, bias=False)
        _linear(s, e + "self_attn.k_proj", cfg.llm_kv_heads * hd, D, bias=False)
        _linear(s, e + "self_attn.v_proj", cfg.llm_kv_heads * hd, D, bias=False)
        _linear(s, e + "self_attn.o_proj", D, cfg.llm_heads * hd, bias=False, residual_layers=N)
        _linear(s, e + "mlp.gate_proj", cfg.llm_ffn_dim, D, bias=False)
        _linear(s, e + "mlp.up_proj", cfg.llm_ffn_dim, D, bias=False)
        _linear(s, e + "mlp.down_proj", D, cfg.llm_ffn_dim, bias=False, residual_layers=N)
        s.append(ParamSpec(e + "input_layernorm.weight", (D,), 0.9, 1.1))
        s.append(ParamSpec(e + "post_attention_layernorm.weight", (D,), 0.9, 1.1))
    s.append(ParamSpec("model.norm.weight", (D,), 0.9, 1.1))
    s.append(ParamSpec("action_queries", (cfg.action_queries, D), -0.5, 0.5))
    _linear(s, "waypoint_head.fc1", cfg.waypoint_hidden, D)
    _linear(s, "waypoint_head.fc2", 3, cfg.waypoint_hidden)
    return s


def uniform_into(out, seed, name, lo, hi, start=0):
    """Fills the float32 array `out` with elements start, start + 1, ... of rng.uniform(seed,
    name, ..., lo, hi) (the same values, generated in cache-sized steps)."""
    flat = out.reshape(-1)
    n = flat.shape[0]
    key, start = rng.stream_key(seed, name), int(start)
    step = min(_GEN_CHUNK, max(n, 1))
    ones = np.arange(1, step + 1, dtype=np.uint64)
    z, tmp, f = np.empty(step, np.uint64), np.empty(step, np.uint64), np.empty(step, np.float64)
    gamma = np.uint64(rng.GAMMA)
    lo, hi = float(lo), float(hi)
    with np.errstate(over="ignore"):
        for s in range(0, n, step):
            m = min(step, n - s)
            zz, tt, ff = z[:m], tmp[:m], f[:m]
            np.multiply(ones[:m], gamma, out=zz)        # (i + 1) GAMMA = (j + 1) GAMMA + ...
            zz += np.uint64(((start + s) * rng.GAMMA + key) & rng.MASK64)
            rng._mix64_inplace(zz, tt)
            zz >>= np.uint64(40)
            np.multiply(zz, 2.0 ** -24, out=ff)
            ff *= hi - lo
            ff += lo
            flat[s:s + m] = ff
    return out


class SeededWeights:
    """The seeded parameters of a config, generated on request (rows of any parameter)."""

    def __init__(self, cfg, seed):
        self.cfg, self.seed = cfg, int(seed)
        self.specs = {p.name: p for p in param_specs(cfg)}
        self.description = f"seeded (dvr_model.rng, seed {self.seed})"

    def shape(self, name):
        return self.specs[name].shape

    def rows(self, name, r0=0, r1=None):
        p = self.specs[name]
        r1 = p.shape[0] if r1 is None else r1
        inner = int(np.prod(p.shape[1:], dtype=np.int64))
        out = np.empty((r1 - r0,) + tuple(p.shape[1:]), dtype=np.float32)
        return uniform_into(out, self.seed, STREAM_PREFIX + name, p.lo, p.hi, start=r0 * inner)


class ArrayWeights:
    """Weights held as arrays (numpy, mapped safetensors views, state-dict tensors converted with
    .numpy()) under their Hugging Face names; rows are converted to float32 when read.
    `fallback` supplies names the arrays lack (e.g. the project's own heads) when given."""

    def __init__(self, arrays, description, fallback=None):
        self.arrays, self.description, self.fallback = arrays, description, fallback

    def has(self, name):
        return name in self.arrays

    def shape(self, name):
        if name in self.arrays:
            return tuple(self.arrays[name].shape)
        if self.fallback is not None:
            return self.fallback.shape(name)
        raise KeyError(f"weight '{name}' is missing")

    def rows(self, name, r0=0, r1=None):
        if name not in self.arrays:
            if self.fallback is None:
                raise KeyError(f"weight '{name}' is missing")
            return self.fallback.rows(name, r0, r1)
        a = self.arrays[name]
        a = a[r0:r1] if a.ndim else a
        return to_float32(a)


def to_float32(a):
    """float32 copy of a float array or of a safetensors.BF16 (widened exactly)."""
    if isinstance(a, safetensors.BF16):
        return a.to_float32()
    return np.array(a, dtype=np.float32)
