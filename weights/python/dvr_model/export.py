"""One model file holding the E2E branch, the VLA branch or both (weights/E2E.md, weights/VLA.md).

    scripts/dvr-model export --config tiny --branches e2e,vla --seed 1 --llm-weights q4_0 \
        --out model.dvr

The E2E part is export_e2e's (its metadata, then its tensors); the VLA part follows with its
diffvla_pp.vla.* keys and vla.* tensors. `diffvla_pp.branches` lists the branches the file holds.
Both branches take their seeded weights from the same seed (their rng streams are named "e2e.*"
and "vla.*").
"""

import sys
import time

from dvr_model import export_vla
from dvr_model.export_vla import VlaTensor, add_tensors, max_rss_mb
from dvr_model.gguf import ModelWriter

BRANCHES = ("e2e", "vla")


def parse_branches(text):
    branches = tuple(b.strip() for b in text.split(",") if b.strip())
    if not branches or any(b not in BRANCHES for b in branches) or len(set(branches)) != len(
            branches):
        raise ValueError(f"--branches '{text}': a comma-separated subset of {', '.join(BRANCHES)}")
    return tuple(b for b in BRANCHES if b in branches)


def export_model(cfg_name, branches, seed, out_path, vla_source=None, prompt=None,
                 attn_layout=None, ffn_layout=None, progress=None, vision_layout=None,
                 vla_cfg=None, extra_metadata=None):
    """Writes the file. vla_source / prompt / layouts are needed when "vla" is in branches
    (vision_layout: the CLIP encoder linears, gemm_f32_nr16 when None). vla_cfg replaces the
    named VLA config (the converter's, with a checkpoint's eps / theta / positions);
    extra_metadata(writer) adds keys after the branches' own."""
    from dvr_model.reference.vla_config import vla_config
    say = progress or (lambda m: None)
    t0 = time.time()
    w = ModelWriter()
    tensors = []
    if "e2e" in branches:
        import torch  # here, so that VLA-only exports and conversions run without torch
        from dvr_model import export_e2e
        from dvr_model.reference import e2e
        from dvr_model.reference.config import config as e2e_config
        torch.set_num_threads(2)
        cfg = e2e_config(cfg_name)
        model = e2e.build(cfg, seed)
        say(f"built the E2E reference ({cfg_name}, seed {seed}) in {time.time() - t0:.1f} s")
        export_e2e.set_metadata(w, cfg, seed, model.vocab_source)
        tensors += [VlaTensor(t.name, t.layout, "f32", t.shape, t.nbytes, t.produce, t.parameters)
                    for t in export_e2e.file_tensors(model)]
    else:
        export_vla.set_rig_metadata(w, cfg_name, seed)
    w.set_string_array("diffvla_pp.branches", list(branches))
    if "vla" in branches:
        vcfg = vla_cfg or vla_config(cfg_name)
        vision_layout = vision_layout or export_vla.VISION_CHOICES["f32"]
        export_vla.set_metadata(w, vcfg, prompt, attn_layout, ffn_layout, vla_source.description,
                                vision_layout)
        tensors += export_vla.file_tensors(vcfg, vla_source, attn_layout, ffn_layout,
                                           vision_layout)
    what = " + ".join(b.upper() for b in branches)
    converted = "vla" in branches and not vla_source.description.startswith("seeded")
    w.set_string("general.name", f"DiffVLA++ {what} ({cfg_name}, "
                 + ("converted VLA weights)" if converted else f"seed {seed})"))
    w.set_string("general.description",
                 "DiffVLA++ driving planner (weights/E2E.md, weights/VLA.md); "
                 + ("VLA weights " + vla_source.description
                    + (", E2E weights seeded" if "e2e" in branches else "") if converted
                    else "seeded random weights from the PyTorch reference, not a trained model"))
    if extra_metadata:
        extra_metadata(w)
    add_tensors(w, tensors, say, label=what)
    w.write(out_path)
    say(f"wrote {out_path}: {len(tensors)} tensors, "
        f"{sum(t.nbytes for t in tensors) / 1e9:.3f} GB of tensor data, "
        f"{time.time() - t0:.1f} s, peak RSS {max_rss_mb():.0f} MB")
    return tensors


def main(args):
    import argparse
    from dvr_model.reference.vla_config import vla_config
    from dvr_model.vla_weights import SeededWeights
    p = argparse.ArgumentParser(prog="scripts/dvr-model export",
                                description="Export seeded E2E and/or VLA branches into one "
                                            "model file.")
    export_vla.add_arguments(p)
    p.add_argument("--branches", default="e2e,vla", help="e2e, vla or e2e,vla (default)")
    a = p.parse_args(args)
    branches = parse_branches(a.branches)
    vcfg = vla_config(a.config)
    attn, ffn = export_vla.layouts_from_args(a.llm_weights, a.attn_weights)
    export_model(a.config, branches, a.seed, a.out, SeededWeights(vcfg, a.seed),
                 export_vla.prompt_from_args(vcfg, a), attn, ffn,
                 None if a.quiet else lambda m: print(m, file=sys.stderr, flush=True),
                 vision_layout=export_vla.VISION_CHOICES[a.vision_weights])
    return 0
