"""The E2E reference and its tools (weights/python/dvr_model): seeded weights, weight layouts, the
exporter, BatchNorm folding, the grid-sample deformable attention, BEV sampling, the scene files
and the committed tiny golden outputs."""

import hashlib
import math
import os
import struct
import tempfile
import unittest
import zlib

import numpy as np
import torch
import torch.nn.functional as F

from dvr_model import ModelFile, layouts, png, rng, scene
from dvr_model.export_e2e import export, fold_batch_norm
from dvr_model.reference import e2e
from dvr_model.reference.config import config, vocabulary, vocabulary_file

torch.set_num_threads(2)
REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir))
GOLDEN_TINY = os.path.join(REPO, "tests", "golden", "e2e_tiny")
M64 = (1 << 64) - 1


# ----------------------------------------------------------------------------------------------
# The documented generator, written out again from rng.py's docstring.

def doc_mix(z):
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def doc_values(seed, name, count, lo, hi, start=0):
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & M64
    key = doc_mix(h ^ doc_mix((seed + 0x9E3779B97F4A7C15) & M64))
    out = []
    for i in range(start, start + count):
        bits = doc_mix((key + (i + 1) * 0x9E3779B97F4A7C15) & M64)
        f = (bits >> 40) * 2.0 ** -24
        out.append(struct.unpack("<f", struct.pack("<f", lo + (hi - lo) * f))[0])
    return out


class Rng(unittest.TestCase):
    def test_splitmix_and_fnv_match_their_published_test_vectors(self):
        # SplitMix64 from the state 1234567 (reference implementation) and FNV-1a 64 of "a".
        x, first = 1234567, []
        for _ in range(3):
            x = (x + 0x9E3779B97F4A7C15) & M64
            first.append(doc_mix(x))
        self.assertEqual(first, [6457827717110365317, 3203168211198807973, 9817491932198370423])
        self.assertEqual(rng.fnv1a64("a"), 0xAF63DC4C8601EC8C)
        self.assertEqual(rng.mix64(1234567 + rng.GAMMA), first[0])

    def test_values_follow_the_documented_formula(self):
        for seed, name, lo, hi in ((1, "e2e.plan.traj.fc1.weight", -0.5, 0.5),
                                   (0, "x", 0.8, 1.25), (2 ** 63 + 5, "e2e.bev.pos", -3.0, 1.0)):
            got = rng.uniform(seed, name, 37, lo, hi)
            self.assertEqual(got.dtype, np.float32)
            self.assertEqual(got.tolist(), doc_values(seed, name, 37, lo, hi))

    def test_values_depend_only_on_seed_name_and_index(self):
        a = rng.uniform(3, "w", (4, 5), -1, 1)
        np.testing.assert_array_equal(a.reshape(-1), rng.uniform(3, "w", 40, -1, 1)[:20])
        self.assertFalse(np.array_equal(a, rng.uniform(3, "w2", (4, 5), -1, 1)))
        self.assertFalse(np.array_equal(a, rng.uniform(4, "w", (4, 5), -1, 1)))
        big = rng.uniform(1, "chunks", 3 * rng._CHUNK + 7, 0, 1)
        self.assertEqual(big[-7:].tolist(), doc_values(1, "chunks", 7, 0, 1, 3 * rng._CHUNK))

    def test_model_parameters_come_from_their_own_streams(self):
        cfg = config("tiny")
        m = e2e.build(cfg, 5)
        w = m.plan.ffn.fc1.weight.detach().numpy()
        bound = e2e.GAIN_RELU / math.sqrt(cfg.dim)
        np.testing.assert_array_equal(
            w, rng.uniform(5, "e2e.plan.ffn.fc1.weight", w.shape, -bound, bound))
        var = m.backbone.stem[0].bn.running_var
        np.testing.assert_array_equal(
            var.numpy(), rng.uniform(5, "e2e.backbone.stem.0.bn.running_var", var.shape, 0.8, 1.25))


# ----------------------------------------------------------------------------------------------
# Layouts, against index formulas written out from the C++ headers.

def direct_gemm_nr16(w_nk):
    n_out, k_in = w_nk.shape
    panels = (n_out + 15) // 16
    out = np.zeros(panels * k_in * 16, np.float32)
    for p in range(panels):
        for k in range(k_in):
            for j in range(16):
                n = 16 * p + j
                if n < n_out:
                    out[(p * k_in + k) * 16 + j] = w_nk[n, k]
    return out


def direct_conv2d(w, groups):
    c_out, cig, kh, kw = w.shape
    c_in = cig * groups
    if groups > 1 and groups == c_in == c_out:
        out = np.zeros(kh * kw * c_in, np.float32)
        for ky in range(kh):
            for kx in range(kw):
                for c in range(c_in):
                    out[(ky * kw + kx) * c_in + c] = w[c, 0, ky, kx]
        return out
    cog = c_out // groups
    kg = kh * kw * cig
    per_group = kg * ((cog + 15) // 16) * 16
    out = np.zeros(groups * per_group, np.float32)
    for g in range(groups):
        for n in range(cog):
            for ky in range(kh):
                for kx in range(kw):
                    for c in range(cig):
                        k = (ky * kw + kx) * cig + c
                        out[g * per_group + ((n // 16) * kg + k) * 16 + n % 16] = \
                            w[g * cog + n, c, ky, kx]
    return out


class Layouts(unittest.TestCase):
    def test_gemm_nr16_matches_the_panel_formula(self):
        r = np.random.default_rng(1)
        for n, k in ((1, 1), (3, 5), (16, 16), (17, 3), (40, 9)):
            w = r.standard_normal((n, k)).astype(np.float32)
            np.testing.assert_array_equal(layouts.gemm_f32_nr16(w), direct_gemm_nr16(w))
            self.assertEqual(layouts.gemm_f32_nr16(w).size, layouts.gemm_f32_packed_size(k, n))
            np.testing.assert_array_equal(layouts.gemm_f32_pack(w.T), direct_gemm_nr16(w))

    def test_conv2d_matches_the_im2col_and_depthwise_formulas(self):
        r = np.random.default_rng(2)
        for c_out, c_in, kh, kw, groups in ((8, 3, 3, 3, 1), (17, 5, 3, 3, 1), (6, 4, 1, 1, 2),
                                            (12, 6, 3, 3, 3), (4, 4, 3, 3, 4), (20, 8, 1, 3, 1)):
            w = r.standard_normal((c_out, c_in // groups, kh, kw)).astype(np.float32)
            got = layouts.conv2d_f32(w, groups)
            np.testing.assert_array_equal(got, direct_conv2d(w, groups))
            self.assertEqual(got.size, layouts.conv2d_f32_packed_size(c_in, c_out, kh, kw, groups))


# ----------------------------------------------------------------------------------------------
# Configurations

class Configs(unittest.TestCase):
    def test_full_and_medium_follow_the_table(self):
        full, medium = config("full"), config("medium")
        self.assertEqual([c.name for c in full.rig], ["CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2",
                                                      "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0"])
        self.assertEqual({(c.width, c.height) for c in full.rig + medium.rig}, {(1920, 1080)})
        self.assertEqual((full.input_size, full.dim, full.stage_blocks, full.out_stages,
                          full.bev_size, full.encoder_layers, full.pillar_z_m, full.vocab_size),
                         ((256, 704), 256, (1, 3, 9, 3), (1, 2, 3), (128, 128), 3,
                          (-1.0, 0.5, 2.0, 3.5), 8192))
        self.assertEqual((medium.e2e_cameras, medium.input_size, medium.stage_blocks,
                          medium.encoder_layers, medium.agent_layers, medium.dim,
                          medium.vocab_size, medium.drivable_input_size),
                         (("CAM_F0", "CAM_B0"), (64, 176), (1, 1, 1, 1), 1, 1, 256, 8192,
                          (128, 352)))

    def test_level_shapes_are_the_backbone_output_sizes(self):
        for name in ("tiny", "medium"):
            cfg = config(name)
            with torch.no_grad():
                feats = e2e.Backbone(cfg).eval()(torch.zeros(1, 3, *cfg.input_size))
            self.assertEqual([tuple(f.shape[2:]) for f in feats], list(cfg.level_shapes()), name)
            self.assertEqual([f.shape[1] for f in feats], list(cfg.level_channels()), name)

    def test_generated_vocabulary_is_a_forward_fan(self):
        with tempfile.TemporaryDirectory() as empty:
            v, source = vocabulary(32, empty)
        self.assertEqual((v.shape, v.dtype, source), ((32, 8, 3), np.float32, "generated"))
        self.assertTrue((v[:, 0, 0] > 0).all())  # the first pose is ahead
        step = np.hypot(np.diff(v[:, :, 0], axis=1), np.diff(v[:, :, 1], axis=1))
        np.testing.assert_allclose(step, step[:, :1].repeat(7, axis=1), rtol=1e-4)  # one speed
        turn = np.diff(v[:, :, 2], axis=1)
        np.testing.assert_allclose(turn, turn[:, :1].repeat(7, axis=1), atol=1e-6)  # one yaw rate
        y = v[:, :, 1].reshape(4, 8, 8)  # speeds x yaw rates x poses
        np.testing.assert_allclose(y, -y[:, ::-1], atol=1e-5)  # left and right turns mirror


# ----------------------------------------------------------------------------------------------
# Exporter

def expected_tensors(meta):
    """name -> (layout, logical shape), from weights/E2E.md and the file's hyper-parameters."""
    def m(k):
        return meta["diffvla_pp.e2e." + k]
    d, t = m("dim"), {}

    def linear(name, a, b):
        t[name + ".weight"] = ("gemm_f32_nr16", (b, a))
        t[name + ".bias"] = ("row_major", (b,))

    def conv(name, a, b, k):
        t[name + ".weight"] = ("conv2d_f32", (b, a, k, k))
        t[name + ".bias"] = ("row_major", (b,))

    def norm(name):
        t[name + ".weight"] = ("row_major", (d,))
        t[name + ".bias"] = ("row_major", (d,))

    def mlp(name, a, hidden, b):
        linear(name + ".fc1", a, hidden)
        linear(name + ".fc2", hidden, b)

    prev = 3
    for i, c in enumerate(m("backbone.stem_channels")):
        conv(f"e2e.backbone.stem.{i}", prev, c, 3)
        prev = c
    for s, (ch, out, layers, blocks) in enumerate(zip(
            m("backbone.stage_channels"), m("backbone.stage_out_channels"),
            m("backbone.stage_layers"), m("backbone.stage_blocks"))):
        for b in range(blocks):
            p = f"e2e.backbone.stages.{s}.blocks.{b}"
            cin = prev if b == 0 else out
            for j in range(layers):
                conv(f"{p}.layers.{j}", cin if j == 0 else ch, ch, 3)
            conv(p + ".concat", cin + layers * ch, out, 1)
            conv(p + ".ese", out, out, 1)
        prev = out
    levels = m("backbone.out_stages")
    for lv, s in enumerate(levels):
        conv(f"e2e.neck.{lv}.lateral", m("backbone.stage_out_channels")[s], d, 1)
        conv(f"e2e.neck.{lv}.smooth", d, d, 3)
    t["e2e.neck.level_embed"] = ("row_major", (len(levels), d))
    t["e2e.neck.camera_embed"] = ("row_major", (len(m("cameras")), d))
    cells = m("bev.size")[0] * m("bev.size")[1]
    t["e2e.bev.queries"] = ("row_major", (cells, d))
    t["e2e.bev.pos"] = ("row_major", (cells, d))
    h, ps, pc = m("encoder.heads"), m("encoder.self_points"), m("encoder.cross_points")
    for i in range(m("encoder.layers")):
        p = f"e2e.encoder.layers.{i}"
        linear(p + ".self_attn.sampling_offsets", d, h * ps * 2)
        linear(p + ".self_attn.attention_weights", d, h * ps)
        linear(p + ".cross_attn.sampling_offsets", d, h * len(levels) * pc * 2)
        linear(p + ".cross_attn.attention_weights", d, h * len(levels) * pc)
        for a in ("self_attn", "cross_attn"):
            linear(f"{p}.{a}.value_proj", d, d)
            linear(f"{p}.{a}.output_proj", d, d)
        mlp(p + ".ffn", d, m("encoder.ffn_dim"), d)
        for n in ("norm1", "norm2", "norm3"):
            norm(f"{p}.{n}")
    a_n, a_h, a_p = m("agents.queries"), m("agents.heads"), m("agents.points")
    t["e2e.agents.query"] = ("row_major", (a_n, d))
    t["e2e.agents.query_pos"] = ("row_major", (a_n, d))
    linear("e2e.agents.ref_point", d, 2)
    for i in range(m("agents.layers")):
        p = f"e2e.agents.layers.{i}"
        for proj in ("q_proj", "k_proj", "v_proj", "out_proj"):
            linear(f"{p}.self_attn.{proj}", d, d)
        linear(p + ".cross_attn.sampling_offsets", d, a_h * a_p * 2)
        linear(p + ".cross_attn.attention_weights", d, a_h * a_p)
        linear(p + ".cross_attn.value_proj", d, d)
        linear(p + ".cross_attn.output_proj", d, d)
        mlp(p + ".ffn", d, m("agents.ffn_dim"), d)
        for n in ("norm1", "norm2", "norm3"):
            norm(f"{p}.{n}")
    mlp("e2e.agents.box", d, d, 5)
    linear("e2e.agents.validity", d, 1)
    conv("e2e.seg.conv1", d, d, 3)
    conv("e2e.seg.conv2", d, m("seg.classes"), 1)
    t["e2e.plan.vocabulary"] = ("row_major", (m("plan.vocab_size"), 8, 3))
    mlp("e2e.plan.traj", 24, d, d)
    mlp("e2e.plan.ego", 32, d, d)
    mlp("e2e.plan.fuse", 2 * d, d, d)
    conv("e2e.plan.bev_value", d, d, 3)
    linear("e2e.plan.pool_logits", d, 8)
    linear("e2e.plan.pool_out", d, d)
    norm("e2e.plan.pool_norm")
    for proj in ("q_proj", "k_proj", "v_proj", "out_proj"):
        linear(f"e2e.plan.cross_attn.{proj}", d, d)
    norm("e2e.plan.norm1")
    mlp("e2e.plan.ffn", d, m("plan.ffn_dim"), d)
    norm("e2e.plan.norm2")
    mlp("e2e.plan.offset", d, d, 24)
    for metric in m("scorer.metrics"):
        mlp(f"e2e.scorer.{metric.lower()}", d, d, 3 if metric in ("NC", "DDC") else 1)
    ch = m("drivable.channels")
    for j, c in enumerate(ch):
        conv(f"e2e.drivable.enc.{j}", 3 if j == 0 else ch[j - 1], c, 3)
        conv(f"e2e.drivable.dec.{j}", c, ch[j - 1] if j > 0 else ch[0], 3)
    conv("e2e.drivable.head", ch[0], 1, 1)
    return t


def packed_floats(layout, shape):
    if layout == "gemm_f32_nr16":
        n, k = shape
        return k * ((n + 15) // 16) * 16
    if layout == "conv2d_f32":
        b, a, kh, kw = shape
        return kh * kw * a * ((b + 15) // 16) * 16
    return int(np.prod(shape))


class Exporter(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.path = os.path.join(cls.tmp.name, "tiny.dvr")
        cls.model = export(config("tiny"), 1, cls.path)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def test_file_has_every_tensor_of_the_contract_with_its_shape_and_layout(self):
        with ModelFile(self.path) as mf:
            want = expected_tensors(mf.metadata)
            got = {t.name: t for t in mf.tensors}
            self.assertEqual(sorted(got), sorted(want))
            for name, (layout, shape) in want.items():
                t = got[name]
                self.assertEqual((t.layout, t.shape, t.dtype.name), (layout, shape, "F32"), name)
                self.assertEqual(t.nbytes, 4 * packed_floats(layout, shape), name)

    def test_hyper_parameters_are_the_tiny_column_of_the_table(self):
        with ModelFile(self.path) as mf:
            md = mf.metadata
        k = "diffvla_pp.e2e."
        expect = {
            "diffvla_pp.graph": "diffvla_pp", "diffvla_pp.config": "tiny", "diffvla_pp.seed": 1,
            "diffvla_pp.cameras.names": ["CAM_F0", "CAM_B0"],
            "diffvla_pp.cameras.image_size": [256, 128, 256, 128],
            k + "cameras": ["CAM_F0", "CAM_B0"], k + "input_size": [32, 64], k + "dim": 32,
            k + "backbone.stem_channels": [8, 8, 16], k + "backbone.stem_strides": [2, 1, 2],
            k + "backbone.stage_channels": [8, 16, 16],
            k + "backbone.stage_out_channels": [16, 32, 48],
            k + "backbone.stage_layers": [2, 2, 2], k + "backbone.stage_blocks": [1, 1, 1],
            k + "backbone.stage_downsample": [0, 1, 1], k + "backbone.out_stages": [1, 2],
            k + "bev.size": [16, 16], k + "bev.extent_m": 32.0, k + "encoder.layers": 1,
            k + "encoder.heads": 2, k + "encoder.self_points": 2, k + "encoder.cross_points": 2,
            k + "encoder.pillar_z_m": [-1.0, 2.0], k + "encoder.ffn_dim": 64,
            k + "agents.queries": 4, k + "agents.layers": 1, k + "agents.heads": 2,
            k + "agents.points": 2, k + "agents.ffn_dim": 64, k + "seg.classes": 7,
            k + "plan.vocab_size": 32, k + "plan.heads": 2, k + "plan.ffn_dim": 64,
            k + "scorer.metrics": ["NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC"],
            k + "drivable.input_size": [32, 64], k + "drivable.channels": [4, 8],
            k + "drivable.camera": "CAM_F0", k + "filter.ground_z_m": 0.0, k + "topk": 8,
        }
        for key, value in expect.items():
            self.assertEqual(md[key], value, key)
        np.testing.assert_allclose(md[k + "scorer.weights"], [4, 0.8, 6, 0, 0.01, 0.1, 0.04, 0],
                                   rtol=1e-7)
        np.testing.assert_allclose(md[k + "image_mean"], [123.675, 116.28, 103.53], rtol=1e-7)
        self.assertIn(md[k + "plan.vocab_source"], ("navsim-kmeans-32", "generated"))
        self.assertEqual(len(md["diffvla_pp.cameras.intrinsics"]), 18)

    def test_weights_in_the_file_are_the_reference_weights_packed(self):
        with ModelFile(self.path) as mf:
            w = self.model.plan.fuse.fc1.weight.detach().numpy()
            np.testing.assert_array_equal(np.array(mf.array("e2e.plan.fuse.fc1.weight")),
                                          direct_gemm_nr16(w))
            np.testing.assert_array_equal(np.array(mf.array("e2e.plan.vocabulary")),
                                          self.model.plan.vocabulary.numpy())
            cw = self.model.seg.conv1.weight.detach().numpy()
            np.testing.assert_array_equal(np.array(mf.array("e2e.seg.conv1.weight")),
                                          direct_conv2d(cw, 1))

    def test_export_is_deterministic(self):
        again = os.path.join(self.tmp.name, "again.dvr")
        export(config("tiny"), 1, again)
        with open(self.path, "rb") as a, open(again, "rb") as b:
            self.assertEqual(a.read(), b.read())


class BatchNormFolding(unittest.TestCase):
    def test_folded_convolution_gives_the_conv_bn_output(self):
        m = e2e.build(config("tiny"), 3)
        for block in (m.backbone.stem[2], m.backbone.stages[1].blocks[0].layers[1],
                      m.backbone.stages[2].blocks[0].concat):
            conv = block.conv
            x = torch.from_numpy(rng.uniform(9, "x", (2, conv.in_channels, 9, 11), -2, 2))
            with torch.no_grad():
                ref = block.bn(conv(x)).double()
                w, b = fold_batch_norm(conv.weight, block.bn)
                got = F.conv2d(x.double(), torch.from_numpy(w).double(),
                               torch.from_numpy(b).double(), conv.stride, conv.padding)
            # The f32 convolution + f32 BatchNorm against the f32-rounded folded weights in
            # double: rounding of a sum of fan_in terms, well below 1e-5 of the output scale.
            scale = ref.abs().max().item()
            self.assertLess((got - ref).abs().max().item(), 1e-5 * scale)
            self.assertGreater(scale, 0.1)


# ----------------------------------------------------------------------------------------------
# Deformable attention and BEV sampling

def naive_msda(value, shapes, loc, weights, heads):
    """One bilinear read per point with explicit corners (align_corners=False, zeros)."""
    q_n, _, levels, points, _ = loc.shape
    d = value.shape[1] // heads
    out = np.zeros((q_n, heads * d))
    starts = np.cumsum([0] + [h * w for h, w in shapes])
    for q in range(q_n):
        for h in range(heads):
            for lv, (hl, wl) in enumerate(shapes):
                for p in range(points):
                    x = loc[q, h, lv, p, 0] * wl - 0.5
                    y = loc[q, h, lv, p, 1] * hl - 0.5
                    x0, y0 = math.floor(x), math.floor(y)
                    for cy, cx in ((y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)):
                        if 0 <= cx < wl and 0 <= cy < hl:
                            wgt = (1 - abs(x - cx)) * (1 - abs(y - cy)) * weights[q, h, lv, p]
                            row = value[starts[lv] + cy * wl + cx, h * d:(h + 1) * d]
                            out[q, h * d:(h + 1) * d] += wgt * row
    return out


class DeformableAttention(unittest.TestCase):
    def test_grid_sample_msda_matches_per_point_bilinear_reads(self):
        r = np.random.default_rng(4)
        shapes = [(3, 5), (2, 4), (1, 1)]
        heads, d, q_n, points = 2, 8, 6, 3
        value = r.standard_normal((sum(h * w for h, w in shapes), heads * d)).astype(np.float32)
        loc = r.uniform(-0.3, 1.3, (q_n, heads, len(shapes), points, 2)).astype(np.float32)
        loc[0, 0, 0, 0] = (0.5 / 5, 0.5 / 3)  # exactly a pixel centre
        loc[1, 1, 1, 2] = (-1.0, 2.0)         # far outside
        weights = r.uniform(0, 1, (q_n, heads, len(shapes), points)).astype(np.float32)
        got = e2e.msda(torch.from_numpy(value), shapes, torch.from_numpy(loc),
                       torch.from_numpy(weights), heads).numpy()
        want = naive_msda(value.astype(np.float64), shapes, loc.astype(np.float64),
                          weights.astype(np.float64), heads)
        # f32 sums of <= 36 products of O(1) terms.
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)

    def test_bev_sample_reads_a_delta_back_at_its_cell_centre(self):
        rows, cols, e = 8, 6, 32.0
        bev = torch.zeros(3, rows, cols)
        i, j = 5, 2
        bev[1, i, j] = 1.0
        x = -e + (2 * e / cols) * (j + 0.5)
        y = -e + (2 * e / rows) * (i + 0.5)
        pts = torch.tensor([[x, y], [x + 2 * e / cols, y], [x + e / cols, y], [x, y - e / rows],
                            [e + 1.0, y]], dtype=torch.float32)
        s = e2e.bev_sample(bev, pts, e).numpy()
        np.testing.assert_allclose(s[:, 1], [1.0, 0.0, 0.5, 0.5, 0.0], atol=1e-6)
        self.assertEqual(np.abs(s[:, [0, 2]]).max(), 0.0)

    def test_pillar_anchor_ahead_of_the_front_camera_projects_near_its_principal_point(self):
        cfg = config("tiny")
        cam = cfg.camera("CAM_F0")
        u, v, z = cam.project(np.array([cam.translation_c2e[0] + 20.0, 0.0,
                                        cam.translation_c2e[2]]))
        k = cam.intrinsics
        self.assertAlmostEqual(float(u), k[0, 2] / cam.width, places=6)
        self.assertLess(float(v), k[1, 2] / cam.height)  # pitched down: the point is above the axis
        self.assertAlmostEqual(float(z), 20.0, delta=0.01)
        ref, visible = e2e.pillar_projections(cfg)
        self.assertEqual(ref.shape, (2, 256, 2, 2))
        # Cells ahead are seen by the front camera only, cells behind by the rear one only.
        ahead = 8 * 16 + 14  # row 8 (y = 2 m), column 14 (x = 26 m)
        behind = 8 * 16 + 1
        self.assertTrue(visible[0, ahead].any() and not visible[1, ahead].any())
        self.assertTrue(visible[1, behind].any() and not visible[0, behind].any())


# ----------------------------------------------------------------------------------------------
# Scenes and PNG

def png_with_filters(img):
    """PNG bytes of u8 [h, w, 3] using filter type y % 5 on row y (written from the spec)."""
    h, w, _ = img.shape
    raw = bytearray()
    prev = np.zeros(w * 3, np.int64)
    for y in range(h):
        line = img[y].reshape(-1).astype(np.int64)
        ft = y % 5
        left = np.concatenate([np.zeros(3, np.int64), line[:-3]])
        upleft = np.concatenate([np.zeros(3, np.int64), prev[:-3]])
        if ft == 0:
            f = line
        elif ft == 1:
            f = line - left
        elif ft == 2:
            f = line - prev
        elif ft == 3:
            f = line - (left + prev) // 2
        else:
            p = left + prev - upleft
            pa, pb, pc = abs(p - left), abs(p - prev), abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
            f = line - pred
        raw.append(ft)
        raw += bytes((f % 256).astype(np.uint8))
        prev = line

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(raw))) + chunk(b"IEND", b""))


class Scenes(unittest.TestCase):
    def test_png_reader_undoes_every_filter_type(self):
        img = np.random.default_rng(5).integers(0, 256, (11, 7, 3), dtype=np.uint8)
        np.testing.assert_array_equal(png.decode(png_with_filters(img)), img)
        np.testing.assert_array_equal(png.decode(png.encode(img)), img)
        grey = img[:, :, 0]
        np.testing.assert_array_equal(png.decode(png.encode(grey)),
                                      np.repeat(grey[:, :, None], 3, axis=2))

    def test_png_reader_rejects_a_corrupted_chunk(self):
        data = bytearray(png.encode(np.zeros((2, 2, 3), np.uint8)))
        data[40] ^= 0xFF
        with self.assertRaises(png.PngError):
            png.decode(bytes(data))

    def test_sample_scene_renders_the_same_bytes_and_reads_back_exactly(self):
        rig = config("tiny").rig
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            sa = scene.write_sample_scene(a, rig)
            scene.write_sample_scene(b, rig)
            for sub in ("cameras/CAM_F0.png", "cameras/CAM_B0.png", "drivable/CAM_F0.png",
                        "calibration.json", "ego.json"):
                with open(os.path.join(a, sub), "rb") as fa, open(os.path.join(b, sub), "rb") as fb:
                    self.assertEqual(fa.read(), fb.read(), sub)
            back = scene.read_scene(a)
            for name in ("CAM_F0", "CAM_B0"):
                np.testing.assert_array_equal(back.images[name], sa.images[name])
                np.testing.assert_array_equal(back.drivable_masks[name], sa.drivable_masks[name])
                c, ref = back.cameras[name], config("tiny").camera(name)
                np.testing.assert_array_equal(c.intrinsics, ref.intrinsics)
                np.testing.assert_array_equal(c.rotation_c2e, ref.rotation_c2e)
                np.testing.assert_array_equal(c.translation_c2e, ref.translation_c2e)
            img = sa.images["CAM_F0"]
            self.assertGreater(len(np.unique(img.reshape(-1, 3), axis=0)), 50)  # not blank

    def test_ego_status_is_command_velocity_acceleration_per_frame(self):
        ego = {"current": {"velocity": [1, 2], "acceleration": [3, 4], "command": "right"},
               "history": [{"velocity": [5, 6], "acceleration": [7, 8], "command": "left"},
                           {"velocity": [0, 0], "acceleration": [0, 0], "command": "unknown"},
                           {"velocity": [9, 9], "acceleration": [9, 9], "command": "straight"}]}
        np.testing.assert_array_equal(scene.ego_status(ego), [
            0, 0, 1, 0, 1, 2, 3, 4, 1, 0, 0, 0, 5, 6, 7, 8,
            0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 9, 9, 9, 9])
        ego["history"].pop()
        with self.assertRaises(ValueError):
            scene.ego_status(ego)


# ----------------------------------------------------------------------------------------------
# The committed tiny golden

@unittest.skipUnless(
    os.path.isfile(vocabulary_file(32)),
    "the committed goldens were made with the real trajectory vocabulary, absent here "
    "(DVR_VOCAB_DIR); the C++ golden tests regenerate their reference outputs instead")
class TinyGolden(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.cfg = config("tiny")
        cls.model = e2e.build(cls.cfg, 1)
        cls.scene = scene.read_scene(os.path.join(GOLDEN_TINY, "scene"))
        cls.out = cls.model.run(cls.scene.images, cls.scene.ego_status)

    def test_committed_scene_is_what_the_renderer_draws(self):
        fresh = scene.sample_scene(self.cfg.rig)
        for name in self.scene.images:
            np.testing.assert_array_equal(fresh.images[name], self.scene.images[name])
            np.testing.assert_array_equal(fresh.drivable_masks[name],
                                          self.scene.drivable_masks[name])

    def test_reference_still_produces_the_committed_outputs(self):
        with ModelFile(os.path.join(GOLDEN_TINY, "golden.dvr")) as g:
            for name in ("bev", "agent_boxes", "agent_logits", "seg_logits", "plan_features",
                         "traj_pred", "scores", "rank_score", "drivable_logits", "input"):
                want = np.array(g.array(name))
                # Another machine's torch may round differently: a few ulps of each tensor's scale.
                np.testing.assert_allclose(self.out[name], want, rtol=0,
                                           atol=1e-5 * max(1.0, float(np.abs(want).max())),
                                           err_msg=name)
            self.assertEqual(self.out["choice_index"], g.metadata["golden.choice_index"])
            np.testing.assert_array_equal(self.out["keep"], np.array(g.array("keep")) != 0)
            np.testing.assert_array_equal(self.out["topk"], np.array(g.array("topk")))

    def test_golden_names_the_exported_model_file(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "tiny.dvr")
            export(self.cfg, 1, path)
            with open(path, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()
        with ModelFile(os.path.join(GOLDEN_TINY, "golden.dvr")) as g:
            self.assertEqual(g.metadata["golden.model_file_sha256"], digest)

    def test_random_network_is_well_conditioned(self):
        for name in ("bev", "agent_boxes", "seg_logits", "plan_features", "traj_pred", "scores",
                     "rank_score", "drivable_logits"):
            self.assertTrue(np.isfinite(self.out[name]).all(), name)
        top = np.sort(self.out["rank_score"])[::-1]
        self.assertGreater(top[0] - top[1], 1e-3)  # the choice is not decided by rounding
        probs = self.out["scores"][:, [0, 1, 2, 3, 5, 6, 7]]
        self.assertTrue(((probs > 0.01) & (probs < 0.99)).all())  # no saturated sigmoid/softmax
        self.assertGreater(self.out["scores"].std(axis=0).min(), 1e-3)  # entries differ
        self.assertGreater(np.abs(self.out["bev"]).mean(), 0.3)


if __name__ == "__main__":
    unittest.main()
