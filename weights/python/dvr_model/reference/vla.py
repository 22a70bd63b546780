"""The VLA branch of DiffVLA++ as PyTorch modules: the semantic oracle of weights/VLA.md.

CLIP ViT (features of the second-to-last block, class token dropped) -> driving vision adapter
over the token axis -> LLaVA-1.5 projector -> LLaMA decoder over [BOS, prompt, per view: tag +
visual tokens, command, action queries] (one causal prefill pass) -> waypoint head at the action
queries -> 8 poses. Parameter names and shapes are Hugging Face's (CLIPVisionModel,
LlavaForConditionalGeneration's multi_modal_projector, LlamaForCausalLM), so a real state dict
loads with load_state_dict; the adapter, the action queries and the waypoint head are the
project's own (vla_weights.param_specs lists every parameter).

Only configs that fit in memory are built as modules (tiny, medium); the full-size model is
exported tensor by tensor (export_vla.py) and never instantiated.

    model = build(vla_config("tiny"), seed=1)
    out = model.run(images, ego_status, synthetic_prompt(model.cfg))
"""

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from dvr_model import qlayouts, vla_weights
from dvr_model.reference import e2e
from dvr_model.reference.e2e import preprocess
from dvr_model.reference.vla_config import (ACTION_QUERY, TEXT, VISUAL, VLAConfig, command_of,
                                            sequence_layout)


class Linear(e2e.Linear):
    """nn.Linear as the E2E reference computes it (a 1x1 convolution through oneDNN, since
    Debian's torch has only the generic BLAS), with the operands swapped when the weight has more
    rows than the input: the weight [N, K] is then the convolution's channels-last image (no copy)
    and the input rows its filters, so oneDNN never reorders the large weight (5x faster for the
    LLM's linears at a few hundred tokens). The same products and sums either way."""

    def forward(self, x):
        lead, k, n = x.shape[:-1], self.in_features, self.out_features
        rows = x.reshape(-1, k)
        if rows.shape[0] >= n:
            return super().forward(x)
        image = self.weight.reshape(1, n, 1, k).permute(0, 3, 1, 2)
        y = F.conv2d(image, rows[:, :, None, None]).permute(0, 2, 3, 1).reshape(n, -1).t()
        if self.bias is not None:
            y = y + self.bias
        return y.reshape(*lead, n)


def quick_gelu(x):
    return x * torch.sigmoid(1.702 * x)


def gelu(x):
    return F.gelu(x)  # erf form


def attention(q, k, v, causal):
    """q, k, v [H, T, dh] -> [H, T, dh], softmax(q k^T / sqrt(dh) (+ causal mask)) v."""
    s = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(q.shape[-1]))
    if causal:
        t = q.shape[-2]
        mask = torch.triu(torch.ones(t, t, dtype=torch.bool), diagonal=1)
        s = s.masked_fill(mask, float("-inf"))
    return torch.matmul(torch.softmax(s, dim=-1), v)


# ----------------------------------------------------------------------------------------------
# CLIP vision tower (Hugging Face CLIPVisionTransformer names)


class CLIPAttention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads = heads
        self.k_proj, self.v_proj = Linear(d, d), Linear(d, d)
        self.q_proj, self.out_proj = Linear(d, d), Linear(d, d)

    def forward(self, x):
        """x [N, T, d] -> [N, T, d]."""
        n, t, d = x.shape
        h = self.heads

        def heads(y):
            return y.view(n, t, h, d // h).transpose(1, 2)
        o = attention(heads(self.q_proj(x)), heads(self.k_proj(x)), heads(self.v_proj(x)), False)
        return self.out_proj(o.transpose(1, 2).reshape(n, t, d))


class CLIPMLP(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        self.fc1, self.fc2 = Linear(d, hidden), Linear(hidden, d)

    def forward(self, x):
        return self.fc2(quick_gelu(self.fc1(x)))


class CLIPEncoderLayer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d, eps = cfg.vision_dim, cfg.vision_norm_eps
        self.self_attn = CLIPAttention(d, cfg.vision_heads)
        self.layer_norm1 = nn.LayerNorm(d, eps=eps)
        self.mlp = CLIPMLP(d, cfg.vision_mlp_dim)
        self.layer_norm2 = nn.LayerNorm(d, eps=eps)

    def forward(self, x):
        x = x + self.self_attn(self.layer_norm1(x))
        return x + self.mlp(self.layer_norm2(x))


class CLIPEmbeddings(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.vision_dim
        self.class_embedding = nn.Parameter(torch.zeros(d))
        self.patch_embedding = nn.Conv2d(3, d, cfg.patch_size, cfg.patch_size, bias=False)
        self.position_embedding = nn.Embedding(1 + cfg.patches, d)

    def forward(self, pixels):
        """pixels [N, 3, S, S] -> [N, 1 + patches, d] (class token first, patches row-major)."""
        p = self.patch_embedding(pixels).flatten(2).transpose(1, 2)
        cls = self.class_embedding.expand(p.shape[0], 1, -1)
        return torch.cat([cls, p], dim=1) + self.position_embedding.weight[None]


class CLIPVisionTransformer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.vision_dim
        self.run_layers = cfg.vision_layers
        self.embeddings = CLIPEmbeddings(cfg)
        self.pre_layrnorm = nn.LayerNorm(d, eps=cfg.vision_norm_eps)
        self.encoder = nn.Module()
        self.encoder.layers = nn.ModuleList(CLIPEncoderLayer(cfg)
                                            for _ in range(cfg.vision_tower_layers))
        self.post_layernorm = nn.LayerNorm(d, eps=cfg.vision_norm_eps)  # unused (LLaVA too)

    def features(self, pixels):
        """LLaVA's image features: hidden_states[-2] without the class token, [N, patches, d]."""
        x = self.pre_layrnorm(self.embeddings(pixels))
        for layer in self.encoder.layers[:self.run_layers]:
            x = layer(x)
        return x[:, 1:]


# ----------------------------------------------------------------------------------------------
# Driving vision adapter and LLaVA projector


class DrivingAdapter(nn.Module):
    """Per view, over the token axis: [T, d] -> transpose [d, T] -> fc1 T->h, GELU, fc2 h->h, GELU,
    fc3 h->t -> transpose back [t, d]."""

    def __init__(self, cfg):
        super().__init__()
        h = cfg.adapter_hidden
        self.fc1 = Linear(cfg.patches, h)
        self.fc2 = Linear(h, h)
        self.fc3 = Linear(h, cfg.adapter_tokens)

    def forward(self, f):
        x = f.transpose(1, 2)
        x = self.fc3(gelu(self.fc2(gelu(self.fc1(x)))))
        return x.transpose(1, 2)


class MultiModalProjector(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.linear_1 = Linear(cfg.vision_dim, cfg.projector_hidden)
        self.linear_2 = Linear(cfg.projector_hidden, cfg.llm_dim)

    def forward(self, x):
        return self.linear_2(gelu(self.linear_1(x)))


# ----------------------------------------------------------------------------------------------
# LLaMA decoder (Hugging Face LlamaModel names)


def rope_tables(positions, head_dim, theta):
    """cos, sin float32 [positions, head_dim / 2] as kernels/elementwise/rope.h builds them:
    angle(p, i) = p * theta^(-2i / head_dim), the inverse frequency exp(-(2i / head_dim) ln theta),
    the product and cos/sin in double precision, rounded once to float32."""
    half = head_dim // 2
    inv_freq = np.exp(-(2.0 * np.arange(half, dtype=np.float64) / head_dim) * math.log(theta))
    angle = np.arange(positions, dtype=np.float64)[:, None] * inv_freq[None, :]
    return np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)


def apply_rope(x, cos, sin):
    """x [H, T, dh]; cos, sin [T, dh / 2]: the rotate-half rotation of pairs (i, i + dh/2)."""
    half = x.shape[-1] // 2
    x1, x2 = x[..., :half], x[..., half:]
    return torch.cat([x1 * cos - x2 * sin, x2 * cos + x1 * sin], dim=-1)


class LlamaRMSNorm(nn.Module):
    def __init__(self, d, eps):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(d))
        self.eps = eps

    def forward(self, x):
        return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + self.eps) * self.weight


class LlamaAttention(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d, hd = cfg.llm_dim, cfg.llm_head_dim
        self.heads, self.kv_heads, self.head_dim = cfg.llm_heads, cfg.llm_kv_heads, hd
        self.q_proj = Linear(d, cfg.llm_heads * hd, bias=False)
        self.k_proj = Linear(d, cfg.llm_kv_heads * hd, bias=False)
        self.v_proj = Linear(d, cfg.llm_kv_heads * hd, bias=False)
        self.o_proj = Linear(cfg.llm_heads * hd, d, bias=False)

    def forward(self, x, cos, sin):
        t, hd = x.shape[0], self.head_dim
        q = self.q_proj(x).view(t, self.heads, hd).transpose(0, 1)
        k = self.k_proj(x).view(t, self.kv_heads, hd).transpose(0, 1)
        v = self.v_proj(x).view(t, self.kv_heads, hd).transpose(0, 1)
        q, k = apply_rope(q, cos, sin), apply_rope(k, cos, sin)
        group = self.heads // self.kv_heads
        k, v = k.repeat_interleave(group, dim=0), v.repeat_interleave(group, dim=0)
        o = attention(q, k, v, causal=True)
        return self.o_proj(o.transpose(0, 1).reshape(t, self.heads * hd))


class LlamaMLP(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d, f = cfg.llm_dim, cfg.llm_ffn_dim
        self.gate_proj, self.up_proj = Linear(d, f, bias=False), Linear(d, f, bias=False)
        self.down_proj = Linear(f, d, bias=False)

    def forward(self, x):
        return self.down_proj(F.silu(self.gate_proj(x)) * self.up_proj(x))


class LlamaDecoderLayer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.self_attn = LlamaAttention(cfg)
        self.mlp = LlamaMLP(cfg)
        self.input_layernorm = LlamaRMSNorm(cfg.llm_dim, cfg.rms_norm_eps)
        self.post_attention_layernorm = LlamaRMSNorm(cfg.llm_dim, cfg.rms_norm_eps)

    def forward(self, x, cos, sin):
        x = x + self.self_attn(self.input_layernorm(x), cos, sin)
        return x + self.mlp(self.post_attention_layernorm(x))


class LlamaModel(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.embed_tokens = nn.Embedding(cfg.vocab_size, cfg.llm_dim)
        self.layers = nn.ModuleList(LlamaDecoderLayer(cfg) for _ in range(cfg.llm_layers))
        self.norm = LlamaRMSNorm(cfg.llm_dim, cfg.rms_norm_eps)

    def forward(self, x, positions, cos_table, sin_table):
        """Input embeddings [L, d] at RoPE positions [L] -> final-norm output [L, d]."""
        cos, sin = cos_table[positions], sin_table[positions]
        for layer in self.layers:
            x = layer(x, cos, sin)
        return self.norm(x)


# ----------------------------------------------------------------------------------------------
# Waypoint head and the branch


class WaypointHead(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.fc1 = Linear(cfg.llm_dim, cfg.waypoint_hidden)
        self.fc2 = Linear(cfg.waypoint_hidden, 3)

    def forward(self, h):
        """h [8, d] -> raw outputs [8, 3] and poses [8, 3] = (x, y, tanh(o_h) pi)."""
        o = self.fc2(gelu(self.fc1(h)))
        return o, torch.cat([o[:, :2], torch.tanh(o[:, 2:]) * math.pi], dim=1)


class VLA(nn.Module):
    def __init__(self, cfg: VLAConfig):
        super().__init__()
        self.cfg = cfg
        self.vision_model = CLIPVisionTransformer(cfg)
        self.driving_adapter = DrivingAdapter(cfg)
        self.multi_modal_projector = MultiModalProjector(cfg)
        self.model = LlamaModel(cfg)
        self.action_queries = nn.Parameter(torch.zeros(cfg.action_queries, cfg.llm_dim))
        self.waypoint_head = WaypointHead(cfg)
        cos, sin = rope_tables(cfg.llm_max_positions, cfg.llm_head_dim, cfg.rope_theta)
        self.rope_cos, self.rope_sin = torch.from_numpy(cos), torch.from_numpy(sin)

    def input_embeddings(self, layout, visual_tokens):
        """The LLM input [L, d]: embed_tokens rows for TEXT, visual_tokens[view * t + j] for
        VISUAL, action_queries[q] for ACTION_QUERY elements."""
        kind = torch.from_numpy(layout.kind.astype(np.int64))
        rows = torch.from_numpy(layout.source_row.astype(np.int64))
        ids = torch.from_numpy(layout.token_ids.astype(np.int64))
        x = torch.zeros(layout.length, self.cfg.llm_dim)
        text, vis, act = kind == TEXT, kind == VISUAL, kind == ACTION_QUERY
        x[text] = self.model.embed_tokens.weight[ids[text]]
        x[vis] = visual_tokens.reshape(-1, self.cfg.llm_dim)[rows[vis]]
        x[act] = self.action_queries[rows[act]]
        return x

    @torch.no_grad()
    def run(self, images, ego_status, prompt, command=None):
        """images: camera name -> u8 [h, w, 3] (any size); ego_status [32]; prompt: Prompt;
        command: overrides the one in ego_status. Returns numpy arrays of every stage."""
        cfg = self.cfg
        command = command or command_of(ego_status)
        s = cfg.input_size
        x_in = torch.cat([preprocess(images[c], (s, s), cfg.image_mean, cfg.image_std)
                          for c in cfg.cameras])
        clip = self.vision_model.features(x_in)
        adapted = self.driving_adapter(clip)
        visual = self.multi_modal_projector(adapted)
        layout = sequence_layout(cfg, prompt, command)
        x = self.input_embeddings(layout, visual)
        positions = torch.from_numpy(layout.positions.astype(np.int64))
        hidden = self.model(x, positions, self.rope_cos, self.rope_sin)
        action_hidden = hidden[torch.from_numpy(layout.action_query_rows())]
        raw, traj = self.waypoint_head(action_hidden)
        return {
            "command": command,
            "layout": layout,
            "input": x_in.permute(0, 2, 3, 1).numpy(),
            "clip_features": clip.numpy(),
            "adapter_out": adapted.numpy(),
            "visual_tokens": visual.numpy(),
            "llm_input": x.numpy(),
            "llm_hidden": hidden.numpy(),
            "action_hidden": action_hidden.numpy(),
            "waypoint_raw": raw.numpy(),
            "traj": traj.numpy(),
        }


# ----------------------------------------------------------------------------------------------
# Seeded weights, quantised LLM weights, scoring through the E2E branch


def init_weights(model, seed):
    """Every parameter from its dvr_model.rng stream "vla." + name (vla_weights.param_specs)."""
    specs = {p.name: p for p in vla_weights.param_specs(model.cfg)}
    params = dict(model.named_parameters())
    if set(specs) != set(params):
        raise RuntimeError(f"parameters and specs differ: {sorted(set(specs) ^ set(params))}")
    for name, p in params.items():
        s = specs[name]
        if tuple(p.shape) != s.shape:
            raise RuntimeError(f"{name}: shape {tuple(p.shape)}, spec {s.shape}")
        with torch.no_grad():
            vla_weights.uniform_into(p.data.numpy(), seed, vla_weights.STREAM_PREFIX + name,
                                     s.lo, s.hi)


def build(cfg, seed):
    if cfg.name == "full":
        raise ValueError("the full-size VLA (7B parameters, 28 GB in float32) is never built as a "
                         "module; export_vla streams it tensor by tensor")
    model = VLA(cfg)
    init_weights(model, seed)
    return model.eval()


ATTN_PROJECTIONS = ("self_attn.q_proj", "self_attn.k_proj", "self_attn.v_proj", "self_attn.o_proj")
FFN_PROJECTIONS = ("mlp.gate_proj", "mlp.up_proj", "mlp.down_proj")


def use_stored_llm_weights(model, attn_layout, ffn_layout):
    """Replaces every LLM linear weight by the weight its quantised file tensor stands for
    (qlayouts.quantise_dequantise), so the reference computes what the runtime does up to the
    activation quantisation. Quantisation is per output row, so quantising q, k, v (gate, up)
    separately gives the same values as quantising the fused file tensor."""
    for layer in model.model.layers:
        for names, layout in ((ATTN_PROJECTIONS, attn_layout), (FFN_PROJECTIONS, ffn_layout)):
            for name in names:
                lin = layer.get_submodule(name)
                w = qlayouts.quantise_dequantise(layout, lin.weight.detach().numpy())
                with torch.no_grad():
                    lin.weight.copy_(torch.from_numpy(w))


VISION_PROJECTIONS = ("self_attn.q_proj", "self_attn.k_proj", "self_attn.v_proj",
                      "self_attn.out_proj", "mlp.fc1", "mlp.fc2")


def vision_linears(model):
    """The CLIP encoder linears the runtime runs (the layers up to the features), in order."""
    for layer in model.vision_model.encoder.layers[:model.vision_model.run_layers]:
        for name in VISION_PROJECTIONS:
            yield layer.get_submodule(name)


def use_stored_vision_weights(model, layout):
    """Replaces every CLIP encoder linear weight by what its file tensor stands for when the
    exporter stored the vision tower's linears quantised (`--vision-weights q8_0`); a no-op for
    gemm_f32_nr16. The biases stay float32."""
    if not layout.startswith("q"):
        return
    for lin in vision_linears(model):
        w = qlayouts.quantise_dequantise(layout, lin.weight.detach().numpy())
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(w))


@torch.no_grad()
def score_with_e2e(e2e_model, e2e_out, traj, ego_status):
    """Scores a trajectory [8, 3] like a vocabulary entry with no offset (E2E.md planning head
    steps 1-4, then the scorer): returns (f^ctx [d], sub-scores [8], ranking score)."""
    cfg = e2e_model.cfg
    rows, cols = cfg.bev_size
    bev = torch.from_numpy(np.ascontiguousarray(e2e_out["bev"])).reshape(rows * cols, cfg.dim)
    bev_nchw = bev.t().reshape(1, cfg.dim, rows, cols)
    b = F.relu(e2e_model.plan.bev_value(bev_nchw))[0]
    agents = torch.from_numpy(np.ascontiguousarray(e2e_out["agent_features"]))
    ego = torch.as_tensor(np.asarray(ego_status, dtype=np.float32))
    poses = torch.from_numpy(np.ascontiguousarray(traj, dtype=np.float32))[None]
    f = e2e_model.plan.embed(poses, ego, b, agents)
    scores, rank = e2e_model.scorer(f)
    return f[0].numpy(), scores[0].numpy(), float(rank[0])


def arbitrate(vla_score, e2e_score):
    """"vla" when the VLA trajectory scores strictly higher, else "e2e" (ties go to E2E)."""
    return "vla" if vla_score > e2e_score else "e2e"
