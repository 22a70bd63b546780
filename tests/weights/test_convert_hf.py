"""`dvr_model convert-hf` on checkpoints laid out as Hugging Face publishes them (weights/VLA.md
"Real weights"): single files and sharded ones with config.json, bf16, the original LLaVA and both
llava-hf naming schemes convert to the direct export of the same weights (and plan, given the
diffvla tool); conflicting config.json fields, PyTorch pickle checkpoints, missing shards and
truncated files fail with exit status 2 and one `dvr_model: error:` line.

    PYTHONPATH=weights/python /usr/bin/python3 tests/weights/test_convert_hf.py [path/to/diffvla]
"""

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import unittest

import numpy as np

from dvr_model import ModelFile, qlayouts, safetensors
from dvr_model.export import export_model
from dvr_model.reference.vla_config import (COMMAND_TEXT, PROMPT_PREFIX_TEXT, default_prompt_text,
                                            synthetic_prompt, vla_config)
from dvr_model.vla_weights import SeededWeights, param_specs

TINY = vla_config("tiny")
try:
    import sentencepiece  # noqa: F401 - scripts/install_deps.sh installs it
    HAVE_SENTENCEPIECE = True
except ImportError:
    HAVE_SENTENCEPIECE = False
SEED = 3
DIFFVLA = sys.argv.pop(1) if len(sys.argv) > 1 and not sys.argv[1].startswith("-") else None
# Keys that name the inputs, and the checksum covering them.
PROVENANCE_DEPENDENT = ("general.name", "general.description", "diffvla_pp.vla.weights_source",
                        "dvr.metadata.crc32")

CLIP_CONFIG = {"model_type": "clip", "architectures": ["CLIPModel"],
               "text_config": {"hidden_size": 16},
               "vision_config": {"hidden_size": 32, "intermediate_size": 128,
                                 "num_hidden_layers": 2, "num_attention_heads": 4,
                                 "image_size": 28, "patch_size": 14, "hidden_act": "quick_gelu",
                                 "layer_norm_eps": 1e-5}}
LLAMA_CONFIG = {"model_type": "llama", "architectures": ["LlamaForCausalLM"], "hidden_size": 64,
                "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 4,
                "num_key_value_heads": 4, "vocab_size": 128, "hidden_act": "silu",
                "rms_norm_eps": 1e-5, "rope_theta": 10000.0, "rope_scaling": None,
                "max_position_embeddings": 256}


# CLIPImageProcessor's settings for OpenAI's CLIP, at the tiny config's image size.
PREPROCESSOR = {"crop_size": {"height": 28, "width": 28}, "do_center_crop": True,
                "do_normalize": True, "do_rescale": True, "rescale_factor": 1 / 255,
                "image_mean": [0.48145466, 0.4578275, 0.40821073],
                "image_std": [0.26862954, 0.26130258, 0.27577711], "size": {"shortest_edge": 28}}


def weights():
    src = SeededWeights(TINY, SEED)
    return {p.name: src.rows(p.name) for p in param_specs(TINY)}


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f)


class ConvertHf(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.sd = weights()
        cls.direct = os.path.join(cls.tmp.name, "direct.dvr")
        export_model("tiny", ("vla",), SEED, cls.direct, SeededWeights(TINY, SEED),
                     synthetic_prompt(TINY), qlayouts.Q4_0_X16, qlayouts.Q4_0_X16)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def part(self, prefix, rename=lambda n: n, convert=lambda a: a):
        return {rename(k): convert(v) for k, v in self.sd.items() if k.startswith(prefix)}

    def folder(self, name, tensors=None, config=None, shard_bytes=None):
        d = os.path.join(self.tmp.name, name)
        os.makedirs(d)
        if tensors is not None:
            if shard_bytes:
                safetensors.write_sharded(d, "model", tensors, shard_bytes)
            else:
                safetensors.write(os.path.join(d, "model.safetensors"), tensors,
                                  {"format": "pt"})
        if config is not None:
            write_json(os.path.join(d, "config.json"), config)
        return d

    def own_heads(self):
        d = self.folder(f"heads{len(os.listdir(self.tmp.name))}")
        path = os.path.join(d, "heads.safetensors")
        safetensors.write(path, {k: v for k, v in self.sd.items()
                                 if k.startswith(("driving_adapter.", "waypoint_head.",
                                                  "action_queries"))})
        return path

    def clip(self, name="clip", config=CLIP_CONFIG, convert=lambda a: a, preprocessor=None):
        t = self.part("vision_model.", convert=convert)
        t["text_model.embeddings.token_embedding.weight"] = np.zeros((5, 16), np.float32)
        t["logit_scale"] = np.array(4.6, np.float32)
        d = self.folder(name, t, config)
        if preprocessor is not None:
            write_json(os.path.join(d, "preprocessor_config.json"), preprocessor)
        return d

    def vicuna(self, name="vicuna", config=LLAMA_CONFIG, convert=lambda a: a, shard_bytes=40000):
        t = self.part("model.", convert=convert)
        t["lm_head.weight"] = np.zeros((TINY.vocab_size, TINY.llm_dim), np.float32)
        return self.folder(name, t, config, shard_bytes)

    def projector(self, name="llava"):
        """The original LLaVA's mm_projector, as its checkpoint names it."""
        return self.folder(name, {
            "model.mm_projector." + ("0" if "linear_1" in k else "2") + k[k.rindex("."):]: v
            for k, v in self.part("multi_modal_projector.").items()})

    def run_tool(self, *args, path_first=()):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(list(path_first) + sys.path))
        return subprocess.run([sys.executable, "-m", "dvr_model", "convert-hf", "--config",
                               "tiny", "--seed", str(SEED), *args], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def convert_ok(self, name, *args):
        out = os.path.join(self.tmp.name, name + ".dvr")
        r = self.run_tool(*args, "--out", out)
        self.assertEqual(r.returncode, 0, r.stderr)
        return out, r.stderr

    def assert_refused(self, pattern, *args, path_first=()):
        out = os.path.join(self.tmp.name, "refused.dvr")
        r = self.run_tool(*args, "--out", out, path_first=path_first)
        self.assertEqual(r.returncode, 2, r.stderr)
        lines = r.stderr.strip().splitlines()
        self.assertTrue(lines and lines[-1].startswith("dvr_model: error: "), r.stderr)
        self.assertNotIn("Traceback", r.stderr)
        self.assertRegex(lines[-1], pattern)
        self.assertFalse(os.path.exists(out))
        return lines[-1]

    def assert_same_as_direct(self, path):
        with ModelFile(self.direct) as x, ModelFile(path) as y:
            self.assertEqual([t.name for t in x.tensors], [t.name for t in y.tensors])
            for t in x.tensors:
                self.assertEqual(bytes(x.tensor_bytes(t)), bytes(y.tensor_bytes(t.name)), t.name)
            for k, v in x.metadata.items():
                if k not in PROVENANCE_DEPENDENT:
                    self.assertEqual(y.metadata[k], v, k)
            return dict(y.metadata)

    def assert_plans(self, path):
        if DIFFVLA:
            r = subprocess.run([DIFFVLA, "plan", path], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("vla.", r.stdout)  # the VLA branch's nodes are in the plan

    # ---- conversions that work

    def test_single_files_and_shards_with_configs_convert_to_the_direct_export(self):
        out, log = self.convert_ok("good", "--clip", self.clip("c1", preprocessor=PREPROCESSOR),
                                   "--llm", self.vicuna("v1"),
                                   "--llava", self.projector("p1"), "--heads", self.own_heads())
        md = self.assert_same_as_direct(out)
        self.assertNotIn("seeded", md["diffvla_pp.vla.weights_source"])
        self.assertNotIn("not used", log)  # CLIP's text tower and lm_head are known extras
        self.assert_plans(out)

    def test_bf16_shards_convert_to_the_export_of_the_rounded_weights(self):
        bf16 = safetensors.bf16_from_float32
        out, _ = self.convert_ok("bf16", "--clip", self.clip("c2", convert=bf16),
                                 "--llm", self.vicuna("v2", convert=bf16),
                                 "--llava", self.projector("p2"), "--heads", self.own_heads())
        with ModelFile(out) as f:
            got = np.array(f.array("vla.llm.embed_tokens.weight"))
        want = bf16(self.sd["model.embed_tokens.weight"]).to_float32()
        np.testing.assert_array_equal(got, want)
        self.assert_plans(out)

    def test_llava_hf_names_older_scheme(self):
        t = self.part("vision_model.", lambda n: "vision_tower." + n)
        t.update(self.part("multi_modal_projector."))
        t.update(self.part("model.", lambda n: "language_model." + n))
        t["language_model.lm_head.weight"] = np.zeros((TINY.vocab_size, TINY.llm_dim), np.float32)
        cfg = {"model_type": "llava", "vision_config": CLIP_CONFIG["vision_config"],
               "text_config": LLAMA_CONFIG, "vision_feature_layer": -2,
               "vision_feature_select_strategy": "default", "projector_hidden_act": "gelu"}
        d = self.folder("llava_hf_old", t, cfg, shard_bytes=60000)
        out, log = self.convert_ok("llava_hf_old", "--llava", d, "--heads", self.own_heads())
        self.assertNotIn("not used", log)
        self.assert_same_as_direct(out)

    def test_llava_hf_names_newer_scheme(self):
        t = self.part("vision_model.", lambda n: "model.vision_tower." + n)
        t.update(self.part("multi_modal_projector.", lambda n: "model." + n))
        t.update(self.part("model.", lambda n: "model.language_model." + n[len("model."):]))
        t["lm_head.weight"] = np.zeros((TINY.vocab_size, TINY.llm_dim), np.float32)
        cfg = {"model_type": "llava", "vision_config": CLIP_CONFIG["vision_config"],
               "text_config": LLAMA_CONFIG}
        d = self.folder("llava_hf_new", t, cfg)
        out, log = self.convert_ok("llava_hf_new", "--llava", d, "--heads", self.own_heads())
        self.assertNotIn("not used", log)
        self.assert_same_as_direct(out)
        self.assert_plans(out)

    def test_original_llava_names_and_config(self):
        t = self.part("vision_model.", lambda n: "model.vision_tower.vision_tower." + n)
        t.update(self.part("model."))
        t.update({"model.mm_projector." + ("0" if "linear_1" in k else "2") + k[k.rindex("."):]:
                  v for k, v in self.part("multi_modal_projector.").items()})
        cfg = dict(LLAMA_CONFIG, model_type="llava_llama", mm_vision_select_layer=-2,
                   mm_projector_type="mlp2x_gelu", mm_hidden_size=32)
        d = self.folder("llava_orig", t, cfg)
        out, _ = self.convert_ok("llava_orig", "--llava", d, "--heads", self.own_heads())
        self.assert_same_as_direct(out)

    def test_the_checkpoints_eps_theta_and_positions_are_recorded(self):
        llm = dict(LLAMA_CONFIG, rms_norm_eps=1e-6, rope_theta=500000.0,
                   max_position_embeddings=64)
        clip = dict(CLIP_CONFIG, vision_config=dict(CLIP_CONFIG["vision_config"],
                                                    layer_norm_eps=1e-6))
        out, _ = self.convert_ok("own_hyper", "--clip", self.clip("c3", clip),
                                 "--llm", self.vicuna("v3", llm), "--llava", self.projector("p3"))
        with ModelFile(out) as f:
            md = f.metadata
        self.assertAlmostEqual(md["diffvla_pp.vla.llm.rms_norm_eps"], 1e-6, delta=1e-12)
        self.assertEqual(md["diffvla_pp.vla.llm.rope_theta"], 500000.0)
        self.assertEqual(md["diffvla_pp.vla.llm.max_positions"], 64)
        self.assertAlmostEqual(md["diffvla_pp.vla.vision.norm_eps"], 1e-6, delta=1e-12)
        self.assert_plans(out)

    def test_the_processors_normalisation_is_recorded_on_the_0_255_scale(self):
        pre = dict(PREPROCESSOR, image_mean=[0.5, 0.5, 0.5], image_std=[0.25, 0.25, 0.25])
        clip = self.clip("c15", preprocessor=pre)
        out, _ = self.convert_ok("normalisation", "--clip", clip, "--llm", self.vicuna("v15"),
                                 "--llava", self.projector("p15"))
        with ModelFile(out) as f:
            md = f.metadata
            files = md["diffvla_pp.provenance.clip.files"]
        self.assertEqual(list(md["diffvla_pp.vla.image_mean"]), [127.5] * 3)
        self.assertEqual(list(md["diffvla_pp.vla.image_std"]), [63.75] * 3)
        self.assertIn("preprocessor_config.json", [e.split(" ")[0] for e in files])
        self.assert_refused(r"preprocessor_config\.json: the processed image size is 336, the "
                            r"tiny config needs 28", "--clip", self.clip(
                                "c16", preprocessor=dict(PREPROCESSOR, crop_size=336)),
                            "--llm", self.vicuna("v16"), "--llava", self.projector("p16"))

    def test_provenance_lists_every_input_file_with_its_sha256_and_the_revision(self):
        import hashlib
        rev = "0123456789abcdef0123456789abcdef01234567"
        snap = os.path.join(self.tmp.name, "models--x--clip", "snapshots")
        os.makedirs(snap)
        clip = os.path.join(snap, rev)
        shutil.move(self.clip("c4"), clip)
        llm = self.vicuna("v4")
        out, _ = self.convert_ok("provenance", "--clip", clip, "--llm", llm,
                                 "--llava", self.projector("p4"))
        with ModelFile(out) as f:
            md = f.metadata
        self.assertEqual(md["diffvla_pp.provenance.clip.revision"], rev)
        self.assertNotIn("diffvla_pp.provenance.llm.revision", md)
        self.assertNotIn("diffvla_pp.provenance.llava.revision", md)
        listed = md["diffvla_pp.provenance.llm.files"]
        want = sorted(os.listdir(llm))
        self.assertEqual(sorted(e.split(" ")[0] for e in listed), want)
        for e in listed:
            name, digest = e.split(" sha256:")
            with open(os.path.join(llm, name), "rb") as fh:
                self.assertEqual(digest, hashlib.sha256(fh.read()).hexdigest(), name)

    def tokenizer(self):
        """A small SentencePiece model trained on the default prompt texts (LLaMA's special ids:
        0 unk, 1 BOS, 2 EOS)."""
        import io
        import sentencepiece
        texts = [line.split(": ", 1)[1] for line in default_prompt_text().splitlines()]
        model = io.BytesIO()
        sentencepiece.SentencePieceTrainer.train(
            sentence_iterator=iter(texts * 20), model_writer=model, vocab_size=80,
            model_type="bpe", minloglevel=2)
        path = os.path.join(self.folder(f"tok{len(os.listdir(self.tmp.name))}"), "tokenizer.model")
        with open(path, "wb") as f:
            f.write(model.getvalue())
        return path, sentencepiece.SentencePieceProcessor(model_file=path)

    @unittest.skipUnless(HAVE_SENTENCEPIECE, "python3-sentencepiece is not installed")
    def test_tokenizer_encodes_the_prompt_file_and_the_defaults_for_pieces_it_omits(self):
        tok, sp = self.tokenizer()
        prompt = os.path.join(self.tmp.name, "prompt.txt")
        with open(prompt, "w") as f:
            f.write("# the left turn worded differently\n\ncommand.left: Turn left now.\n")
        out, _ = self.convert_ok("tokenized", "--clip", self.clip("c11"),
                                 "--llm", self.vicuna("v11"), "--llava", self.projector("p11"),
                                 "--tokenizer", tok, "--prompt-file", prompt)
        with ModelFile(out) as f:
            md = f.metadata
        key = "diffvla_pp.vla.prompt."
        self.assertEqual(list(md[key + "command_ids.left"]), sp.encode("Turn left now."))
        self.assertEqual(list(md[key + "command_ids.right"]), sp.encode(COMMAND_TEXT["right"]))
        self.assertEqual(list(md[key + "prefix_ids"]), sp.encode(PROMPT_PREFIX_TEXT))
        self.assertRegex(md[key + "source"], r"^sentencepiece sha256:[0-9a-f]{64}; prompt file "
                         r"prompt\.txt sha256:[0-9a-f]{64}$")
        self.assertRegex(md["diffvla_pp.provenance.tokenizer.files"][0],
                         r"^tokenizer\.model sha256:[0-9a-f]{64}$")
        self.assert_plans(out)
        with open(prompt, "a") as f:
            f.write("command.sideways: Fly.\n")
        self.assert_refused(r"prompt\.txt:4: unknown piece 'command\.sideways'",
                            "--clip", self.clip("c12"), "--llm", self.vicuna("v12"),
                            "--llava", self.projector("p12"), "--tokenizer", tok,
                            "--prompt-file", prompt)

    def test_a_prompt_file_without_tokenizer_is_refused(self):
        prompt = os.path.join(self.tmp.name, "lonely_prompt.txt")
        with open(prompt, "w") as f:
            f.write("prefix: Drive.\n")
        self.assert_refused(r"--prompt-file needs --tokenizer", "--clip", self.clip("c17"),
                            "--llm", self.vicuna("v17"), "--prompt-file", prompt)

    def test_tokenizer_without_sentencepiece_names_the_debian_package(self):
        blocked = self.folder("no_sentencepiece")
        with open(os.path.join(blocked, "sentencepiece.py"), "w") as f:
            f.write("raise ImportError('No module named sentencepiece')\n")
        tok = os.path.join(self.tmp.name, "any.model")
        with open(tok, "wb") as f:
            f.write(b"x")
        self.assert_refused(r"--tokenizer needs Debian's python3-sentencepiece", "--clip",
                            self.clip("c13"), "--llm", self.vicuna("v13"),
                            "--llava", self.projector("p13"), "--tokenizer", tok,
                            path_first=[blocked])

    def test_a_local_dir_download_records_its_revision(self):
        rev = "89abcdef0123456789abcdef0123456789abcdef"
        llava = self.projector("p14")
        meta = os.path.join(llava, ".cache", "huggingface", "download")
        os.makedirs(meta)
        with open(os.path.join(meta, "model.safetensors.metadata"), "w") as f:
            f.write(f"{rev}\n\"etag\"\n1700000000.0\n")
        out, _ = self.convert_ok("local_dir", "--clip", self.clip("c14"),
                                 "--llm", self.vicuna("v14"), "--llava", llava)
        with ModelFile(out) as f:
            self.assertEqual(f.metadata["diffvla_pp.provenance.llava.revision"], rev)

    # ---- refusals

    def test_a_malformed_command_line_is_one_line_too(self):
        r = self.run_tool("--clip", self.tmp.name)  # no --out
        self.assertEqual(r.returncode, 2)
        self.assertEqual(len(r.stderr.strip().splitlines()), 1, r.stderr)
        self.assertRegex(r.stderr, r"^dvr_model: error: .*convert-hf: the following arguments "
                                   r"are required: --out")

    def test_a_conflicting_config_is_refused_naming_field_and_values(self):
        llava = self.projector("p5")
        cases = [("hidden_act", "gelu", r"config\.json: hidden_act is \"gelu\", the tiny config "
                  r"needs \"silu\""),
                 ("rope_scaling", {"type": "linear", "factor": 2.0},
                  r"rope_scaling is .*linear.*plain RoPE only"),
                 ("num_key_value_heads", 2, r"num_key_value_heads is 2, the tiny config needs 4"),
                 ("vocab_size", 32000, r"vocab_size is 32000, the tiny config needs 128"),
                 ("rope_theta", 1e9, r"rope_theta is 1000000000.0, the runtime accepts")]
        for i, (key, value, pattern) in enumerate(cases):
            with self.subTest(key=key):
                llm = self.vicuna(f"bad{i}", dict(LLAMA_CONFIG, **{key: value}), shard_bytes=None)
                self.assert_refused(pattern, "--clip", self.clip(f"cb{i}"), "--llm", llm,
                                    "--llava", llava)
        # The Vicuna folder: every conflicting field is named in the one line.
        llm = self.vicuna("bad_all", dict(LLAMA_CONFIG, rms_norm_eps=1e-6, rope_theta=500000.0,
                                          rope_scaling={"type": "linear", "factor": 2.0},
                                          max_position_embeddings=64, hidden_act="gelu",
                                          num_hidden_layers=32))
        line = self.assert_refused(r"num_hidden_layers is 32, the tiny config needs 2; "
                                   r"hidden_act is \"gelu\".*; rope_scaling is", "--clip",
                                   self.clip("cball"), "--llm", llm, "--llava", llava)
        self.assertNotIn("rms_norm_eps", line)  # a value the runtime takes, not a conflict
        clip = dict(CLIP_CONFIG, vision_config=dict(CLIP_CONFIG["vision_config"], image_size=336))
        self.assert_refused(r"vision_config\.image_size is 336, the tiny config needs 28",
                            "--clip", self.clip("cbad", clip), "--llm", self.vicuna("v5"),
                            "--llava", llava)

    def test_clip_and_vicuna_without_llava_are_refused_asking_for_it(self):
        self.assert_refused(r"no projector .*pass --llava", "--clip", self.clip("c6"),
                            "--llm", self.vicuna("v6"))

    def test_pytorch_pickle_checkpoints_are_refused(self):
        d = self.folder("pickled")
        for n in ("pytorch_model-00001-of-00002.bin", "pytorch_model-00002-of-00002.bin"):
            with open(os.path.join(d, n), "wb") as f:
                f.write(b"PK\x03\x04" + bytes(60))
        write_json(os.path.join(d, "pytorch_model.bin.index.json"),
                   {"weight_map": {"model.norm.weight": "pytorch_model-00002-of-00002.bin"}})
        for where in (d, os.path.join(d, "pytorch_model.bin.index.json")):
            self.assert_refused(r"convert to safetensors first", "--clip", self.clip(
                f"c7{len(where)}"), "--llm", where, "--llava", self.projector(f"p7{len(where)}"))
        single = os.path.join(self.folder("projector_bin"), "mm_projector.bin")
        with open(single, "wb") as f:
            f.write(b"PK\x03\x04" + bytes(60))
        self.assert_refused(r"mm_projector\.bin: a PyTorch checkpoint.*convert to safetensors "
                            r"first", "--clip", self.clip("c7s"), "--llm", self.vicuna("v7s"),
                            "--llava", single)
        disguised = os.path.join(self.folder("disguised"), "model.safetensors")
        with open(disguised, "wb") as f:
            f.write(b"\x80\x02}q\x00" + bytes(60))
        self.assert_refused(r"a pickle .*convert to safetensors first", "--llm", disguised)

    def test_a_missing_shard_is_named(self):
        llm = self.vicuna("v8")
        shards = sorted(n for n in os.listdir(llm) if n.endswith(".safetensors"))
        os.remove(os.path.join(llm, shards[-1]))
        self.assert_refused(r"model\.safetensors\.index\.json: shard " + re.escape(shards[-1])
                            + r" is missing", "--clip", self.clip("c8"), "--llm", llm)

    def test_a_truncated_file_is_named(self):
        clip = self.clip("c9")
        path = os.path.join(clip, "model.safetensors")
        size = os.path.getsize(path)
        with open(path, "r+b") as f:
            f.truncate(size - 100)
        self.assert_refused(r"model\.safetensors: truncated: tensor '.*' ends at byte",
                            "--clip", clip, "--llm", self.vicuna("v9"))
        with open(path, "r+b") as f:
            f.truncate(100)  # inside the JSON header
        self.assert_refused(r"model\.safetensors: truncated: header length \d+ does not fit "
                            r"the file's 100 bytes", "--clip", clip, "--llm", self.vicuna("v9b"))

    def test_a_misspelt_tensor_is_listed_unused_and_hinted(self):
        t = self.part("vision_model.")
        t["vision_model.pre_layernorm.weight"] = t.pop("vision_model.pre_layrnorm.weight")
        d = self.folder("c10", t, CLIP_CONFIG)
        out = os.path.join(self.tmp.name, "hint.dvr")
        r = self.run_tool("--clip", d, "--llm", self.vicuna("v10"), "--llava",
                          self.projector("p10"), "--out", out)
        self.assertEqual(r.returncode, 2)
        self.assertIn("clip: not used (1): vision_model.pre_layernorm.weight", r.stderr)
        self.assertIn("vision_model.pre_layrnorm.weight (a checkpoint has "
                      "'vision_model.pre_layernorm.weight'", r.stderr.splitlines()[-1])

    def test_debug_shows_the_traceback(self):
        r = self.run_tool("--llm", os.path.join(self.tmp.name, "absent"), "--out",
                          os.path.join(self.tmp.name, "x.dvr"), "--debug")
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("Traceback", r.stderr)
        r = self.run_tool("--llm", os.path.join(self.tmp.name, "absent"), "--out",
                          os.path.join(self.tmp.name, "x.dvr"))
        self.assertEqual(r.returncode, 2)
        self.assertEqual(r.stderr.strip().splitlines()[-1],
                         f"dvr_model: error: --llm {self.tmp.name}/absent: no such file or "
                         "folder")


if __name__ == "__main__":
    unittest.main()
