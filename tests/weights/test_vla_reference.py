"""The VLA reference and its tools (weights/python/dvr_model): quantised packers, seeded weights,
the reference against a straightforward double-precision forward pass, RoPE, the sequence
layout, safetensors, the exporter, the Hugging Face converter and the committed tiny golden."""

import json
import math
import os
import struct
import tempfile
import unittest

import numpy as np
import torch

from dvr_model import ModelFile, layouts, qlayouts, rng, safetensors, scene
from dvr_model.convert_hf import convert
from dvr_model.export import export_model
from dvr_model.golden import scene_digest
from dvr_model.reference import vla
from dvr_model.reference.config import vocabulary_file
from dvr_model.reference.vla_config import (ACTION_QUERY, COMMANDS, TEXT, VISUAL, command_of,
                                            sequence_layout, synthetic_ids, synthetic_prompt,
                                            vla_config)
from dvr_model.vla_weights import ArrayWeights, SeededWeights, param_specs, uniform_into

torch.set_num_threads(2)
REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir))
GOLDEN_TINY = os.path.join(REPO, "tests", "golden", "vla_tiny")
E2E_GOLDEN_TINY = os.path.join(REPO, "tests", "golden", "e2e_tiny")
TINY = vla_config("tiny")
PROVENANCE_KEYS = ("general.name", "general.description", "diffvla_pp.vla.weights_source")
# The metadata checksum covers the provenance keys too, so it differs with them.
PROVENANCE_DEPENDENT_KEYS = PROVENANCE_KEYS + ("dvr.metadata.crc32",)


def export_tiny(path, seed=1, attn=qlayouts.Q4_0_X16, ffn=qlayouts.Q4_0_X16, source=None,
                branches=("vla",)):
    return export_model("tiny", branches, seed, path, source or SeededWeights(TINY, seed),
                        synthetic_prompt(TINY), attn, ffn)


def unpack_gemm_nr16(packed, n, k):
    """Inverse of gemm_f32_nr16: packed[(p K + k) 16 + j] = W[16 p + j, k]."""
    panels = (n + 15) // 16
    w_kn = packed.reshape(panels, k, 16).transpose(1, 0, 2).reshape(k, panels * 16)
    return np.ascontiguousarray(w_kn[:, :n].T)


# ----------------------------------------------------------------------------------------------

class QuantisedLayouts(unittest.TestCase):
    def test_sizes_follow_the_panel_formula(self):
        for layout, code in ((qlayouts.Q8_0_X16, 512), (qlayouts.Q4_0_X16, 256)):
            for n, k in ((1, 32), (17, 64), (4096, 11008)):
                panel = -(-(code * k // 32 + k) // 64) * 64
                self.assertEqual(qlayouts.packed_bytes(layout, n, k), -(-n // 16) * panel)

    def test_dequantised_weights_are_within_their_quantisation_step(self):
        w = np.random.default_rng(3).standard_normal((37, 96)).astype(np.float32)
        # q8_0: half a step (amax / 127, fp16-rounded: relative 2^-11). q4_0: the largest value
        # maps to -8, so values of the other sign reaching +8 steps clamp at +7: a whole step.
        for layout, qmax, bound in ((qlayouts.Q8_0_X16, 127, 0.5), (qlayouts.Q4_0_X16, 8, 1.0)):
            deq = qlayouts.quantise_dequantise(layout, w)
            blocks = np.abs(w).reshape(37, 3, 32).max(axis=2)
            step = np.repeat(blocks / qmax, 32, axis=1)
            err = np.abs(deq - w) / step
            self.assertLessEqual(err.max(), bound * (1 + 2 ** -10), layout)
            self.assertGreater(err.max(), 0.45 * bound, layout)
        q8_codes = qlayouts.pack(qlayouts.Q8_0_X16, w).reshape(3, -1)[:, :512 * 3].view(np.int8)
        self.assertGreaterEqual(int(q8_codes.min()), -127)

    def test_q4_padding_columns_hold_code_eight_and_zero_scales(self):
        packed = qlayouts.pack(qlayouts.Q4_0_X16, np.ones((3, 32), np.float32))
        codes = packed[:256].reshape(4, 16, 4)                # [c, j, i]
        self.assertTrue(np.all(codes[:, 3:] == 0x88))
        self.assertTrue(np.all(codes[:, :3] == 0x00))          # 1.0 = -8 * (-1/8): code -8 -> 0
        scales = packed[256:288].view("<f2")
        np.testing.assert_array_equal(scales[:3], np.float16(-0.125))
        np.testing.assert_array_equal(scales[3:], np.float16(0.0))

    def test_rows_source_packs_like_the_whole_matrix(self):
        w = np.random.default_rng(4).standard_normal((2100, 64)).astype(np.float32)
        for layout in qlayouts.LAYOUTS:
            whole = qlayouts.pack(layout, w)
            rows = qlayouts.pack_rows(layout, 2100, 64, lambda r0, r1: w[r0:r1])
            self.assertEqual(whole.tobytes(), rows.tobytes())


class SeededWeightsTest(unittest.TestCase):
    def test_chunked_generator_gives_rng_uniform_values(self):
        n = (1 << 16) * 2 + 123
        want = rng.uniform(7, "vla.x", n, -0.3, 0.7)
        got = np.empty(n, np.float32)
        uniform_into(got, 7, "vla.x", -0.3, 0.7)
        np.testing.assert_array_equal(got, want)
        part = np.empty(1000, np.float32)
        uniform_into(part, 7, "vla.x", -0.3, 0.7, start=65000)
        np.testing.assert_array_equal(part, want[65000:66000])

    def test_rows_of_a_parameter_are_rows_of_its_stream(self):
        src = SeededWeights(TINY, 5)
        name = "model.layers.1.mlp.down_proj.weight"
        full = src.rows(name)
        spec = src.specs[name]
        np.testing.assert_array_equal(
            full.reshape(-1), rng.uniform(5, "vla." + name, full.size, spec.lo, spec.hi))
        np.testing.assert_array_equal(src.rows(name, 17, 40), full[17:40])
        b = math.sqrt(3.0) / math.sqrt(TINY.llm_ffn_dim) / math.sqrt(2 * TINY.llm_layers)
        self.assertAlmostEqual(spec.hi, b)

    def test_reference_parameters_are_the_seeded_streams(self):
        m = vla.build(TINY, 9)
        src = SeededWeights(TINY, 9)
        sd = m.state_dict()
        self.assertEqual(sorted(sd), sorted(p.name for p in param_specs(TINY)))
        for name in ("vision_model.embeddings.patch_embedding.weight", "model.embed_tokens.weight",
                     "action_queries", "waypoint_head.fc2.bias"):
            np.testing.assert_array_equal(sd[name].numpy(), src.rows(name))

    def test_full_config_is_never_built_as_a_module(self):
        with self.assertRaises(ValueError):
            vla.build(vla_config("full"), 1)


# ----------------------------------------------------------------------------------------------
# The reference against a double-precision forward pass written from weights/VLA.md.

def _erf(x):
    return np.vectorize(math.erf)(x)


def _gelu(x):
    return 0.5 * x * (1.0 + _erf(x / math.sqrt(2.0)))


def _ln(x, w, b, eps):
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * w + b


def _softmax(s):
    e = np.exp(s - s.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def double_forward(cfg, sd, x_in, layout):
    """x_in [V, S, S, 3] preprocessed -> the VLA.md stages, all in float64."""
    W = {k: v.detach().double().numpy() for k, v in sd.items()}
    v = "vision_model."
    d, P, g = cfg.vision_dim, cfg.patch_size, cfg.grid
    feats = []
    for img in x_in.astype(np.float64):
        patches = img.reshape(g, P, g, P, 3).transpose(0, 2, 4, 1, 3).reshape(g * g, 3 * P * P)
        emb = patches @ W[v + "embeddings.patch_embedding.weight"].reshape(d, -1).T
        x = np.concatenate([W[v + "embeddings.class_embedding"][None], emb])
        x = x + W[v + "embeddings.position_embedding.weight"]
        x = _ln(x, W[v + "pre_layrnorm.weight"], W[v + "pre_layrnorm.bias"], 1e-5)
        for i in range(cfg.vision_layers):
            e = f"{v}encoder.layers.{i}."

            def lin(name, y):
                return y @ W[e + name + ".weight"].T + W[e + name + ".bias"]
            h = _ln(x, W[e + "layer_norm1.weight"], W[e + "layer_norm1.bias"], 1e-5)
            q, k, vv = (lin(f"self_attn.{p}_proj", h) for p in "qkv")
            hd = d // cfg.vision_heads
            o = np.zeros_like(q)
            for hh in range(cfg.vision_heads):
                sl = slice(hh * hd, (hh + 1) * hd)
                o[:, sl] = _softmax(q[:, sl] @ k[:, sl].T / math.sqrt(hd)) @ vv[:, sl]
            x = x + lin("self_attn.out_proj", o)
            h = _ln(x, W[e + "layer_norm2.weight"], W[e + "layer_norm2.bias"], 1e-5)
            f1 = lin("mlp.fc1", h)
            x = x + lin("mlp.fc2", f1 / (1.0 + np.exp(-1.702 * f1)))
        feats.append(x[1:])
    feats = np.stack(feats)

    def lin2(name, y):
        return y @ W[name + ".weight"].T + W[name + ".bias"]
    a = feats.transpose(0, 2, 1)
    a = lin2("driving_adapter.fc3", _gelu(lin2("driving_adapter.fc2",
                                               _gelu(lin2("driving_adapter.fc1", a)))))
    adapted = a.transpose(0, 2, 1)
    visual = lin2("multi_modal_projector.linear_2",
                  _gelu(lin2("multi_modal_projector.linear_1", adapted)))
    D, H = cfg.llm_dim, cfg.llm_heads
    hd = D // H
    x = np.zeros((layout.length, D))
    for r in range(layout.length):
        if layout.kind[r] == TEXT:
            x[r] = W["model.embed_tokens.weight"][layout.token_ids[r]]
        elif layout.kind[r] == VISUAL:
            x[r] = visual.reshape(-1, D)[layout.source_row[r]]
        else:
            x[r] = W["action_queries"][layout.source_row[r]]
    pos = layout.positions.astype(np.float64)
    ang = pos[:, None] * cfg.rope_theta ** (-2.0 * np.arange(hd // 2) / hd)[None]

    def rope(y):
        y = y.reshape(-1, H, hd).copy()
        a1, a2 = y[..., :hd // 2].copy(), y[..., hd // 2:].copy()
        c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
        y[..., :hd // 2], y[..., hd // 2:] = a1 * c - a2 * s, a2 * c + a1 * s
        return y

    def rms(y, w):
        return y / np.sqrt((y ** 2).mean(-1, keepdims=True) + 1e-5) * w
    L = layout.length
    causal = np.triu(np.full((L, L), -np.inf), 1)
    for i in range(cfg.llm_layers):
        e = f"model.layers.{i}."
        h = rms(x, W[e + "input_layernorm.weight"])
        q = rope(h @ W[e + "self_attn.q_proj.weight"].T)
        k = rope(h @ W[e + "self_attn.k_proj.weight"].T)
        vv = (h @ W[e + "self_attn.v_proj.weight"].T).reshape(L, H, hd)
        o = np.stack([_softmax(q[:, j] @ k[:, j].T / math.sqrt(hd) + causal) @ vv[:, j]
                      for j in range(H)], axis=1).reshape(L, D)
        x = x + o @ W[e + "self_attn.o_proj.weight"].T
        h = rms(x, W[e + "post_attention_layernorm.weight"])
        gate, up = h @ W[e + "mlp.gate_proj.weight"].T, h @ W[e + "mlp.up_proj.weight"].T
        x = x + (gate / (1.0 + np.exp(-gate)) * up) @ W[e + "mlp.down_proj.weight"].T
    hidden = rms(x, W["model.norm.weight"])
    o = lin2("waypoint_head.fc2", _gelu(lin2("waypoint_head.fc1",
                                             hidden[layout.kind == ACTION_QUERY])))
    traj = np.concatenate([o[:, :2], np.tanh(o[:, 2:]) * math.pi], axis=1)
    return {"clip_features": feats, "adapter_out": adapted, "visual_tokens": visual,
            "llm_hidden": hidden, "traj": traj}


def tiny_scene():
    from dvr_model.reference.config import config as e2e_config
    return scene.sample_scene(e2e_config("tiny").rig)


class ReferenceForward(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = vla.build(TINY, 2)
        cls.scene = tiny_scene()
        cls.prompt = synthetic_prompt(TINY)
        cls.out = cls.model.run(cls.scene.images, cls.scene.ego_status, cls.prompt)

    def test_matches_a_double_precision_forward_pass(self):
        want = double_forward(TINY, self.model.state_dict(), self.out["input"], self.out["layout"])
        # float32 through a few layers of width <= 128: relative rms differences ~1e-6; 1e-4
        # of the largest value leaves room for the float32 RoPE tables and the erf of torch.
        for name, w in want.items():
            np.testing.assert_allclose(self.out[name], w, rtol=0,
                                       atol=1e-4 * max(1.0, float(np.abs(w).max())), err_msg=name)

    def test_the_tower_s_last_block_is_never_run(self):
        m = vla.build(TINY, 2)
        with torch.no_grad():
            for p in m.vision_model.encoder.layers[-1].parameters():
                p.mul_(-3.0)
            m.vision_model.post_layernorm.weight.zero_()
        out = m.run(self.scene.images, self.scene.ego_status, self.prompt)
        np.testing.assert_array_equal(out["traj"], self.out["traj"])

    def test_attention_is_causal_over_the_sequence(self):
        m = vla.build(TINY, 2)
        with torch.no_grad():
            m.action_queries[5:].mul_(7.0)
        out = m.run(self.scene.images, self.scene.ego_status, self.prompt)
        rows = self.out["layout"].action_query_rows()
        np.testing.assert_array_equal(out["llm_hidden"][:rows[5]],
                                      self.out["llm_hidden"][:rows[5]])
        self.assertFalse(np.array_equal(out["llm_hidden"][rows[5]:],
                                        self.out["llm_hidden"][rows[5]:]))

    def test_input_embeddings_follow_the_sequence_layout(self):
        lay, x = self.out["layout"], self.out["llm_input"]
        emb = self.model.model.embed_tokens.weight.detach().numpy()
        for r in range(lay.length):
            if lay.kind[r] == TEXT:
                np.testing.assert_array_equal(x[r], emb[lay.token_ids[r]])
            elif lay.kind[r] == VISUAL:
                view, t = divmod(int(lay.source_row[r]), TINY.adapter_tokens)
                np.testing.assert_array_equal(x[r], self.out["visual_tokens"][view, t])
            else:
                np.testing.assert_array_equal(
                    x[r], self.model.action_queries.detach().numpy()[lay.source_row[r]])

    def test_heading_is_tanh_of_the_raw_output_times_pi(self):
        raw, traj = self.out["waypoint_raw"], self.out["traj"]
        np.testing.assert_array_equal(traj[:, :2], raw[:, :2])
        np.testing.assert_allclose(traj[:, 2], np.tanh(raw[:, 2]) * math.pi, atol=1e-6)


class Rope(unittest.TestCase):
    def test_table_is_the_documented_double_precision_formula(self):
        cos, sin = vla.rope_tables(64, 16, 10000.0)
        for p in (0, 1, 7, 63):
            for i in range(8):
                a = p * math.exp(-(2.0 * i / 16) * math.log(10000.0))
                for got, want in ((cos[p, i], math.cos(a)), (sin[p, i], math.sin(a))):
                    # Two double implementations of exp/cos agree to ~1e-16: after rounding to
                    # float32 they agree except within 1e-16 of a rounding boundary (1 ulp).
                    self.assertLessEqual(abs(float(got) - want), 0.5 * np.spacing(np.float32(
                        abs(want))) + 1e-15, (p, i))

    def test_rotation_pairs_element_i_with_i_plus_half_and_depends_on_relative_position(self):
        cos, sin = vla.rope_tables(64, 16, 10000.0)
        cos, sin = torch.from_numpy(cos), torch.from_numpy(sin)
        q = torch.randn(1, 1, 16, dtype=torch.float32)
        k = torch.randn(1, 1, 16, dtype=torch.float32)
        e = torch.zeros(1, 1, 16)
        e[..., 3] = 1.0
        r = vla.apply_rope(e, cos[5:6], sin[5:6])
        self.assertAlmostEqual(float(r[0, 0, 3]), float(cos[5, 3]), places=6)
        self.assertAlmostEqual(float(r[0, 0, 11]), float(sin[5, 3]), places=6)
        dots = [float((vla.apply_rope(q, cos[p:p + 1], sin[p:p + 1])
                       * vla.apply_rope(k, cos[p + 3:p + 4], sin[p + 3:p + 4])).sum())
                for p in (0, 10, 40)]
        self.assertAlmostEqual(dots[0], dots[1], places=4)
        self.assertAlmostEqual(dots[0], dots[2], places=4)


class Sequence(unittest.TestCase):
    def test_layout_is_bos_prefix_views_command_queries(self):
        p = synthetic_prompt(TINY)
        for cmd in COMMANDS:
            lay = sequence_layout(TINY, p, cmd)
            want_ids = [p.bos_id, *p.prefix_ids]
            kinds = [TEXT] * len(want_ids)
            rows = [-1] * len(want_ids)
            for v, cam in enumerate(TINY.cameras):
                want_ids += [*p.view_tag_ids[cam]] + [-1] * TINY.adapter_tokens
                kinds += [TEXT] * len(p.view_tag_ids[cam]) + [VISUAL] * TINY.adapter_tokens
                rows += [-1] * len(p.view_tag_ids[cam]) + [v * TINY.adapter_tokens + t
                                                           for t in range(TINY.adapter_tokens)]
            want_ids += [*p.command_ids[cmd]] + [-1] * 8
            kinds += [TEXT] * len(p.command_ids[cmd]) + [ACTION_QUERY] * 8
            rows += [-1] * len(p.command_ids[cmd]) + list(range(8))
            self.assertEqual(lay.token_ids.tolist(), want_ids)
            self.assertEqual(lay.kind.tolist(), kinds)
            self.assertEqual(lay.source_row.tolist(), rows)
            self.assertEqual(lay.positions.tolist(), list(range(len(kinds))))
        self.assertEqual(sequence_layout(TINY, p, "left").length, 22)
        full = vla_config("full")
        self.assertEqual(sequence_layout(full, synthetic_prompt(full), "right").length, 1093)

    def test_synthetic_ids_follow_the_documented_formula(self):
        bits = rng.bits(0, "vla.prompt.command.left", 12)
        self.assertEqual(list(synthetic_ids(32000, "command.left", 12)),
                         [3 + int(b >> np.uint64(40)) % 31997 for b in bits])
        p = synthetic_prompt(TINY)
        self.assertEqual(p.bos_id, 1)
        self.assertTrue(all(3 <= i < 128 for i in p.prefix_ids))

    def test_command_is_the_current_frame_s_one_hot(self):
        ego = np.zeros(32, np.float32)
        self.assertEqual(command_of(ego), "unknown")
        ego[2] = 1.0
        ego[5] = 1.0  # an older frame's command does not count
        self.assertEqual(command_of(ego), "right")


# ----------------------------------------------------------------------------------------------

class Safetensors(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def test_round_trip_of_every_dtype_and_metadata(self):
        r = np.random.default_rng(1)
        tensors = {"a.f32": r.standard_normal((3, 5)).astype(np.float32),
                   "b.f16": r.standard_normal(7).astype(np.float16),
                   "c.i64": np.arange(-3, 9, dtype=np.int64).reshape(3, 4),
                   "d.u8": np.arange(5, dtype=np.uint8),
                   "e.empty": np.zeros((0, 4), np.float32),
                   "f.bf16": safetensors.bf16_from_float32(r.standard_normal((2, 3)))}
        path = os.path.join(self.dir, "x.safetensors")
        safetensors.write(path, tensors, {"format": "pt"})
        with open(path, "rb") as f:
            raw = f.read()
        (n,) = struct.unpack_from("<Q", raw)
        self.assertEqual(n % 8, 0)
        header = json.loads(raw[8:8 + n])
        self.assertEqual(header["a.f32"], {"dtype": "F32", "shape": [3, 5],
                                           "data_offsets": [0, 60]})
        with safetensors.SafetensorsFile(path) as f:
            self.assertEqual(f.metadata, {"format": "pt"})
            for k, v in tensors.items():
                got = f.tensor(k)
                if isinstance(v, safetensors.BF16):
                    np.testing.assert_array_equal(got.bits, v.bits)
                else:
                    self.assertEqual(got.dtype, v.dtype)
                    np.testing.assert_array_equal(got, v)
                del got

    def test_bfloat16_rounds_to_nearest_even_and_widens_exactly(self):
        x = np.random.default_rng(2).standard_normal(4096).astype(np.float32) * 100
        x[:3] = [1.0 + 2 ** -8, 1.0 + 3 * 2 ** -8, -0.0]      # ties to even, negative zero
        b = safetensors.bf16_from_float32(x)
        want = torch.from_numpy(x).to(torch.bfloat16).view(torch.int16).numpy().view(np.uint16)
        np.testing.assert_array_equal(b.bits, want)
        np.testing.assert_array_equal(b.to_float32(),
                                      torch.from_numpy(x).to(torch.bfloat16).float().numpy())

    def test_sharded_checkpoint_reads_through_its_index_and_folder(self):
        tensors = {f"t{i}": np.full((100,), i, np.float32) for i in range(5)}
        index = safetensors.write_sharded(self.dir, "model", tensors, shard_bytes=900)
        with open(index) as f:
            shards = set(json.load(f)["weight_map"].values())
        self.assertEqual(len(shards), 3)
        for where in (index, self.dir):
            got, files = safetensors.open_checkpoint(where)
            self.assertEqual(sorted(got), sorted(tensors))
            for k in tensors:
                np.testing.assert_array_equal(got[k], tensors[k])
            del got
            for f in files:
                f.close()

    def test_invalid_files_are_rejected_with_a_message(self):
        good = os.path.join(self.dir, "g.safetensors")
        safetensors.write(good, {"x": np.zeros(4, np.float32), "y": np.ones(2, np.float32)})
        with open(good, "rb") as f:
            raw = f.read()
        (n,) = struct.unpack_from("<Q", raw)
        header = json.loads(raw[8:8 + n])

        def with_header(h, tail=None):
            text = json.dumps(h).encode()
            path = os.path.join(self.dir, "bad.safetensors")
            with open(path, "wb") as f:
                f.write(struct.pack("<Q", len(text)) + text + (raw[8 + n:] if tail is None
                                                               else tail))
            return path
        cases = {
            "overlap": dict(header, y=dict(header["y"], data_offsets=[8, 16])),
            "do not hold": dict(header, y=dict(header["y"], data_offsets=[16, 28])),
            "unsupported dtype": dict(header, x=dict(header["x"], dtype="F8")),
        }
        for msg, h in cases.items():
            with self.assertRaisesRegex(safetensors.SafetensorsError, msg):
                safetensors.SafetensorsFile(with_header(h))
        with self.assertRaisesRegex(safetensors.SafetensorsError,
                                    "truncated: tensor .y. ends at byte"):
            safetensors.SafetensorsFile(with_header(header, tail=raw[8 + n:-4]))
        path = os.path.join(self.dir, "short.safetensors")
        with open(path, "wb") as f:
            f.write(struct.pack("<Q", 1 << 40))
        with self.assertRaisesRegex(safetensors.SafetensorsError, "header length"):
            safetensors.SafetensorsFile(path)


# ----------------------------------------------------------------------------------------------

class Exporter(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.path = os.path.join(cls.tmp.name, "vla.dvr")
        export_tiny(cls.path, seed=4, attn=qlayouts.Q8_0_X16, ffn=qlayouts.Q4_0_X16)
        cls.model = vla.build(TINY, 4)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def test_file_has_the_contract_s_tensors_layouts_and_shapes(self):
        c, d, D = TINY, TINY.vision_dim, TINY.llm_dim
        want = {"vla.vision.patch_embed.weight": ("conv2d_f32", [d, 3, 14, 14]),
                "vla.vision.position_embedding": ("row_major", [1 + c.patches, d]),
                "vla.vision.layers.0.attn_qkv.weight": ("gemm_f32_nr16", [3 * d, d]),
                "vla.vision.layers.0.attn_qkv.bias": ("row_major", [3 * d]),
                "vla.adapter.fc1.weight": ("gemm_f32_nr16", [c.adapter_hidden, c.patches]),
                "vla.projector.linear_2.weight": ("gemm_f32_nr16", [D, c.projector_hidden]),
                "vla.llm.embed_tokens.weight": ("row_major", [c.vocab_size, D]),
                "vla.llm.layers.1.attn_qkv.weight": ("q8_0_x16", [3 * D, D]),
                "vla.llm.layers.1.attn_out.weight": ("q8_0_x16", [D, D]),
                "vla.llm.layers.1.ffn_gate_up.weight": ("q4_0_x16", [2 * c.llm_ffn_dim, D]),
                "vla.llm.layers.1.ffn_down.weight": ("q4_0_x16", [D, c.llm_ffn_dim]),
                "vla.action_queries": ("row_major", [8, D]),
                "vla.waypoint.fc2.weight": ("gemm_f32_nr16", [3, c.waypoint_hidden])}
        with ModelFile(self.path) as mf:
            names = [t.name for t in mf.tensors]
            self.assertNotIn("vla.vision.layers.1.norm1.weight", names)  # the tower's last block
            for name, (layout, shape) in want.items():
                t = mf.tensor(name)
                self.assertEqual((t.layout, list(t.shape)), (layout, shape), name)
            self.assertEqual(len(names), 5 + 12 * c.vision_layers + 6 + 4 + 1 + 6 * c.llm_layers
                             + 2 + 4)
            md = mf.metadata
        k = "diffvla_pp.vla."
        self.assertEqual(md["diffvla_pp.branches"], ["vla"])
        self.assertEqual(md[k + "llm.attn_weights"], "q8_0_x16")
        self.assertEqual(md[k + "llm.ffn_weights"], "q4_0_x16")
        self.assertEqual([md[k + x] for x in ("vision.layers", "vision.tower_layers", "llm.layers",
                                              "llm.dim", "llm.heads", "llm.ffn_dim",
                                              "llm.vocab_size", "adapter.tokens")],
                         [1, 2, 2, 64, 4, 128, 128, 2])
        self.assertEqual(md[k + "input_size"], [28, 28])
        np.testing.assert_allclose(md[k + "image_mean"],
                                   [122.7709383, 116.7460125, 104.09373615], rtol=1e-7)
        self.assertEqual(md[k + "prompt.command_ids.right"],
                         list(synthetic_prompt(TINY).command_ids["right"]))

    def test_tensors_are_the_reference_weights_fused_packed_and_quantised(self):
        sd = {k: v.detach().numpy() for k, v in self.model.state_dict().items()}
        e = "vision_model.encoder.layers.0.self_attn."
        with ModelFile(self.path) as mf:
            qkv = unpack_gemm_nr16(np.array(mf.array("vla.vision.layers.0.attn_qkv.weight")),
                                   96, 32)
            np.testing.assert_array_equal(qkv, np.concatenate([sd[e + f"{x}_proj.weight"]
                                                               for x in "qkv"]))
            np.testing.assert_array_equal(
                mf.array("vla.vision.layers.0.attn_qkv.bias"),
                np.concatenate([sd[e + f"{x}_proj.bias"] for x in "qkv"]))
            np.testing.assert_array_equal(
                np.array(mf.array("vla.vision.patch_embed.weight")),
                layouts.conv2d_f32(sd["vision_model.embeddings.patch_embedding.weight"]))
            l1 = "model.layers.1."
            gate_up = qlayouts.dequantize(
                "q4_0_x16", bytes(mf.tensor_bytes("vla.llm.layers.1.ffn_gate_up.weight")), 256, 64)
            np.testing.assert_array_equal(gate_up, qlayouts.quantise_dequantise("q4_0_x16", (
                np.concatenate([sd[l1 + "mlp.gate_proj.weight"], sd[l1 + "mlp.up_proj.weight"]]))))
            attn = qlayouts.dequantize(
                "q8_0_x16", bytes(mf.tensor_bytes("vla.llm.layers.1.attn_qkv.weight")), 192, 64)
            m = vla.build(TINY, 4)
            vla.use_stored_llm_weights(m, "q8_0_x16", "q4_0_x16")
            np.testing.assert_array_equal(attn[64:128], m.model.layers[1].self_attn.k_proj.weight
                                          .detach().numpy())
            np.testing.assert_array_equal(mf.array("vla.llm.embed_tokens.weight"),
                                          sd["model.embed_tokens.weight"])

    def test_vision_linears_in_8_bit_blocks_are_the_dequantised_reference_weights(self):
        path = os.path.join(self.tmp.name, "q8_vision.dvr")
        export_model("tiny", ("vla",), 4, path, SeededWeights(TINY, 4), synthetic_prompt(TINY),
                     qlayouts.Q8_0_X16, qlayouts.Q4_0_X16, vision_layout=qlayouts.Q8_0_X16)
        m = vla.build(TINY, 4)
        vla.use_stored_vision_weights(m, "q8_0_x16")
        e = "vision_model.encoder.layers.0."
        sd = {k: v.detach().numpy() for k, v in m.state_dict().items()}
        with ModelFile(path) as mf, ModelFile(self.path) as f32:
            self.assertEqual(mf.metadata["diffvla_pp.vla.vision.linear_weights"], "q8_0_x16")
            self.assertNotIn("diffvla_pp.vla.vision.linear_weights", f32.metadata)
            qkv = [e + f"self_attn.{x}_proj" for x in "qkv"]
            for name, n, k, parts in (("attn_qkv", 96, 32, qkv),
                                      ("attn_out", 32, 32, [e + "self_attn.out_proj"]),
                                      ("mlp_fc1", 128, 32, [e + "mlp.fc1"]),
                                      ("mlp_fc2", 32, 128, [e + "mlp.fc2"])):
                t = f"vla.vision.layers.0.{name}"
                self.assertEqual((mf.tensor(t + ".weight").layout, mf.tensor(t + ".bias").layout),
                                 ("q8_0_x16", "row_major"), name)
                w = qlayouts.dequantize("q8_0_x16", bytes(mf.tensor_bytes(t + ".weight")), n, k)
                np.testing.assert_array_equal(
                    w, np.concatenate([sd[p + ".weight"] for p in parts]), err_msg=name)
                np.testing.assert_array_equal(
                    mf.array(t + ".bias"), f32.array(t + ".bias"), err_msg=name)
            # Everything else is the float32 file's.
            for t in f32.tensors:
                if not any(x in t.name for x in ("attn_qkv", "attn_out", "mlp_fc")):
                    self.assertEqual(bytes(mf.tensor_bytes(t.name)),
                                     bytes(f32.tensor_bytes(t.name)), t.name)

    def test_combined_file_holds_both_branches_and_the_same_vla_tensors(self):
        path = os.path.join(self.tmp.name, "both.dvr")
        export_tiny(path, seed=4, attn=qlayouts.Q8_0_X16, ffn=qlayouts.Q4_0_X16,
                    branches=("e2e", "vla"))
        with ModelFile(path) as both, ModelFile(self.path) as alone:
            self.assertEqual(both.metadata["diffvla_pp.branches"], ["e2e", "vla"])
            self.assertIn("diffvla_pp.e2e.dim", both.metadata)
            vla_names = [t.name for t in alone.tensors]
            self.assertEqual([t.name for t in both.tensors if t.name.startswith("vla.")],
                             vla_names)
            for n in vla_names:
                self.assertEqual(bytes(both.tensor_bytes(n)), bytes(alone.tensor_bytes(n)), n)
            for k, v in alone.metadata.items():
                if k.startswith("diffvla_pp.") and k != "diffvla_pp.branches":
                    self.assertEqual(both.metadata[k], v, k)


class Converter(unittest.TestCase):
    """Safetensors written from the reference under Hugging Face names (the way the public
    checkpoints are split and named) convert to exactly the direct export of the same weights."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.seed = 6
        cls.direct = os.path.join(cls.tmp.name, "direct.dvr")
        export_tiny(cls.direct, seed=cls.seed)
        cls.sd = {k: v.detach().numpy() for k, v in vla.build(TINY, cls.seed).state_dict().items()}

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def write_checkpoints(self, folder, convert_array=lambda a: a, heads=True):
        os.makedirs(folder)
        sd = {k: convert_array(v) for k, v in self.sd.items()}
        clip = {k: v for k, v in sd.items() if k.startswith("vision_model.")}
        clip["text_model.embeddings.token_embedding.weight"] = np.zeros((5, 4), np.float32)
        clip["logit_scale"] = np.array(4.6, np.float32)
        safetensors.write(os.path.join(folder, "clip.safetensors"), clip)
        llm = {k: v for k, v in sd.items() if k.startswith("model.")}
        llm["lm_head.weight"] = np.zeros((TINY.vocab_size, TINY.llm_dim), np.float32)
        os.makedirs(os.path.join(folder, "vicuna"))
        safetensors.write_sharded(os.path.join(folder, "vicuna"), "model", llm, shard_bytes=40000)
        llava = {"model.mm_projector." + ("0" if "linear_1" in k else "2") + k[k.rindex("."):]:
                 v for k, v in sd.items() if k.startswith("multi_modal_projector.")}
        safetensors.write(os.path.join(folder, "mm_projector.safetensors"), llava)
        inputs = {"clip": os.path.join(folder, "clip.safetensors"),
                  "llm": os.path.join(folder, "vicuna"),
                  "llava": os.path.join(folder, "mm_projector.safetensors")}
        if heads:
            own = {k: v for k, v in sd.items()
                   if k.startswith(("driving_adapter.", "waypoint_head.", "action_queries"))}
            safetensors.write(os.path.join(folder, "heads.safetensors"), own)
            inputs["heads"] = os.path.join(folder, "heads.safetensors")
        return inputs

    def assert_same_file(self, a, b):
        with ModelFile(a) as x, ModelFile(b) as y:
            self.assertEqual([t.name for t in x.tensors], [t.name for t in y.tensors])
            for t in x.tensors:
                self.assertEqual(bytes(x.tensor_bytes(t)), bytes(y.tensor_bytes(t.name)), t.name)
            for k, v in x.metadata.items():
                if k not in PROVENANCE_DEPENDENT_KEYS:
                    self.assertEqual(y.metadata[k], v, k)
            return x.metadata["diffvla_pp.vla.weights_source"], y.metadata[
                "diffvla_pp.vla.weights_source"]

    def convert_to(self, inputs, name):
        out = os.path.join(self.tmp.name, name)
        convert(TINY, inputs, out, qlayouts.Q4_0_X16, qlayouts.Q4_0_X16, synthetic_prompt(TINY),
                seed=self.seed)
        return out

    def test_f32_checkpoints_convert_to_the_direct_export(self):
        inputs = self.write_checkpoints(os.path.join(self.tmp.name, "f32"))
        _, source = self.assert_same_file(self.direct, self.convert_to(inputs, "f32.dvr"))
        self.assertTrue(source.startswith("converted from clip clip.safetensors, llm vicuna"))
        self.assertNotIn("seeded", source)

    def test_missing_heads_are_seeded_and_said_so(self):
        inputs = self.write_checkpoints(os.path.join(self.tmp.name, "noheads"), heads=False)
        _, source = self.assert_same_file(self.direct, self.convert_to(inputs, "noheads.dvr"))
        self.assertIn(f"waypoint head seeded (seed {self.seed})", source)

    def test_bf16_checkpoints_convert_to_the_export_of_the_rounded_weights(self):
        inputs = self.write_checkpoints(os.path.join(self.tmp.name, "bf16"),
                                        convert_array=safetensors.bf16_from_float32)
        rounded = {k: safetensors.bf16_from_float32(v).to_float32() for k, v in self.sd.items()}
        want = os.path.join(self.tmp.name, "rounded.dvr")
        export_tiny(want, seed=self.seed, source=ArrayWeights(rounded, "rounded"))
        self.assert_same_file(want, self.convert_to(inputs, "bf16.dvr"))

    def test_missing_or_misshapen_weights_are_named(self):
        inputs = self.write_checkpoints(os.path.join(self.tmp.name, "partial"))
        del inputs["llm"]
        with self.assertRaisesRegex(ValueError, "model.embed_tokens.weight"):
            self.convert_to(inputs, "partial.dvr")
        folder = os.path.join(self.tmp.name, "bad_shape")
        inputs = self.write_checkpoints(folder)
        clip = dict(safetensors.open_checkpoint(inputs["clip"])[0])
        clip = {k: np.array(v) for k, v in clip.items()}
        clip["vision_model.pre_layrnorm.weight"] = np.ones(7, np.float32)
        safetensors.write(inputs["clip"], clip)
        with self.assertRaisesRegex(ValueError, "vision_model.pre_layrnorm.weight"):
            self.convert_to(inputs, "bad_shape.dvr")


@unittest.skipUnless(
    os.path.isfile(vocabulary_file(32)),
    "the committed goldens were made with the real trajectory vocabulary, absent here "
    "(DVR_VOCAB_DIR); the C++ golden tests regenerate their reference outputs instead")
class TinyGolden(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        from dvr_model import golden_vla
        cls.res = golden_vla.run("tiny", 1, "q4_0_x16", "q4_0_x16", lambda m: None,
                                 tolerance=False)

    def test_reference_still_produces_the_committed_outputs(self):
        out = self.res["out"]
        with ModelFile(os.path.join(GOLDEN_TINY, "golden.dvr")) as g:
            md = g.metadata
            for name in ("vla_input", "clip_features", "adapter_out", "visual_tokens",
                         "llm_hidden", "action_hidden", "traj_vla", "vla_scores"):
                want = np.array(g.array(name))
                np.testing.assert_allclose(out[name], want, rtol=0,
                                           atol=1e-5 * max(1.0, float(np.abs(want).max())),
                                           err_msg=name)
            for name in ("kind", "token_ids", "source_row", "positions"):
                np.testing.assert_array_equal(getattr(out["layout"], name),
                                              g.array("sequence." + name))
        self.assertEqual(md["golden.arbiter"], out["arbiter"])
        self.assertAlmostEqual(md["golden.vla_rank_score"], out["vla_rank_score"], places=4)
        self.assertEqual(md["golden.model_file_sha256"], self.res["model_sha"])

    def test_scene_and_e2e_choice_are_those_of_the_e2e_golden(self):
        with ModelFile(os.path.join(E2E_GOLDEN_TINY, "golden.dvr")) as g:
            e2e_md = dict(g.metadata)
        s = scene.read_scene(os.path.join(E2E_GOLDEN_TINY, "scene"))
        self.assertEqual(scene_digest(s, list(s.images)), self.res["scene_sha"])
        self.assertEqual(self.res["e2e"]["choice_index"], e2e_md["golden.choice_index"])
        with ModelFile(os.path.join(GOLDEN_TINY, "golden.dvr")) as g:
            self.assertEqual(g.metadata["golden.e2e_choice_index"], e2e_md["golden.choice_index"])


@unittest.skipUnless(os.environ.get("DVR_VLA_MEDIUM") == "1",
                     "set DVR_VLA_MEDIUM=1 (about two minutes and 4 GB of memory)")
class MediumGolden(unittest.TestCase):
    def test_reference_still_produces_the_committed_slices(self):
        from dvr_model import golden_vla
        res = golden_vla.run("medium", 1, "q4_0_x16", "q4_0_x16", lambda m: None, tolerance=False)
        out = res["out"]
        with ModelFile(os.path.join(REPO, "tests", "golden", "vla_medium", "golden.dvr")) as g:
            idx = {k: np.array(g.array("slice." + k)) for k in (
                "clip_tokens", "visual_tokens", "vision_channels", "llm_channels")}
            got = {"clip_features.slice": out["clip_features"][:, idx["clip_tokens"]][
                       :, :, idx["vision_channels"]],
                   "visual_tokens.slice": out["visual_tokens"][:, idx["visual_tokens"]][
                       :, :, idx["llm_channels"]],
                   "action_hidden": out["action_hidden"], "traj_vla": out["traj_vla"],
                   "vla_scores": out["vla_scores"]}
            for name, a in got.items():
                want = np.array(g.array(name))
                np.testing.assert_allclose(a, want, rtol=0,
                                           atol=1e-4 * max(1.0, float(np.abs(want).max())),
                                           err_msg=name)
            self.assertEqual(g.metadata["golden.model_file_sha256"], res["model_sha"])
            self.assertEqual(g.metadata["golden.arbiter"], out["arbiter"])


if __name__ == "__main__":
    unittest.main()
