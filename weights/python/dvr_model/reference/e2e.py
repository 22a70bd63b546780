"""The E2E branch of DiffVLA++ as PyTorch modules: the semantic oracle of weights/E2E.md.

It follows the page operation by operation, in PyTorch's own terms (NCHW convolutions with
BatchNorm in eval mode, `grid_sample` for every bilinear read), so it checks the runtime's kernels
rather than mirroring them. State-dict keys are the file's tensor names without the `e2e.` prefix,
except that each backbone convolution is a `.conv` + `.bn` pair the exporter folds into one.

    model = build(config("tiny"), seed=1)
    out = model.run(images, ego_status)         # images: name -> u8 [h, w, 3] at native size
"""

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from dvr_model import rng
from dvr_model.reference.config import E2EConfig, vocabulary

LN_EPS = 1e-5
BN_EPS = 1e-5
VISIBLE_EPS = 1e-5
# (u, v) given to a pillar anchor behind a camera: far outside the image, so it samples zeros.
BEHIND_CAMERA_UV = -10.0

# Initialisation gains: weights ~ U(+-gain / sqrt(fan_in)). sqrt(3) keeps the second moment of a
# linear layer's output equal to its input's; sqrt(6) does so through a following ReLU (He).
GAIN_LINEAR = math.sqrt(3.0)
GAIN_RELU = math.sqrt(6.0)


class Linear(nn.Linear):
    """nn.Linear computed as a 1x1 convolution over a channels-last view of the input (no copy).
    Same result up to rounding; the reason is speed: Debian's torch multiplies matrices with the
    generic reference BLAS (a few GFLOP/s), while convolutions go through oneDNN."""

    def forward(self, x):
        lead = x.shape[:-1]
        rows = x.reshape(1, -1, 1, self.in_features).permute(0, 3, 1, 2)  # [1, K, M, 1] NHWC
        y = F.conv2d(rows, self.weight[:, :, None, None], self.bias)
        return y.permute(0, 2, 3, 1).reshape(*lead, self.out_features)


def _linear(cin, cout, gain=GAIN_LINEAR, init_bias=None):
    m = Linear(cin, cout)
    m.init_gain, m.init_bias = gain, init_bias
    return m


def _conv(cin, cout, k, stride=1, gain=GAIN_LINEAR, bias=True, init_bias=None):
    m = nn.Conv2d(cin, cout, k, stride, k // 2, bias=bias)
    m.init_gain, m.init_bias = gain, init_bias
    return m


def _embedding(*shape):
    p = nn.Parameter(torch.zeros(*shape))
    p.init_range = (-0.5, 0.5)
    return p


# ----------------------------------------------------------------------------------------------
# Backbone: VoVNet with eSE OSA blocks


class ConvBNReLU(nn.Module):
    def __init__(self, cin, cout, k, stride=1):
        super().__init__()
        self.conv = _conv(cin, cout, k, stride, gain=GAIN_RELU, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=BN_EPS)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


def hsigmoid(t):
    return torch.clamp(t + 3.0, 0.0, 6.0) / 6.0


class OSABlock(nn.Module):
    def __init__(self, cin, channels, out_channels, layers, identity):
        super().__init__()
        self.layers = nn.ModuleList(
            ConvBNReLU(cin if j == 0 else channels, channels, 3) for j in range(layers))
        self.concat = ConvBNReLU(cin + layers * channels, out_channels, 1)
        # eSE gates start mostly open (hsigmoid of about 2.5): a closed-half gate would halve the
        # activations at every block.
        self.ese = _conv(out_channels, out_channels, 1, gain=1.0, init_bias=(2.0, 3.0))
        self.identity = identity

    def forward(self, x):
        ys, y = [x], x
        for layer in self.layers:
            y = layer(y)
            ys.append(y)
        z = self.concat(torch.cat(ys, dim=1))
        z = z * hsigmoid(self.ese(z.mean(dim=(2, 3), keepdim=True)))
        return z + x if self.identity else z


class Stage(nn.Module):
    def __init__(self, cin, channels, out_channels, layers, blocks, downsample):
        super().__init__()
        self.downsample = bool(downsample)
        self.blocks = nn.ModuleList(
            OSABlock(cin if b == 0 else out_channels, channels, out_channels, layers, b > 0)
            for b in range(blocks))

    def forward(self, x):
        if self.downsample:
            x = F.max_pool2d(x, 3, 2, 0, ceil_mode=True)
        for block in self.blocks:
            x = block(x)
        return x


class Backbone(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        chans = (3,) + tuple(cfg.stem_channels)
        self.stem = nn.ModuleList(
            ConvBNReLU(chans[i], chans[i + 1], 3, cfg.stem_strides[i])
            for i in range(len(cfg.stem_channels)))
        cin, stages = chans[-1], []
        for s in range(len(cfg.stage_channels)):
            stages.append(Stage(cin, cfg.stage_channels[s], cfg.stage_out_channels[s],
                                cfg.stage_layers[s], cfg.stage_blocks[s],
                                cfg.stage_downsample[s]))
            cin = cfg.stage_out_channels[s]
        self.stages = nn.ModuleList(stages)
        self.out_stages = tuple(cfg.out_stages)

    def forward(self, x):
        for conv in self.stem:
            x = conv(x)
        outs = []
        for s, stage in enumerate(self.stages):
            x = stage(x)
            if s in self.out_stages:
                outs.append(x)
        return outs


# ----------------------------------------------------------------------------------------------
# Neck


class NeckLevel(nn.Module):
    def __init__(self, cin, d):
        super().__init__()
        self.lateral = _conv(cin, d, 1)
        self.smooth = _conv(d, d, 3)

    def forward(self, x):
        return self.smooth(self.lateral(x))


class Neck(nn.ModuleList):
    def __init__(self, cfg):
        super().__init__(NeckLevel(c, cfg.dim) for c in cfg.level_channels())
        self.level_embed = _embedding(cfg.levels, cfg.dim)
        self.camera_embed = _embedding(len(cfg.e2e_cameras), cfg.dim)

    def forward(self, feats):
        """feats: per level [N, C_l, H_l, W_l] -> the per-camera value maps [N, sum H_l W_l, d]."""
        maps = []
        for l, (level, x) in enumerate(zip(self, feats)):
            f = level(x)
            f = f + self.level_embed[l][None, :, None, None] + self.camera_embed[:, :, None, None]
            maps.append(f.flatten(2).transpose(1, 2))
        return torch.cat(maps, dim=1)


# ----------------------------------------------------------------------------------------------
# Multi-scale deformable attention, grid-sample formulation


def msda(value, shapes, loc, weights, heads):
    """MSDeformAttn's core.

    value   [S, heads * D], S = sum of H_l W_l: each level's map flattened row-major, level after
            level (the runtime's layout);
    loc     [Q, heads, L, P, 2] normalised (u over columns, v over rows) in [0, 1];
    weights [Q, heads, L, P] (already softmaxed).
    Returns [Q, heads * D]. Each level is read with grid_sample(align_corners=False, zeros) at
    grid = 2 * loc - 1, every head as one batch entry."""
    q = loc.shape[0]
    d = value.shape[1] // heads
    out = value.new_zeros(heads, d, q)
    start = 0
    for l, (h, w) in enumerate(shapes):
        v = value[start:start + h * w].view(h, w, heads, d).permute(2, 3, 0, 1)  # [heads, D, h, w]
        start += h * w
        grid = (2.0 * loc[:, :, l] - 1.0).permute(1, 0, 2, 3)                   # [heads, Q, P, 2]
        s = F.grid_sample(v, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        out += (s * weights[:, :, l].permute(1, 0, 2)[:, None]).sum(dim=-1)      # [heads, D, Q]
    return out.permute(2, 0, 1).reshape(q, heads * d)


def bev_sample(bev, xy, extent_m):
    """Bilinear samples of bev [d, R, C] at ego points xy [..., 2] (metres): grid_sample at
    (x / e, y / e), align_corners=False, zeros outside. Returns [..., d]."""
    lead = xy.shape[:-1]
    grid = (xy / extent_m).reshape(1, 1, -1, 2)
    s = F.grid_sample(bev[None], grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return s[0, :, 0].transpose(0, 1).reshape(*lead, bev.shape[0])


class DeformableAttention(nn.Module):
    """Sampling offsets and attention weights from the query, a value projection, MSDA and an
    output projection (the encoder's self-attention and the agent head's cross-attention)."""

    def __init__(self, d, heads, levels, points):
        super().__init__()
        self.heads, self.levels, self.points = heads, levels, points
        # Offsets in pixels of the level: a spread of a couple of pixels around the reference.
        self.sampling_offsets = _linear(d, heads * levels * points * 2,
                                        init_bias=(-2.0, 2.0))
        self.attention_weights = _linear(d, heads * levels * points)
        self.value_proj = _linear(d, d)
        self.output_proj = _linear(d, d)

    def offsets_and_weights(self, qp):
        q = qp.shape[0]
        off = self.sampling_offsets(qp).view(q, self.heads, self.levels, self.points, 2)
        w = self.attention_weights(qp).view(q, self.heads, self.levels * self.points)
        w = w.softmax(dim=-1).view(q, self.heads, self.levels, self.points)
        return off, w

    def forward(self, qp, value_in, ref, shape):
        """Single level of shape (H, W); ref [Q, 2] normalised."""
        off, w = self.offsets_and_weights(qp)
        h, wd = shape
        loc = ref[:, None, None, None, :] + off / off.new_tensor([wd, h])
        return self.output_proj(msda(self.value_proj(value_in), [shape], loc, w, self.heads))


class SpatialCrossAttention(DeformableAttention):
    def forward(self, qp, values, shapes, ref_cam, seen):
        """values [N, S, d] (neck maps per camera); ref_cam [N, Q, Z, 2]; seen [N, Q] bool."""
        off, w = self.offsets_and_weights(qp)
        wh = off.new_tensor([[w_, h_] for h_, w_ in shapes])                     # [L, 2]
        off = off / wh[None, None, :, None, :]
        anchors = ref_cam.shape[2]
        point_anchor = torch.arange(self.points) % anchors
        total = qp.new_zeros(qp.shape[0], qp.shape[1])
        for n in range(values.shape[0]):
            idx = torch.nonzero(seen[n]).flatten()
            if idx.numel() == 0:
                continue
            ref = ref_cam[n, idx][:, point_anchor]                                 # [q, P, 2]
            loc = ref[:, None, None] + off[idx]                                    # [q, H, L, P, 2]
            v = self.value_proj(values[n])
            total[idx] += msda(v, shapes, loc, w[idx], self.heads)
        count = seen.sum(dim=0).to(qp.dtype)
        s = torch.where(count[:, None] > 0, total / count.clamp(min=1.0)[:, None],
                        torch.zeros_like(total))
        return self.output_proj(s)


class MLP(nn.Module):
    """fc1, ReLU, fc2: the page's MLPs and FFNs."""

    def __init__(self, cin, hidden, cout, gain_in=GAIN_RELU, gain_out=GAIN_LINEAR):
        super().__init__()
        self.fc1 = _linear(cin, hidden, gain=gain_in)
        self.fc2 = _linear(hidden, cout, gain=gain_out)

    def forward(self, x):
        return self.fc2(F.relu(self.fc1(x)))


class EncoderLayer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.dim
        self.self_attn = DeformableAttention(d, cfg.encoder_heads, 1, cfg.encoder_self_points)
        self.norm1 = nn.LayerNorm(d, eps=LN_EPS)
        self.cross_attn = SpatialCrossAttention(d, cfg.encoder_heads, cfg.levels,
                                                cfg.encoder_cross_points)
        self.norm2 = nn.LayerNorm(d, eps=LN_EPS)
        self.ffn = MLP(d, cfg.encoder_ffn_dim, d)
        self.norm3 = nn.LayerNorm(d, eps=LN_EPS)

    def forward(self, x, pos, bev_ref, bev_shape, values, level_shapes, ref_cam, seen):
        qp = x + pos
        x = self.norm1(x + self.self_attn(qp, x, bev_ref, bev_shape))
        qp = x + pos
        x = self.norm2(x + self.cross_attn(qp, values, level_shapes, ref_cam, seen))
        return self.norm3(x + self.ffn(x))


class BevQueries(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        cells = cfg.bev_size[0] * cfg.bev_size[1]
        self.queries = _embedding(cells, cfg.dim)
        self.pos = _embedding(cells, cfg.dim)


# ----------------------------------------------------------------------------------------------
# Heads


class MultiHeadAttention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads = heads
        self.q_proj, self.k_proj = _linear(d, d), _linear(d, d)
        self.v_proj, self.out_proj = _linear(d, d), _linear(d, d)

    def forward(self, q, k, v):
        h, d = self.heads, q.shape[1] // self.heads
        qh = self.q_proj(q).view(-1, h, d).transpose(0, 1)                # [h, Lq, d]
        kh = self.k_proj(k).view(-1, h, d).transpose(0, 1)
        vh = self.v_proj(v).view(-1, h, d).transpose(0, 1)
        a = torch.softmax(qh @ kh.transpose(1, 2) / math.sqrt(d), dim=-1)
        return self.out_proj((a @ vh).transpose(0, 1).reshape(q.shape[0], h * d))


class AgentLayer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.dim
        self.self_attn = MultiHeadAttention(d, cfg.agent_heads)
        self.norm1 = nn.LayerNorm(d, eps=LN_EPS)
        self.cross_attn = DeformableAttention(d, cfg.agent_heads, 1, cfg.agent_points)
        self.norm2 = nn.LayerNorm(d, eps=LN_EPS)
        self.ffn = MLP(d, cfg.agent_ffn_dim, d)
        self.norm3 = nn.LayerNorm(d, eps=LN_EPS)

    def forward(self, x, query_pos, ref, bev_flat, bev_shape):
        qk = x + query_pos
        x = self.norm1(x + self.self_attn(qk, qk, x))
        x = self.norm2(x + self.cross_attn(x + query_pos, bev_flat, ref, bev_shape))
        return self.norm3(x + self.ffn(x))


class AgentHead(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.dim
        self.query = _embedding(cfg.agent_queries, d)
        self.query_pos = _embedding(cfg.agent_queries, d)
        # Reference points spread over the map: sigmoid of a logit in about +-2.
        self.ref_point = _linear(d, 2, init_bias=(-2.0, 2.0))
        self.layers = nn.ModuleList(AgentLayer(cfg) for _ in range(cfg.agent_layers))
        self.box = MLP(d, d, 5)
        self.validity = _linear(d, 1)

    def forward(self, bev_flat, bev_shape):
        ref = torch.sigmoid(self.ref_point(self.query_pos))
        x = self.query
        for layer in self.layers:
            x = layer(x, self.query_pos, ref, bev_flat, bev_shape)
        return self.box(x), self.validity(x), x


class SegHead(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.conv1 = _conv(cfg.dim, cfg.dim, 3, gain=GAIN_RELU)
        self.conv2 = _conv(cfg.dim, cfg.seg_classes, 1)

    def forward(self, bev_nchw):
        return self.conv2(F.relu(self.conv1(bev_nchw)))


class PlanHead(nn.Module):
    def __init__(self, cfg, vocab):
        super().__init__()
        d = cfg.dim
        self.extent_m = cfg.bev_extent_m
        self.register_buffer("vocabulary", torch.from_numpy(np.ascontiguousarray(vocab)))
        # Trajectories are in metres (up to ~60) and the ego status in m/s: their first layers
        # are scaled down so that the embeddings start O(1).
        self.traj = MLP(24, d, d, gain_in=GAIN_RELU / 16.0)
        self.ego = MLP(32, d, d, gain_in=GAIN_RELU / 4.0)
        self.fuse = MLP(2 * d, d, d)
        self.bev_value = _conv(d, d, 3, gain=GAIN_RELU)
        self.pool_logits = _linear(d, 8)
        self.pool_out = _linear(d, d)
        self.pool_norm = nn.LayerNorm(d, eps=LN_EPS)
        self.cross_attn = MultiHeadAttention(d, cfg.plan_heads)
        self.norm1 = nn.LayerNorm(d, eps=LN_EPS)
        self.ffn = MLP(d, cfg.plan_ffn_dim, d)
        self.norm2 = nn.LayerNorm(d, eps=LN_EPS)
        # Offsets refine the vocabulary: start them small (tenths of a metre).
        self.offset = MLP(d, d, 24, gain_out=GAIN_LINEAR / 4.0)

    def embed(self, poses, ego_status, bev_value, agent_features):
        """poses [M, 8, 3] -> f^ctx [M, d]."""
        m = poses.shape[0]
        t = self.traj(poses.reshape(m, 24))
        e = self.ego(ego_status[None]).expand(m, -1)
        q = self.fuse(torch.cat([t, e], dim=1))
        s = bev_sample(bev_value, poses[..., :2], self.extent_m)                # [M, 8, d]
        a = torch.softmax(self.pool_logits(q), dim=-1)
        p = (a[..., None] * s).sum(dim=1)
        q = self.pool_norm(q + self.pool_out(p))
        q = self.norm1(q + self.cross_attn(q, agent_features, agent_features))
        return self.norm2(q + self.ffn(q))

    def forward(self, ego_status, bev_nchw, agent_features):
        b = F.relu(self.bev_value(bev_nchw))[0]
        f = self.embed(self.vocabulary, ego_status, b, agent_features)
        o = self.offset(f).view(-1, 8, 3)
        dv = torch.cat([o[..., :2], torch.tanh(o[..., 2:]) * math.pi], dim=-1)
        return f, self.vocabulary + dv


class Scorer(nn.ModuleDict):
    def __init__(self, cfg):
        super().__init__({m.lower(): MLP(cfg.dim, cfg.dim, 3 if m in ("NC", "DDC") else 1)
                          for m in cfg.metrics})
        self.metrics = tuple(cfg.metrics)
        self.register_buffer("weights", torch.tensor(cfg.ranking_weights, dtype=torch.float32),
                             persistent=False)

    def forward(self, f):
        """f [M, d] -> sub-scores [M, 8] in metric order and the ranking score [M]."""
        cols = []
        for m in self.metrics:
            logits = self[m.lower()](f)
            if m in ("NC", "DDC"):
                p = torch.softmax(logits, dim=-1)
                cols.append(0.5 * p[:, 1] + p[:, 2])
            elif m == "EP":
                cols.append(logits[:, 0])
            else:
                cols.append(torch.sigmoid(logits[:, 0]))
        scores = torch.stack(cols, dim=1)
        rank = scores.new_zeros(scores.shape[0])
        for j in range(len(self.metrics)):
            rank = rank + self.weights[j] * scores[:, j]
        return scores, rank


class DrivableNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        ch = tuple(cfg.drivable_channels)
        self.enc = nn.ModuleList(_conv(([3] + list(ch))[j], ch[j], 3, 2, gain=GAIN_RELU)
                                 for j in range(len(ch)))
        self.dec = nn.ModuleList(_conv(ch[j], ch[j - 1] if j > 0 else ch[0], 3, gain=GAIN_RELU)
                                 for j in range(len(ch)))
        self.head = _conv(ch[0], 1, 1)

    def forward(self, x):
        for conv in self.enc:
            x = F.relu(conv(x))
        for conv in reversed(self.dec):
            x = F.relu(conv(F.interpolate(x, scale_factor=2, mode="nearest")))
        return self.head(x)[0, 0]


# ----------------------------------------------------------------------------------------------
# Calibration-dependent tables


def bev_cell_centres(cfg):
    """Ego (x, y) of every BEV query q = r * C + c, float64 [R * C, 2]."""
    rows, cols = cfg.bev_size
    e = float(cfg.bev_extent_m)
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    x = -e + (2.0 * e / cols) * (c.reshape(-1) + 0.5)
    y = -e + (2.0 * e / rows) * (r.reshape(-1) + 0.5)
    return np.stack([x, y], axis=1)


def pillar_projections(cfg):
    """For every E2E camera n, BEV query q and pillar anchor z: the normalised projection
    ref [N, Q, Z, 2] (float32) and visibility [N, Q, Z] (bool), computed in double precision from
    the float32 calibration. Anchors behind the camera get BEHIND_CAMERA_UV."""
    xy = bev_cell_centres(cfg)
    zs = np.asarray(cfg.pillar_z_m, dtype=np.float32).astype(np.float64)
    pts = np.concatenate([np.repeat(xy[:, None], len(zs), axis=1),
                          np.broadcast_to(zs[None, :, None], (xy.shape[0], len(zs), 1))], axis=2)
    refs, vis = [], []
    for name in cfg.e2e_cameras:
        u, v, z = cfg.camera(name).project(pts)
        front = z > VISIBLE_EPS
        inside = front & (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)
        uv = np.stack([np.where(front, u, BEHIND_CAMERA_UV), np.where(front, v, BEHIND_CAMERA_UV)],
                      axis=-1)
        refs.append(uv.astype(np.float32))
        vis.append(inside)
    return np.stack(refs), np.stack(vis)


def project_to_pixels(camera, points_ego, mask_hw):
    """Pixel (column, row) of ego points [..., 3] in a mask of size (H_m, W_m) of `camera`, and
    whether the point is informative (in front of the camera and inside the mask)."""
    u, v, z = camera.project(points_ego)
    hm, wm = mask_hw
    with np.errstate(invalid="ignore"):
        col = np.floor(u * wm)
        row = np.floor(v * hm)
        informative = (z > VISIBLE_EPS) & (col >= 0) & (col < wm) & (row >= 0) & (row < hm)
    col = np.where(informative, col, 0).astype(np.int64)
    row = np.where(informative, row, 0).astype(np.int64)
    return col, row, informative


# ----------------------------------------------------------------------------------------------
# The branch


def preprocess(image_u8, size_hw, mean, std):
    """u8 [h, w, 3] RGB -> f32 [1, 3, H, W]: bilinear resize (align_corners=False, no
    antialiasing) of the float image, then (x - mean) / std."""
    x = torch.from_numpy(np.ascontiguousarray(image_u8)).to(torch.float32).permute(2, 0, 1)[None]
    if tuple(x.shape[2:]) != tuple(size_hw):
        x = F.interpolate(x, size=tuple(size_hw), mode="bilinear", align_corners=False,
                          antialias=False)
    m = torch.tensor(mean, dtype=torch.float32)[None, :, None, None]
    s = torch.tensor(std, dtype=torch.float32)[None, :, None, None]
    return (x - m) / s


class E2E(nn.Module):
    def __init__(self, cfg: E2EConfig, vocab, vocab_source):
        super().__init__()
        self.cfg = cfg
        self.vocab_source = vocab_source
        self.backbone = Backbone(cfg)
        self.neck = Neck(cfg)
        self.bev = BevQueries(cfg)
        self.encoder = nn.Module()
        self.encoder.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.encoder_layers))
        self.agents = AgentHead(cfg)
        self.seg = SegHead(cfg)
        self.plan = PlanHead(cfg, vocab)
        self.scorer = Scorer(cfg)
        self.drivable = DrivableNet(cfg)
        ref_cam, visible = pillar_projections(cfg)
        self.ref_cam = torch.from_numpy(ref_cam)
        self.visible = torch.from_numpy(visible)
        self.seen = self.visible.any(dim=2)
        rows, cols = cfg.bev_size
        r, c = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
        self.bev_ref = torch.stack([(c.reshape(-1).float() + 0.5) / cols,
                                    (r.reshape(-1).float() + 0.5) / rows], dim=1)

    def encode(self, images_nchw):
        """[N, 3, H, W] normalised camera inputs -> bev [R * C, d], neck maps [N, S, d]."""
        cfg = self.cfg
        values = self.neck(self.backbone(images_nchw))
        x = self.bev.queries
        for layer in self.encoder.layers:
            x = layer(x, self.bev.pos, self.bev_ref, tuple(cfg.bev_size), values,
                      cfg.level_shapes(), self.ref_cam, self.seen)
        return x, values

    @torch.no_grad()
    def run(self, images, ego_status, drivable_mask=None):
        """images: camera name -> u8 [h, w, 3] at the camera's native size; ego_status [32];
        drivable_mask: bool [h_m, w_m] of the drivable camera, any size, replacing the network's
        mask (logit > 0) in the filter. Returns a dict of numpy arrays: E2E.md's outputs, the
        filter result and the choice, and the preprocessed inputs."""
        cfg = self.cfg
        for name in set(cfg.e2e_cameras) | {cfg.drivable_camera}:
            cam = cfg.camera(name)
            if images[name].shape != (cam.height, cam.width, 3):
                raise ValueError(f"image {name} has shape {images[name].shape}, the calibration "
                                 f"says {(cam.height, cam.width, 3)}")
        x_in = torch.cat([preprocess(images[n], cfg.input_size, cfg.image_mean, cfg.image_std)
                          for n in cfg.e2e_cameras])
        ego = torch.as_tensor(np.asarray(ego_status, dtype=np.float32))
        bev, values = self.encode(x_in)
        rows, cols = cfg.bev_size
        bev_nchw = bev.t().reshape(1, cfg.dim, rows, cols)
        boxes, validity, agent_features = self.agents(bev, (rows, cols))
        seg = self.seg(bev_nchw)[0].permute(1, 2, 0)
        plan_features, traj_pred = self.plan(ego, bev_nchw, agent_features)
        scores, rank = self.scorer(plan_features)
        d_in = preprocess(images[cfg.drivable_camera], cfg.drivable_input_size, cfg.image_mean,
                          cfg.image_std)
        drivable_logits = self.drivable(d_in)
        out = {
            "input": x_in.permute(0, 2, 3, 1).numpy(),
            "neck_values": values.numpy(),
            "drivable_input": d_in[0].permute(1, 2, 0).numpy(),
            "bev": bev.reshape(rows, cols, cfg.dim).numpy(),
            "agent_boxes": boxes.numpy(),
            "agent_logits": validity.numpy(),
            "agent_features": agent_features.numpy(),
            "seg_logits": seg.numpy(),
            "plan_features": plan_features.numpy(),
            "traj_pred": traj_pred.numpy(),
            "scores": scores.numpy(),
            "rank_score": rank.numpy(),
            "drivable_logits": drivable_logits.numpy(),
        }
        mask = out["drivable_logits"] > 0 if drivable_mask is None else np.asarray(drivable_mask,
                                                                                 dtype=bool)
        out.update(choose(cfg, out["traj_pred"], out["rank_score"], mask))
        return out


def filter_candidates(cfg, traj_pred, mask):
    """keep [V] bool: no informative waypoint of the candidate lands on a non-drivable pixel."""
    v = traj_pred.shape[0]
    pts = np.concatenate([traj_pred[..., :2].astype(np.float64),
                          np.full((v, 8, 1), np.float32(cfg.ground_z_m), np.float64)], axis=2)
    col, row, informative = project_to_pixels(cfg.camera(cfg.drivable_camera), pts, mask.shape)
    bad = informative & ~mask[row, col]
    return ~bad.any(axis=1)


def choose(cfg, traj_pred, rank, mask):
    keep = filter_candidates(cfg, traj_pred, mask)
    all_dropped = not keep.any()
    survivors = np.ones_like(keep) if all_dropped else keep
    masked = np.where(survivors, rank, -np.inf)
    best = int(np.argmax(masked))  # the first maximum: lowest index on ties
    order = np.lexsort((np.arange(rank.shape[0]), -masked))
    topk = order[:min(cfg.topk, int(survivors.sum()))]
    return {
        "drivable_mask": mask,
        "keep": keep,
        "all_dropped": all_dropped,
        "choice_index": best,
        "choice_traj": traj_pred[best],
        "choice_score": float(rank[best]),
        "topk": topk.astype(np.int64),
    }


# ----------------------------------------------------------------------------------------------
# Seeded weights


def init_weights(model, seed, progress=None):
    """Fills every parameter and BatchNorm statistic from dvr_model.rng, stream name = "e2e." +
    the state-dict key, so each value depends only on the seed and the name.

    Linear / conv weight ~ U(+-gain / sqrt(fan_in)), bias ~ U(+-1 / sqrt(fan_in)) (PyTorch's
    default bias) unless the module sets init_bias; LayerNorm weight ~ U(0.9, 1.1), bias ~
    U(-0.1, 0.1); BatchNorm weight ~ U(0.8, 1.2), bias ~ U(-0.1, 0.1), running mean ~ U(-0.1, 0.1),
    running var ~ U(0.8, 1.25); embeddings ~ U(-0.5, 0.5)."""
    todo = []
    for mod_name, mod in model.named_modules():
        prefix = f"e2e.{mod_name}." if mod_name else "e2e."
        for pname, p in list(mod.named_parameters(recurse=False)) + [
                (b, t) for b, t in mod.named_buffers(recurse=False)
                if b in ("running_mean", "running_var")]:
            todo.append((prefix + pname, _init_range(mod, pname, p), p))
    total = sum(p.numel() for _, _, p in todo)
    done, shown = 0, 0.0
    for name, (lo, hi), p in todo:
        p.data.copy_(torch.from_numpy(rng.uniform(seed, name, tuple(p.shape), lo, hi)))
        done += p.numel()
        if progress and done / total >= shown + 0.1:
            shown = done / total
            progress(f"weights {100 * shown:3.0f}% ({done / 1e6:.1f} M values)")
    assigned = {id(p) for _, _, p in todo}
    for name, p in model.named_parameters():
        if id(p) not in assigned:
            raise RuntimeError(f"parameter {name} has no initialisation rule")


def _init_range(mod, pname, p):
    if isinstance(mod, (nn.Linear, nn.Conv2d)):
        fan_in = mod.in_features if isinstance(mod, nn.Linear) else (
            mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1])
        if pname == "weight":
            b = mod.init_gain / math.sqrt(fan_in)
            return -b, b
        if mod.init_bias is not None:
            return mod.init_bias
        b = 1.0 / math.sqrt(fan_in)
        return -b, b
    if isinstance(mod, nn.LayerNorm):
        return (0.9, 1.1) if pname == "weight" else (-0.1, 0.1)
    if isinstance(mod, nn.BatchNorm2d):
        return {"weight": (0.8, 1.2), "bias": (-0.1, 0.1), "running_mean": (-0.1, 0.1),
                "running_var": (0.8, 1.25)}[pname]
    if hasattr(p, "init_range"):
        return p.init_range
    raise RuntimeError(f"no initialisation rule for {type(mod).__name__}.{pname}")


def build(cfg, seed, vocab=None, vocab_source=None, progress=None):
    """The reference for a config with seeded weights, in eval mode. The vocabulary defaults to
    config.vocabulary(V) (the NAVSIM file when present, else generated)."""
    if vocab is None:
        vocab, vocab_source = vocabulary(cfg.vocab_size)
    model = E2E(cfg, vocab, vocab_source or "generated")
    init_weights(model, seed, progress)
    return model.eval()
