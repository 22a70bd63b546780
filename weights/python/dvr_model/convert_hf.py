"""Converts Hugging Face safetensors checkpoints of the VLA branch's parts into a model file
(weights/VLA.md "Real weights").

    scripts/dvr-model convert-hf --config full \
        --clip clip-vit-large-patch14-336/ --llm vicuna-7b-v1.5/ --llava llava-v1.5-7b/ \
        [--heads diffvla_heads.safetensors] [--tokenizer vicuna-7b-v1.5/tokenizer.model] \
        [--prompt-file prompt.txt] --llm-weights q4_0 --out vla.dvr

Each input is a .safetensors file, a sharded checkpoint's *.safetensors.index.json, or a folder
holding either. Names are brought to the reference's (vla_weights.param_specs) by NAME_RULES;
tensors the branch does not use (CLIP's text tower and last block, lm_head, ...) are ignored.
Later inputs override earlier ones in the order --clip, --llm, --llava, --heads (a LLaVA
checkpoint carries its own fine-tuned LLM). fp16 and bf16 weights are widened to float32 exactly,
then packed or quantised like seeded ones. The project's own parts (driving adapter, action
queries, waypoint head) have no public weights: unless --heads supplies them they are seeded from
--seed, and diffvla_pp.vla.weights_source says so; the projector has to come from --llava.

Each input's config.json is checked against --config (check_configs) and its eps / RoPE theta /
positions go into the file. PyTorch pickle checkpoints are refused (safetensors.py). Every input
file's SHA-256 is recorded under diffvla_pp.provenance.*.
"""

import dataclasses
import difflib
import json
import os
import re
import sys

from dvr_model import export_vla, safetensors
from dvr_model.golden import file_digest
from dvr_model.reference.vla_config import vla_config
from dvr_model.vla_weights import ArrayWeights, SeededWeights, param_specs

# (prefix in a checkpoint, prefix in the reference), first match wins.
NAME_RULES = (
    ("model.vision_tower.vision_tower.vision_model.", "vision_model."),  # LLaVA (original)
    ("model.vision_tower.vision_model.", "vision_model."),               # llava-hf, newer
    ("vision_tower.vision_model.", "vision_model."),                     # llava-hf
    ("model.mm_projector.0.", "multi_modal_projector.linear_1."),        # LLaVA (original)
    ("model.mm_projector.2.", "multi_modal_projector.linear_2."),
    ("mm_projector.0.", "multi_modal_projector.linear_1."),
    ("mm_projector.2.", "multi_modal_projector.linear_2."),
    ("model.multi_modal_projector.", "multi_modal_projector."),          # llava-hf, newer
    ("model.language_model.", "model."),                                 # llava-hf, newer
    ("language_model.model.", "model."),                                 # llava-hf
    ("", ""),
)
# Checkpoint tensors the branch has no use for; anything else left over is listed as unused.
IGNORED = re.compile(r"^(text_model\.|text_projection\.|visual_projection\.|logit_scale$|"
                     r"(language_model\.)?lm_head\.|.*rotary_emb\.inv_freq$|.*position_ids$)")
OWN_PARTS = ("driving_adapter.", "action_queries", "waypoint_head.")
PROJECTOR = "multi_modal_projector."
SOURCE_ORDER = ("clip", "llm", "llava", "heads")


class ConvertError(ValueError):
    """A checkpoint the converter refuses; the message says which input and why."""


def reference_name(name):
    for theirs, ours in NAME_RULES:
        if name.startswith(theirs):
            return ours + name[len(theirs):]
    return name


def needed_names(cfg):
    """Reference names the exporter reads: every parameter but the CLIP tower's blocks past the
    feature layer and its post_layernorm."""
    skip = tuple(f"vision_model.encoder.layers.{i}." for i in range(cfg.vision_layers,
                                                                     cfg.vision_tower_layers))
    return [p.name for p in param_specs(cfg)
            if not p.name.startswith(skip) and not p.name.startswith("vision_model.post_layernorm")]


# ----------------------------------------------------------------------------------------------
# config.json

# Hugging Face's defaults for the fields checked, used where a config.json leaves one out (as
# transformers itself would).
CLIP_VISION_DEFAULTS = dict(hidden_size=768, intermediate_size=3072, num_hidden_layers=12,
                            num_attention_heads=12, image_size=224, patch_size=32,
                            hidden_act="quick_gelu", layer_norm_eps=1e-5)
LLAMA_DEFAULTS = dict(vocab_size=32000, hidden_size=4096, intermediate_size=11008,
                      num_hidden_layers=32, num_attention_heads=32, num_key_value_heads=None,
                      hidden_act="silu", max_position_embeddings=2048, rms_norm_eps=1e-6,
                      rope_theta=10000.0, rope_scaling=None)
# The ranges graph/builders/vla.cpp accepts for the values the file takes from a checkpoint.
EPS_RANGE, THETA_RANGE, POSITIONS_RANGE = (1e-12, 0.1), (2.0, 1e8), (1, 1 << 20)


def config_folder(path):
    return path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))


def read_json_object(where):
    """The JSON object in the file `where`; a ConvertError naming it otherwise."""
    try:
        with open(where, encoding="utf-8") as f:
            c = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConvertError(f"{where}: not JSON: {e}") from None
    if not isinstance(c, dict):
        raise ConvertError(f"{where}: not a JSON object")
    return c


def read_config(path):
    """(config.json path, its object) of the folder holding an input, or (None, None)."""
    where = os.path.join(config_folder(path), "config.json")
    if not os.path.isfile(where):
        return None, None
    return where, read_json_object(where)


class _Checker:
    """Compares one config (section) with what --config needs, adding each mismatch to
    `problems` so that one error can name them all."""

    def __init__(self, problems, section, values, defaults, cfg_name):
        self.problems, self.section, self.cfg_name = problems, section, cfg_name
        self.values = dict(defaults)
        self.values.update(values)

    def field(self, key):
        return self.section + key

    def get(self, key):
        return self.values.get(key)

    def expect(self, key, want, why=None):
        got = self.get(key)
        if got != want:
            self.problems.append(f"{self.field(key)} is {json.dumps(got)}, the {self.cfg_name} "
                                 f"config needs {json.dumps(want)}" + (f" ({why})" if why else ""))

    def number(self, key, lo, hi, integer=False):
        got = self.get(key)
        ok = isinstance(got, int) if integer else isinstance(got, (int, float))
        if isinstance(got, bool) or not ok or not lo <= got <= hi:
            self.problems.append(f"{self.field(key)} is {json.dumps(got)}, the runtime accepts "
                                 f"{'an integer' if integer else 'a number'} in "
                                 f"[{lo:g}, {hi:g}]")
            return lo
        return got


def check_vision(problems, section, values, cfg, found):
    c = _Checker(problems, section, values, CLIP_VISION_DEFAULTS, cfg.name)
    c.expect("hidden_size", cfg.vision_dim)
    c.expect("intermediate_size", cfg.vision_mlp_dim)
    c.expect("num_hidden_layers", cfg.vision_tower_layers)
    c.expect("num_attention_heads", cfg.vision_heads)
    c.expect("image_size", cfg.input_size)
    c.expect("patch_size", cfg.patch_size)
    c.expect("hidden_act", "quick_gelu", "the runtime's CLIP MLP is x * sigmoid(1.702 x)")
    found["vision_norm_eps"] = float(c.number("layer_norm_eps", *EPS_RANGE))


def check_llama(problems, section, values, cfg, found):
    c = _Checker(problems, section, values, LLAMA_DEFAULTS, cfg.name)
    c.expect("hidden_size", cfg.llm_dim)
    c.expect("intermediate_size", cfg.llm_ffn_dim)
    c.expect("num_hidden_layers", cfg.llm_layers)
    c.expect("num_attention_heads", cfg.llm_heads)
    if c.get("num_key_value_heads") is None:  # LLaMA's default: one KV head per query head
        c.values["num_key_value_heads"] = c.get("num_attention_heads")
    c.expect("num_key_value_heads", cfg.llm_kv_heads)
    c.expect("vocab_size", cfg.vocab_size)
    c.expect("hidden_act", "silu", "the runtime's LLM FFN is silu(gate) * up")
    scaling = c.get("rope_scaling")
    kind = scaling.get("rope_type", scaling.get("type")) if isinstance(scaling, dict) else None
    if scaling is not None and kind != "default":
        problems.append(f"{c.field('rope_scaling')} is {json.dumps(scaling)}, the runtime "
                        "implements plain RoPE only (rope_scaling null)")
    found["rms_norm_eps"] = float(c.number("rms_norm_eps", *EPS_RANGE))
    found["rope_theta"] = float(c.number("rope_theta", *THETA_RANGE))
    found["llm_max_positions"] = int(c.number("max_position_embeddings", *POSITIONS_RANGE,
                                              integer=True))


def check_llava(problems, values, cfg, found):
    """llava-hf (LlavaForConditionalGeneration: vision_config, text_config) or the original
    LLaVA (LlavaLlamaForCausalLM: LLaMA fields plus mm_*)."""
    def expect(key, want, why):
        got = values.get(key, want)
        if got != want:
            problems.append(f"{key} is {json.dumps(got)}, the runtime needs {json.dumps(want)} "
                            f"({why})")
    layer_why = "the visual features are the second-to-last CLIP block's output"
    if "text_config" in values or "vision_config" in values or values.get("model_type") == "llava":
        check_vision(problems, "vision_config.", values.get("vision_config") or {}, cfg, found)
        check_llama(problems, "text_config.", values.get("text_config") or {}, cfg, found)
        expect("vision_feature_layer", -2, layer_why)
        expect("vision_feature_select_strategy", "default", "the class token is dropped")
        expect("projector_hidden_act", "gelu", "the projector is linear, gelu, linear")
    else:
        check_llama(problems, "", values, cfg, found)
        expect("mm_vision_select_layer", -2, layer_why)
        expect("mm_vision_select_feature", "patch", "the class token is dropped")
        expect("mm_projector_type", "mlp2x_gelu", "the projector is linear, gelu, linear")
        expect("mm_hidden_size", cfg.vision_dim, "the projector's input is the CLIP width")


def check_preprocessor(where, p, cfg, found):
    """CLIPImageProcessor's preprocessor_config.json: the input size must be the config's; the
    normalisation (on the 0-1 scale there) goes into the file on the runtime's 0-255 scale."""
    def size_of(key):
        v = p.get(key)
        if isinstance(v, dict):
            v = v.get("height", v.get("shortest_edge"))
        return v
    size = size_of("crop_size") if p.get("do_center_crop", True) and "crop_size" in p \
        else size_of("size")
    if size is not None and size != cfg.input_size:
        raise ConvertError(f"{where}: the processed image size is {json.dumps(size)}, the "
                           f"{cfg.name} config needs {cfg.input_size}")
    if p.get("do_normalize", True) is not True:
        raise ConvertError(f"{where}: do_normalize is {json.dumps(p.get('do_normalize'))}; the "
                           "runtime always normalises with image_mean / image_std")
    factor = p.get("rescale_factor", 1.0 / 255.0)
    if not isinstance(factor, (int, float)) or abs(factor - 1.0 / 255.0) > 1e-9:
        raise ConvertError(f"{where}: rescale_factor is {json.dumps(factor)}; the runtime "
                           "scales pixels by 1/255")
    for key, lo in (("image_mean", 0.0), ("image_std", 1e-3)):
        v = p.get(key)
        if v is None:
            continue
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, (int, float)) and lo <= 255.0 * x <= 255.0 for x in v)):
            raise ConvertError(f"{where}: {key} is {json.dumps(v)}; the runtime needs 3 values "
                               f"in [{lo / 255.0:g}, 1] (one per RGB channel)")
        found[key] = tuple(float(x) * 255.0 for x in v)


def check_configs(cfg, inputs):
    """Reads each input's config.json (and a CLIP or LLaVA folder's preprocessor_config.json)
    and checks them against cfg. Returns (cfg with the checkpoints' eps / theta / positions /
    normalisation, {kind: [the files read]})."""
    found, configs = {}, {}
    for kind in SOURCE_ORDER:
        path = inputs.get(kind)
        if not path or kind == "heads":
            continue
        where, c = read_config(path)
        configs[kind] = [where] if where else []
        pre = os.path.join(config_folder(path), "preprocessor_config.json")
        if kind in ("clip", "llava") and os.path.isfile(pre):
            check_preprocessor(pre, read_json_object(pre), cfg, found)
            configs[kind].append(pre)
        if c is None:
            continue
        problems = []
        if kind == "clip":
            vision = c.get("vision_config") if isinstance(c.get("vision_config"), dict) else c
            check_vision(problems, "vision_config." if vision is not c else "", vision, cfg,
                         found)
        elif kind == "llm":
            text = c.get("text_config") if isinstance(c.get("text_config"), dict) else c
            check_llama(problems, "text_config." if text is not c else "", text, cfg, found)
        else:
            check_llava(problems, c, cfg, found)
        if problems:
            raise ConvertError(f"{where}: " + "; ".join(problems))
    return dataclasses.replace(cfg, **found), configs


# ----------------------------------------------------------------------------------------------
# Provenance


def revision_of(folder, config):
    """The Hugging Face commit a folder was downloaded at, when it says: a hub cache snapshot
    folder is named by it; `huggingface-cli download --local-dir` leaves it as the first line of
    .cache/huggingface/download/<file>.metadata; some config.json files carry _commit_hash."""
    base = os.path.basename(os.path.normpath(folder))
    if re.fullmatch(r"[0-9a-f]{40}", base):
        return base
    meta = os.path.join(folder, ".cache", "huggingface", "download")
    if os.path.isdir(meta):
        for n in sorted(os.listdir(meta)):
            if n.endswith(".metadata"):
                with open(os.path.join(meta, n), encoding="utf-8", errors="replace") as f:
                    first = f.readline().strip()
                if re.fullmatch(r"[0-9a-f]{40}", first):
                    return first
    if config and isinstance(config.get("_commit_hash"), str):
        return config["_commit_hash"]
    return None


def input_files(path, opened):
    """The checkpoint files an input was read from: index json and shards (the caller adds
    the configs)."""
    files = [f.path for f in opened]
    if os.path.isdir(path):
        files += [os.path.join(path, n) for n in sorted(os.listdir(path))
                  if n.endswith(safetensors.INDEX_SUFFIX)]
    elif path.endswith(".json"):
        files.append(path)
    return sorted(set(os.path.abspath(f) for f in files))


# ----------------------------------------------------------------------------------------------


def collect(cfg, inputs, seed, say, configs=None, files=None):
    """inputs: source kind -> path. Returns (ArrayWeights, open files, description, provenance
    {kind: (files, revision)}). Files are opened into `files` when given, so that the caller can
    close them also when this raises."""
    wanted = set(p.name for p in param_specs(cfg))
    files = [] if files is None else files
    arrays, origin, provenance, unused_all = {}, {}, {}, []
    configs = configs or {}
    for kind in SOURCE_ORDER:
        path = inputs.get(kind)
        if not path:
            continue
        tensors, opened = safetensors.open_checkpoint(path)
        files.extend(opened)
        used, unused = 0, []
        for name, a in tensors.items():
            ref = reference_name(name)
            if ref in wanted:
                arrays[ref], origin[ref] = a, kind
                used += 1
            elif not IGNORED.match(name):
                unused.append(name)
        say(f"{kind}: {path}: {len(tensors)} tensors, {used} used")
        if unused:
            say(f"{kind}: not used ({len(unused)}): " + ", ".join(unused[:8])
                + (", ..." if len(unused) > 8 else ""))
        unused_all += unused
        listed = input_files(path, opened) + list(configs.get(kind, ()))
        _, c = read_config(path) if configs.get(kind) else (None, None)
        provenance[kind] = (listed, revision_of(config_folder(path), c))
    needed = needed_names(cfg)
    missing = [n for n in needed if n not in arrays and not n.startswith(OWN_PARTS)]
    if missing and all(n.startswith(PROJECTOR) for n in missing) and not inputs.get("llava"):
        raise ConvertError(
            "CLIP and the LLM alone have no projector (multi_modal_projector.*): pass --llava "
            "with a LLaVA-1.5 checkpoint; it maps CLIP features into the LLM's embedding space, "
            "and a seeded one would feed the LLM visual tokens unrelated to the image")
    if missing:
        shown = ", ".join(missing[:6]) + (f", ... ({len(missing)} in all)" if len(missing) > 6
                                          else "")
        hint = ""
        close = difflib.get_close_matches(missing[0], [reference_name(n) for n in unused_all],
                                          n=1, cutoff=0.8)
        if close:
            raw = next(n for n in unused_all if reference_name(n) == close[0])
            hint = f" (a checkpoint has '{raw}': misspelt or renamed?)"
        raise ConvertError(f"the checkpoints lack weights the {cfg.name} VLA needs: {shown}{hint}")
    seeded = [n for n in needed if n not in arrays]
    parts = sorted({origin[n] for n in needed if n in origin}, key=SOURCE_ORDER.index)
    description = "converted from " + ", ".join(
        f"{k} {os.path.basename(os.path.normpath(inputs[k]))}" for k in parts)
    fallback = None
    if seeded:
        description += f"; driving adapter, action queries and waypoint head seeded (seed {seed})"
        fallback = SeededWeights(cfg, seed)
        say(f"seeded (no checkpoint has them): {len(seeded)} tensors of the project's own heads")
    return ArrayWeights(arrays, description, fallback), files, description, provenance


PROVENANCE_KEY = "diffvla_pp.provenance."


def provenance_writer(provenance, tokenizer=None):
    """Adds diffvla_pp.provenance.<kind>.files ("<name> sha256:<hex>" per input file) and
    .revision when known; names only, as full paths say nothing about another machine."""
    def write(w):
        for kind in SOURCE_ORDER:
            if kind not in provenance:
                continue
            listed, revision = provenance[kind]
            w.set_string_array(f"{PROVENANCE_KEY}{kind}.files",
                               [f"{os.path.basename(f)} sha256:{file_digest(f)}" for f in listed])
            if revision:
                w.set_string(f"{PROVENANCE_KEY}{kind}.revision", revision)
        if tokenizer:
            w.set_string_array(PROVENANCE_KEY + "tokenizer.files",
                               [f"{os.path.basename(tokenizer)} sha256:{file_digest(tokenizer)}"])
    return write


def convert(cfg, inputs, out_path, attn_layout, ffn_layout, prompt, seed=1, branches=("vla",),
            progress=None, vision_layout=None, tokenizer=None):
    from dvr_model.export import export_model
    say = progress or (lambda m: None)
    for kind in SOURCE_ORDER:
        if inputs.get(kind) and not os.path.exists(inputs[kind]):
            raise ConvertError(f"--{kind} {inputs[kind]}: no such file or folder")
    cfg, configs = check_configs(cfg, inputs)
    for kind, read in configs.items():
        if not any(r.endswith(os.sep + "config.json") for r in read):
            say(f"{kind}: no config.json beside {inputs[kind]}: the {cfg.name} config's "
                "hyper-parameters are assumed")
    files = []
    try:
        src, _, _, provenance = collect(cfg, inputs, seed, say, configs, files)
        return export_model(cfg.name, branches, seed, out_path, src, prompt, attn_layout,
                            ffn_layout, say, vision_layout=vision_layout, vla_cfg=cfg,
                            extra_metadata=provenance_writer(provenance, tokenizer))
    finally:
        for f in files:
            f.close()


def main(args):
    import argparse
    from dvr_model.export import parse_branches
    p = argparse.ArgumentParser(prog="scripts/dvr-model convert-hf",
                                description="Convert CLIP / LLaVA-1.5 / Vicuna safetensors into "
                                            "a model file.")
    export_vla.add_arguments(p)
    for kind, what in (("clip", "CLIP ViT-L/14-336 (CLIPModel or CLIPVisionModel)"),
                       ("llm", "Vicuna-7B v1.5 (LlamaForCausalLM)"),
                       ("llava", "LLaVA-1.5 (projector, and its LLM / vision tower if present)"),
                       ("heads", "the driving adapter, action queries and waypoint head")):
        p.add_argument("--" + kind, help=f"{what}: .safetensors, index json or folder")
    p.add_argument("--branches", default="vla",
                   help="vla (default) or e2e,vla: add the E2E branch with seeded weights")
    a = p.parse_args(args)
    cfg = vla_config(a.config)
    attn, ffn = export_vla.layouts_from_args(a.llm_weights, a.attn_weights)
    say = None if a.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    convert(cfg, {k: getattr(a, k) for k in SOURCE_ORDER}, a.out, attn, ffn,
            export_vla.prompt_from_args(cfg, a), a.seed, parse_branches(a.branches), say,
            vision_layout=export_vla.VISION_CHOICES[a.vision_weights], tokenizer=a.tokenizer)
    return 0
