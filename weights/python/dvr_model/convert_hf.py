"""Converts Hugging Face safetensors checkpoints of the VLA branch's parts into a model file
(weights/VLA.md "Real weights").

    python3 -m dvr_model convert-hf --config full \
        --clip clip-vit-large-patch14-336/ --llm vicuna-7b-v1.5/ [--llava llava-v1.5-7b/] \
        [--heads diffvla_heads.safetensors] [--tokenizer vicuna-7b-v1.5/tokenizer.model] \
        --llm-weights q4_0 --out vla.dvr

Each input is a .safetensors file, a sharded checkpoint's *.safetensors.index.json, or a folder
holding either. Names are brought to the reference's (vla_weights.param_specs) by NAME_RULES;
tensors the branch does not use (CLIP's text tower and last block, lm_head, ...) are ignored.
Later inputs override earlier ones in the order --clip, --llm, --llava, --heads (a LLaVA
checkpoint carries its own fine-tuned LLM). fp16 and bf16 weights are widened to float32 exactly,
then packed or quantised like seeded ones. The project's own parts (driving adapter, action
queries, waypoint head) have no public weights: unless --heads supplies them they are seeded from
--seed, and diffvla_pp.vla.weights_source says so.
"""

import os
import sys

from dvr_model import export_vla, safetensors
from dvr_model.reference.vla_config import vla_config
from dvr_model.vla_weights import ArrayWeights, SeededWeights, param_specs

# (prefix in a checkpoint, prefix in the reference), first match wins.
NAME_RULES = (
    ("model.vision_tower.vision_tower.vision_model.", "vision_model."),  # LLaVA (original)
    ("vision_tower.vision_model.", "vision_model."),                     # llava-hf
    ("model.mm_projector.0.", "multi_modal_projector.linear_1."),        # LLaVA (original)
    ("model.mm_projector.2.", "multi_modal_projector.linear_2."),
    ("mm_projector.0.", "multi_modal_projector.linear_1."),
    ("mm_projector.2.", "multi_modal_projector.linear_2."),
    ("language_model.model.", "model."),                                 # llava-hf
    ("", ""),
)
OWN_PARTS = ("driving_adapter.", "action_queries", "waypoint_head.")
SOURCE_ORDER = ("clip", "llm", "llava", "heads")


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


def collect(cfg, inputs, seed, say):
    """inputs: source kind -> path. Returns (ArrayWeights, open files, description)."""
    wanted = set(p.name for p in param_specs(cfg))
    arrays, origin, files = {}, {}, []
    for kind in SOURCE_ORDER:
        path = inputs.get(kind)
        if not path:
            continue
        tensors, opened = safetensors.open_checkpoint(path)
        files += opened
        used = 0
        for name, a in tensors.items():
            ref = reference_name(name)
            if ref in wanted:
                arrays[ref], origin[ref] = a, kind
                used += 1
        say(f"{kind}: {path}: {len(tensors)} tensors, {used} used")
    needed = needed_names(cfg)
    missing = [n for n in needed if n not in arrays and not n.startswith(OWN_PARTS)]
    if missing:
        shown = ", ".join(missing[:6]) + (f", ... ({len(missing)} in all)" if len(missing) > 6
                                          else "")
        raise ValueError(f"the checkpoints lack weights the {cfg.name} VLA needs: {shown}")
    seeded = [n for n in needed if n not in arrays]
    parts = sorted({origin[n] for n in needed if n in origin}, key=SOURCE_ORDER.index)
    description = "converted from " + ", ".join(
        f"{k} {os.path.basename(os.path.normpath(inputs[k]))}" for k in parts)
    fallback = None
    if seeded:
        description += f"; driving adapter, action queries and waypoint head seeded (seed {seed})"
        fallback = SeededWeights(cfg, seed)
        say(f"seeded (no checkpoint has them): {len(seeded)} tensors of the project's own heads")
    return ArrayWeights(arrays, description, fallback), files, description


def convert(cfg, inputs, out_path, attn_layout, ffn_layout, prompt, seed=1, branches=("vla",),
            progress=None, vision_layout=None):
    from dvr_model.export import export_model
    say = progress or (lambda m: None)
    src, files, _ = collect(cfg, inputs, seed, say)
    try:
        return export_model(cfg.name, branches, seed, out_path, src, prompt, attn_layout,
                            ffn_layout, say, vision_layout=vision_layout)
    finally:
        for f in files:
            f.close()


def main(args):
    import argparse
    from dvr_model.export import parse_branches
    p = argparse.ArgumentParser(prog="python3 -m dvr_model convert-hf",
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
            vision_layout=export_vla.VISION_CHOICES[a.vision_weights])
    return 0
