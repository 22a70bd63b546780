"""Rewrites committed golden files (tests/golden/*/golden.dvr) in the current model-file format.

    scripts/dvr-model golden-reseal tests/golden/e2e_tiny tests/golden/vla_medium ...

A golden file is a model-format file, and it names the model file its outputs came from by sha256
(`golden.model_file_sha256`). A format change alters both without changing a single output, so
rather than rerunning the reference this re-exports the golden's model with the current exporter
(its config, seed and weight layouts are in the golden's metadata) to get its new sha256, then
writes golden.dvr again: every tensor and every other metadata value as it was, only the sha256
replaced. It checks the rewritten file against the old one before replacing it, and updates the
model size the README quotes if it changed.
"""

import os
import re
import sys
import tempfile

from dvr_model.golden import GOLDEN_FILE, file_digest
from dvr_model.gguf import (KEY_ALIGNMENT, KEY_ARCHITECTURE, Kind, ModelFile, ModelFileError,
                            ModelWriter)

SHA_KEY = "golden.model_file_sha256"

_SETTERS = {Kind.U32: "set_u32", Kind.I64: "set_i64", Kind.F32: "set_f32", Kind.F64: "set_f64",
            Kind.BOOL: "set_bool", Kind.STRING: "set_string"}
_ARRAY_SETTERS = {Kind.I64: "set_i64_array", Kind.F32: "set_f32_array",
                  Kind.STRING: "set_string_array"}


def copy_model_file(src, dst, replace):
    """Writes every caller key (with its kind) and every tensor of the model file `src` to `dst`
    in the current format, with the string values in `replace` (key -> value) substituted.
    `src` may be a format version 1 file. Keys of a kind the writer cannot set are refused."""
    with ModelFile(src, accept_format_1=True) as mf:
        w = ModelWriter()
        for key, value in mf.metadata.items():
            if key in (KEY_ARCHITECTURE, KEY_ALIGNMENT) or key.startswith("dvr."):
                continue  # written by the format
            kind = mf.kinds[key]
            if key in replace:
                if kind != Kind.STRING:
                    raise ModelFileError(f"{src}: metadata key '{key}' is not a string")
                value = replace[key]
            if isinstance(kind, tuple):
                setter = _ARRAY_SETTERS.get(kind[1])
            else:
                setter = _SETTERS.get(kind)
            if setter is None:
                raise ModelFileError(f"{src}: metadata key '{key}' has a kind the writer does not "
                                     "set")
            getattr(w, setter)(key, value)
        for t in mf.tensors:
            w.add_tensor(t.name, bytes(mf.tensor_bytes(t)), layout=t.layout, shape=t.shape,
                         dtype=t.dtype)
        w.write(dst)


def export_golden_model(md, path):
    """Exports the model a golden ran, from the golden's metadata, to `path`."""
    cfg_name, seed = md["golden.config"], int(md["golden.seed"])
    if "golden.llm.attn_weights" in md:  # a VLA golden (golden_vla.run)
        from dvr_model.export import export_model
        from dvr_model.reference.vla_config import synthetic_prompt, vla_config
        from dvr_model.vla_weights import SeededWeights
        vcfg = vla_config(cfg_name)
        export_model(cfg_name, ("e2e", "vla"), seed, path, SeededWeights(vcfg, seed),
                     synthetic_prompt(vcfg), md["golden.llm.attn_weights"],
                     md["golden.llm.ffn_weights"],
                     vision_layout=md.get("golden.vision.linear_weights"))
    else:  # an E2E golden (golden.run)
        from dvr_model.export_e2e import export
        from dvr_model.reference.config import config
        export(config(cfg_name), seed, path)


def _same_content(old_path, new_path, changed):
    """Raises unless the two golden files hold the same tensors (bytes, dtype, shape, layout) and
    the same metadata apart from the format's own keys and `changed`."""
    with ModelFile(old_path, accept_format_1=True) as a, ModelFile(new_path) as b:
        keys = [k for k in a.metadata if not k.startswith("dvr.") and k not in changed]
        for k in keys:
            if (a.kinds[k], a.metadata[k]) != (b.kinds[k], b.metadata[k]):
                raise ModelFileError(f"{new_path}: metadata key '{k}' differs after the rewrite")
        extra = set(b.metadata) - set(a.metadata) - {k for k in b.metadata if k.startswith("dvr.")}
        if extra:
            raise ModelFileError(f"{new_path}: unexpected keys {sorted(extra)}")
        if [t.name for t in a.tensors] != [t.name for t in b.tensors]:
            raise ModelFileError(f"{new_path}: the tensor list differs after the rewrite")
        for ta, tb in zip(a.tensors, b.tensors):
            if ((ta.dtype, ta.shape, ta.layout, ta.crc32) != (tb.dtype, tb.shape, tb.layout,
                                                              tb.crc32)
                    or bytes(a.tensor_bytes(ta)) != bytes(b.tensor_bytes(tb))):
                raise ModelFileError(f"{new_path}: tensor '{ta.name}' differs after the rewrite")


def reseal(golden_dir, progress=lambda m: None):
    """Rewrites golden_dir/golden.dvr as described above; returns (old sha256, new sha256)."""
    path = os.path.join(golden_dir, GOLDEN_FILE)
    with ModelFile(path, accept_format_1=True) as g:
        md = dict(g.metadata)
    with tempfile.TemporaryDirectory() as tmp:
        model_path = os.path.join(tmp, "model.dvr")
        export_golden_model(md, model_path)
        sha, size = file_digest(model_path), os.path.getsize(model_path)
        with ModelFile(model_path, verify_checksums=False) as m:
            vocab = m.metadata.get("diffvla_pp.e2e.plan.vocab_source")
    # Without the vocabulary folder the exporter falls back to a generated vocabulary: another
    # model, which the golden's outputs do not belong to.
    if "golden.vocab_source" in md and vocab != md["golden.vocab_source"]:
        raise ModelFileError(f"{golden_dir}: the exported model's vocabulary is '{vocab}', the "
                             f"golden's '{md['golden.vocab_source']}' (set DVR_VOCAB_DIR)")
    progress(f"{golden_dir}: model {md[SHA_KEY][:12]}... -> {sha[:12]}... ({size} bytes, "
             f"vocabulary {vocab})")
    new_path = path + ".resealed"
    try:
        copy_model_file(path, new_path, {SHA_KEY: sha})
        _same_content(path, new_path, {SHA_KEY})
        os.replace(new_path, path)
    finally:
        if os.path.exists(new_path):
            os.unlink(new_path)
    readme = os.path.join(golden_dir, "README.md")
    if os.path.exists(readme):
        with open(readme) as f:
            text = f.read()
        # golden_vla.readme quotes the model's size as "(N.NN MB, sha256 ...".
        updated = re.sub(r"\(\d+\.\d\d MB, sha256", f"({size / 1e6:.2f} MB, sha256", text)
        if updated != text:
            with open(readme, "w") as f:
                f.write(updated)
            progress(f"{readme}: model size updated to {size / 1e6:.2f} MB")
    return md[SHA_KEY], sha


def main(args):
    import argparse
    p = argparse.ArgumentParser(prog="scripts/dvr-model golden-reseal",
                                description="Rewrite golden files in the current model-file "
                                            "format, with the sha256 of the model the current "
                                            "exporter writes; outputs unchanged.")
    p.add_argument("dirs", nargs="+", help="golden folders (tests/golden/...)")
    a = p.parse_args(args)
    for d in a.dirs:
        reseal(d, lambda m: print(m, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
