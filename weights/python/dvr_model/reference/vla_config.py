"""Configurations of the VLA branch (weights/VLA.md), its prompt token ids and the layout of the
LLM's input sequence. Standard library and numpy only: the exporter and the converter stream the
full-size model without torch.
"""

import dataclasses
import hashlib
import os

import numpy as np

from dvr_model import rng
from dvr_model.reference.config import NAVSIM_CAMERAS

COMMANDS = ("left", "straight", "right", "unknown")
# CLIP's normalisation (OpenAI ViT-L/14-336), on the 0-255 scale.
CLIP_MEAN = (0.48145466 * 255.0, 0.4578275 * 255.0, 0.40821073 * 255.0)
CLIP_STD = (0.26862954 * 255.0, 0.26130258 * 255.0, 0.27577711 * 255.0)

# Sequence element kinds (sequence_layout).
TEXT, VISUAL, ACTION_QUERY = 0, 1, 2

# The prompt, in words: what the tokenizer encodes when the exporter is given one.
PROMPT_PREFIX_TEXT = "You are the planner of an autonomous car. These are its camera views."
VIEW_TAG_TEXT = {
    "CAM_F0": "Front camera:", "CAM_L0": "Front left camera:", "CAM_L1": "Left camera:",
    "CAM_L2": "Rear left camera:", "CAM_R0": "Front right camera:", "CAM_R1": "Right camera:",
    "CAM_R2": "Rear right camera:", "CAM_B0": "Rear camera:",
}
COMMAND_TEXT = {
    "left": "Navigation command: turn left. Plan the next four seconds.",
    "straight": "Navigation command: go straight. Plan the next four seconds.",
    "right": "Navigation command: turn right. Plan the next four seconds.",
    "unknown": "Navigation command: follow the road. Plan the next four seconds.",
}
LLAMA_BOS_ID = 1
FIRST_SYNTHETIC_ID = 3  # LLaMA: 0 <unk>, 1 <s>, 2 </s>
SYNTHETIC_PROMPT_SEED = 0


@dataclasses.dataclass(frozen=True)
class VLAConfig:
    name: str
    cameras: tuple              # views, NAVSIM names, in order
    input_size: int             # square CLIP input (pixels)
    patch_size: int
    vision_dim: int
    vision_heads: int
    vision_mlp_dim: int
    vision_tower_layers: int    # depth of the CLIP tower
    vision_layers: int          # blocks run and stored: the features are their output
    adapter_tokens: int         # visual tokens per view after the adapter
    adapter_hidden: int
    projector_hidden: int
    llm_layers: int
    llm_dim: int
    llm_heads: int
    llm_kv_heads: int
    llm_ffn_dim: int
    vocab_size: int
    llm_max_positions: int
    waypoint_hidden: int
    prefix_tokens: int          # lengths of the synthetic prompt pieces
    view_tag_tokens: int
    command_tokens: int
    action_queries: int = 8
    vision_norm_eps: float = 1e-5
    rms_norm_eps: float = 1e-5
    rope_theta: float = 10000.0
    image_mean: tuple = CLIP_MEAN
    image_std: tuple = CLIP_STD

    @property
    def grid(self):
        return self.input_size // self.patch_size

    @property
    def patches(self):
        return self.grid * self.grid

    @property
    def vision_head_dim(self):
        return self.vision_dim // self.vision_heads

    @property
    def llm_head_dim(self):
        return self.llm_dim // self.llm_heads

    @property
    def qkv_rows(self):
        return (self.llm_heads + 2 * self.llm_kv_heads) * self.llm_head_dim


_FULL = dict(
    cameras=NAVSIM_CAMERAS, input_size=336, patch_size=14, vision_dim=1024, vision_heads=16,
    vision_mlp_dim=4096, vision_tower_layers=24, vision_layers=23, adapter_tokens=128,
    adapter_hidden=128, projector_hidden=4096, llm_layers=32, llm_dim=4096, llm_heads=32,
    llm_kv_heads=32, llm_ffn_dim=11008, vocab_size=32000, llm_max_positions=4096,
    waypoint_hidden=256, prefix_tokens=16, view_tag_tokens=4, command_tokens=12)

# Full widths everywhere (every GEMM shape of the full model), few layers, two views.
_MEDIUM = dict(_FULL, cameras=("CAM_F0", "CAM_B0"), vision_tower_layers=4, vision_layers=3,
               llm_layers=2)

_TINY = dict(
    cameras=("CAM_F0", "CAM_B0"), input_size=28, patch_size=14, vision_dim=32, vision_heads=4,
    vision_mlp_dim=128, vision_tower_layers=2, vision_layers=1, adapter_tokens=2,
    adapter_hidden=2, projector_hidden=64, llm_layers=2, llm_dim=64, llm_heads=4,
    llm_kv_heads=4, llm_ffn_dim=128, vocab_size=128, llm_max_positions=256, waypoint_hidden=16,
    prefix_tokens=3, view_tag_tokens=2, command_tokens=2)

CONFIG_NAMES = ("tiny", "medium", "full")


def vla_config(name):
    table = {"tiny": _TINY, "medium": _MEDIUM, "full": _FULL}
    if name not in table:
        raise ValueError(f"unknown config '{name}' (one of {', '.join(CONFIG_NAMES)})")
    cfg = VLAConfig(name, **table[name])
    if cfg.vision_layers != cfg.vision_tower_layers - 1:
        raise ValueError("the features are the second-to-last block's output")
    return cfg


def parameter_count(cfg):
    """Parameters the model file stores (the CLIP tower's last block and post-norm excluded)."""
    d, f, p = cfg.vision_dim, cfg.vision_mlp_dim, cfg.patch_size
    vision = d * 3 * p * p + d + (1 + cfg.patches) * d + 2 * d + cfg.vision_layers * (
        4 * d + 4 * d * d + 4 * d + 2 * d * f + f + d)
    t, h = cfg.adapter_tokens, cfg.adapter_hidden
    adapter = cfg.patches * h + h + h * h + h + h * t + t
    D, ph = cfg.llm_dim, cfg.projector_hidden
    projector = d * ph + ph + ph * D + D
    llm = cfg.vocab_size * D + D + cfg.llm_layers * (
        2 * D + cfg.qkv_rows * D + D * D + 3 * D * cfg.llm_ffn_dim)
    head = cfg.action_queries * D + D * cfg.waypoint_hidden + cfg.waypoint_hidden + \
        cfg.waypoint_hidden * 3 + 3
    return vision + adapter + projector + llm + head


# ----------------------------------------------------------------------------------------------
# Prompt token ids


@dataclasses.dataclass(frozen=True)
class Prompt:
    bos_id: int
    prefix_ids: tuple
    view_tag_ids: dict   # camera name -> tuple of ids
    command_ids: dict    # command -> tuple of ids
    source: str          # "synthetic" or "sentencepiece sha256:<hex of tokenizer.model>"

    def check(self, cfg):
        for name, ids in [("bos", (self.bos_id,)), ("prefix", self.prefix_ids)] + [
                (f"view tag {c}", self.view_tag_ids[c]) for c in cfg.cameras] + [
                (f"command {c}", self.command_ids[c]) for c in COMMANDS]:
            for i in ids:
                if not 0 <= i < cfg.vocab_size:
                    raise ValueError(f"prompt {name}: token id {i} is outside the vocabulary "
                                     f"of {cfg.vocab_size}")


def synthetic_ids(vocab_size, piece, count):
    """Fixed ids of a synthetic prompt piece: 3 + (bits_i >> 40) mod (V - 3) for i < count, with
    bits_i the dvr_model.rng stream of seed 0 and name "vla.prompt.<piece>"."""
    b = rng.bits(SYNTHETIC_PROMPT_SEED, f"vla.prompt.{piece}", count) >> np.uint64(40)
    return tuple(int(FIRST_SYNTHETIC_ID + v % (vocab_size - FIRST_SYNTHETIC_ID)) for v in b)


def synthetic_prompt(cfg):
    return Prompt(
        bos_id=LLAMA_BOS_ID,
        prefix_ids=synthetic_ids(cfg.vocab_size, "prefix", cfg.prefix_tokens),
        view_tag_ids={c: synthetic_ids(cfg.vocab_size, f"view_tag.{c}", cfg.view_tag_tokens)
                      for c in cfg.cameras},
        command_ids={c: synthetic_ids(cfg.vocab_size, f"command.{c}", cfg.command_tokens)
                     for c in COMMANDS},
        source="synthetic")


def default_prompt_text():
    """The prompt pieces in the --prompt-file format (read_prompt_file)."""
    lines = [f"prefix: {PROMPT_PREFIX_TEXT}"]
    lines += [f"view_tag.{c}: {t}" for c, t in VIEW_TAG_TEXT.items()]
    lines += [f"command.{c}: {COMMAND_TEXT[c]}" for c in COMMANDS]
    return "\n".join(lines) + "\n"


def read_prompt_file(path):
    """Prompt pieces from a text file of `<piece>: <text>` lines, <piece> one of prefix,
    view_tag.<CAM>, command.<cmd>; blank lines and lines starting with # are skipped. Pieces the
    file leaves out keep their default text. Returns (prefix, view tags, commands)."""
    prefix, tags, commands = PROMPT_PREFIX_TEXT, dict(VIEW_TAG_TEXT), dict(COMMAND_TEXT)
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    seen = set()
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        key, sep, text = line.partition(":")
        key, text = key.strip(), text.strip()
        where = f"{path}:{n}"
        if not sep or not text:
            raise ValueError(f"{where}: expected '<piece>: <text>'")
        if key in seen:
            raise ValueError(f"{where}: piece '{key}' given twice")
        seen.add(key)
        if key == "prefix":
            prefix = text
        elif key.startswith("view_tag.") and key[9:] in VIEW_TAG_TEXT:
            tags[key[9:]] = text
        elif key.startswith("command.") and key[8:] in COMMAND_TEXT:
            commands[key[8:]] = text
        else:
            raise ValueError(f"{where}: unknown piece '{key}' (prefix, view_tag.<CAM> with CAM "
                             f"one of {', '.join(VIEW_TAG_TEXT)}, command.<cmd> with cmd one of "
                             f"{', '.join(COMMANDS)})")
    return prefix, tags, commands


def tokenized_prompt(cfg, tokenizer_model, prompt_file=None):
    """The prompt encoded by a LLaMA SentencePiece model (Debian's python3-sentencepiece): every
    piece encoded on its own, without BOS/EOS; BOS is the model's bos_id. prompt_file replaces
    the default texts (read_prompt_file)."""
    try:
        import sentencepiece  # optional dependency, only for real checkpoints
    except ImportError:
        raise ValueError("--tokenizer needs Debian's python3-sentencepiece (scripts/install_deps.sh "
                         "installs it)") from None
    with open(tokenizer_model, "rb") as f:
        data = f.read()
    try:
        sp = sentencepiece.SentencePieceProcessor(model_proto=data)
    except RuntimeError as e:
        raise ValueError(f"{tokenizer_model}: not a SentencePiece model ({e})") from None
    source = f"sentencepiece sha256:{hashlib.sha256(data).hexdigest()}"
    prefix, tags, commands = PROMPT_PREFIX_TEXT, VIEW_TAG_TEXT, COMMAND_TEXT
    if prompt_file:
        prefix, tags, commands = read_prompt_file(prompt_file)
        with open(prompt_file, "rb") as f:
            source += (f"; prompt file {os.path.basename(prompt_file)} "
                       f"sha256:{hashlib.sha256(f.read()).hexdigest()}")

    def enc(text):
        return tuple(int(i) for i in sp.encode(text))
    p = Prompt(bos_id=int(sp.bos_id()), prefix_ids=enc(prefix),
               view_tag_ids={c: enc(tags[c]) for c in cfg.cameras},
               command_ids={c: enc(commands[c]) for c in COMMANDS}, source=source)
    p.check(cfg)
    return p


def command_of(ego_status):
    """The navigation command of the current frame: the first of ego_status[0:4] (left,
    straight, right, unknown) that is > 0.5; "unknown" when none is."""
    for i, c in enumerate(COMMANDS):
        if float(ego_status[i]) > 0.5:
            return c
    return "unknown"


@dataclasses.dataclass(frozen=True)
class SequenceLayout:
    kind: np.ndarray        # int32 [L]: TEXT, VISUAL or ACTION_QUERY
    token_ids: np.ndarray   # int32 [L]: the id of a TEXT element, -1 otherwise
    source_row: np.ndarray  # int32 [L]: VISUAL: view * tokens + t; ACTION_QUERY: the query; else -1
    positions: np.ndarray   # int32 [L]: the RoPE position of every element (0, 1, ..., L - 1)

    @property
    def length(self):
        return int(self.kind.shape[0])

    def action_query_rows(self):
        return np.nonzero(self.kind == ACTION_QUERY)[0]


def sequence_layout(cfg, prompt, command):
    """[BOS, prefix, for each view: its tag then its visual tokens, the command's ids, the action
    queries]; positions 0 .. L - 1 in that order."""
    kind, ids, row = [], [], []

    def text(seq):
        for i in seq:
            kind.append(TEXT)
            ids.append(i)
            row.append(-1)
    text((prompt.bos_id,))
    text(prompt.prefix_ids)
    for v, cam in enumerate(cfg.cameras):
        text(prompt.view_tag_ids[cam])
        for t in range(cfg.adapter_tokens):
            kind.append(VISUAL)
            ids.append(-1)
            row.append(v * cfg.adapter_tokens + t)
    text(prompt.command_ids[command])
    for q in range(cfg.action_queries):
        kind.append(ACTION_QUERY)
        ids.append(-1)
        row.append(q)
    L = len(kind)
    if L > cfg.llm_max_positions:
        raise ValueError(f"the sequence has {L} elements, more than the {cfg.llm_max_positions} "
                         "positions of the LLM")
    i32 = np.int32
    return SequenceLayout(np.array(kind, i32), np.array(ids, i32), np.array(row, i32),
                          np.arange(L, dtype=i32))
