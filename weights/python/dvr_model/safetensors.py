"""Reading and writing safetensors files (the Hugging Face weight format), standard library and
numpy only.

A file is: an unsigned 64-bit little-endian header length n, n bytes of UTF-8 JSON
`{"<name>": {"dtype": "F32", "shape": [...], "data_offsets": [begin, end]}, ...,
"__metadata__": {"<key>": "<string>"}}` (optionally padded with spaces), then the data buffer;
offsets are relative to the buffer's start, little-endian, row-major. A sharded checkpoint is
several such files and `<prefix>.safetensors.index.json` whose "weight_map" names the file
holding each tensor.

    with SafetensorsFile("model.safetensors") as f:
        w = f.tensor("model.norm.weight")          # numpy view into the mapping (BF16: wrapper)
    tensors = open_checkpoint(path)                  # file, index json or folder -> name -> view
    write("out.safetensors", {"x": np.zeros(3, np.float32)}, metadata={"format": "pt"})
"""

import json
import mmap
import os
import struct

import numpy as np

_NUMPY = {"F64": "<f8", "F32": "<f4", "F16": "<f2", "I64": "<i8", "I32": "<i4", "I16": "<i2",
          "I8": "i1", "U8": "u1", "U16": "<u2", "U32": "<u4", "U64": "<u8", "BOOL": "?"}
_ELEMENT_BYTES = {"BF16": 2, **{k: np.dtype(v).itemsize for k, v in _NUMPY.items()}}
_FROM_NUMPY = {np.dtype(v): k for k, v in _NUMPY.items()}
MAX_HEADER_BYTES = 100 << 20
INDEX_SUFFIX = ".safetensors.index.json"
# PyTorch's own checkpoints are pickles (zip archives holding one since torch 1.6). Unpickling runs
# whatever code the file names, and torch 1.13's torch.load has no weights_only guard, so they are
# refused rather than read.
PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".ckpt", ".pkl", ".bin.index.json")
CONVERT_FIRST = ("convert to safetensors first (a PyTorch pickle checkpoint is not read: loading "
                 "one can run arbitrary code)")


def pickle_kind(head):
    """'a zip archive' / 'a pickle' when the first bytes are those of torch.save's formats."""
    if head.startswith(b"PK\x03\x04"):
        return "a zip archive (torch.save)"
    if len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5:  # PROTO opcode, protocols 2-5
        return "a pickle (torch.save)"
    return None


class SafetensorsError(ValueError):
    """A file that is not valid safetensors; the message names the file and the problem."""


class BF16:
    """A bfloat16 tensor as its uint16 bit patterns (numpy has no bfloat16). Slicing the first
    axis gives another BF16; vla_weights.to_float32 widens it exactly."""

    def __init__(self, bits):
        self.bits = bits

    @property
    def shape(self):
        return self.bits.shape

    @property
    def ndim(self):
        return self.bits.ndim

    def __getitem__(self, index):
        return BF16(self.bits[index])

    def to_float32(self):
        return (np.asarray(self.bits, dtype=np.uint16).astype(np.uint32) << np.uint32(16)).view(
            np.float32)


def bf16_from_float32(a):
    """Rounds float32 values to bfloat16 (nearest even; finite inputs) -> BF16."""
    u = np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)
    rounded = (u + np.uint32(0x7FFF) + ((u >> np.uint32(16)) & np.uint32(1))) >> np.uint32(16)
    return BF16(rounded.astype(np.uint16))


class SafetensorsFile:
    """A safetensors file mapped read-only; tensor() returns zero-copy views."""

    def __init__(self, path):
        self.path = os.fspath(path)
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < 8:
                raise SafetensorsError(f"{self.path}: {size} bytes, too short for a header")
            self._map = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            self._parse(size)
        except BaseException:
            self._map.close()
            raise

    def _fail(self, msg):
        raise SafetensorsError(f"{self.path}: {msg}")

    def _parse(self, size):
        kind = pickle_kind(bytes(self._map[:8]))
        if kind:
            self._fail(f"{kind}, not safetensors; {CONVERT_FIRST}")
        (n,) = struct.unpack_from("<Q", self._map, 0)
        if n > MAX_HEADER_BYTES:
            self._fail(f"header length {n} is more than {MAX_HEADER_BYTES} bytes: not safetensors")
        if 8 + n > size:
            self._fail(f"truncated: header length {n} does not fit the file's {size} bytes")
        try:
            header = json.loads(bytes(self._map[8:8 + n]).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            self._fail(f"header is not JSON: {e}")
        if not isinstance(header, dict):
            self._fail("header is not a JSON object")
        self.metadata = header.pop("__metadata__", {}) or {}
        if not isinstance(self.metadata, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in self.metadata.items()):
            self._fail("__metadata__ must map strings to strings")
        self._data_start = 8 + n
        buffer_bytes = size - self._data_start
        self.entries = {}
        spans = []
        for name, e in header.items():
            if not isinstance(e, dict) or set(e) != {"dtype", "shape", "data_offsets"}:
                self._fail(f"tensor '{name}': needs exactly dtype, shape and data_offsets")
            dtype, shape, offsets = e["dtype"], e["shape"], e["data_offsets"]
            if dtype not in _ELEMENT_BYTES:
                self._fail(f"tensor '{name}': unsupported dtype {dtype!r}")
            if not isinstance(shape, list) or not all(
                    isinstance(d, int) and d >= 0 for d in shape):
                self._fail(f"tensor '{name}': shape {shape!r} is not a list of sizes")
            if (not isinstance(offsets, list) or len(offsets) != 2
                    or not all(isinstance(o, int) for o in offsets)):
                self._fail(f"tensor '{name}': data_offsets {offsets!r} is not [begin, end]")
            begin, end = offsets
            nbytes = int(np.prod(shape, dtype=np.int64)) * _ELEMENT_BYTES[dtype]
            if 0 <= begin and end - begin == nbytes and end > buffer_bytes:
                # A consistent header over too little data: a download or copy cut short.
                self._fail(f"truncated: tensor '{name}' ends at byte {end} of the data, the "
                           f"file holds only {buffer_bytes} bytes of data")
            if not 0 <= begin <= end <= buffer_bytes or end - begin != nbytes:
                self._fail(f"tensor '{name}': data_offsets [{begin}, {end}] do not hold "
                           f"{nbytes} bytes inside the {buffer_bytes}-byte buffer")
            self.entries[name] = (dtype, tuple(shape), begin, end)
            spans.append((begin, end, name))
        spans.sort()
        for (b0, e0, n0), (b1, e1, n1) in zip(spans, spans[1:]):
            if b1 < e0:
                self._fail(f"tensors '{n0}' and '{n1}' overlap")

    def close(self):
        """Unmaps the file, or leaves that to the last tensor view still alive (arrays handed
        out keep the mapping valid while they exist)."""
        try:
            self._map.close()
        except BufferError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def keys(self):
        return list(self.entries)

    def tensor(self, name):
        if name not in self.entries:
            self._fail(f"tensor '{name}' is missing")
        dtype, shape, begin, end = self.entries[name]
        start = self._data_start + begin
        if dtype == "BF16":
            return BF16(np.frombuffer(self._map, dtype="<u2", count=(end - begin) // 2,
                                      offset=start).reshape(shape))
        count = (end - begin) // _ELEMENT_BYTES[dtype]
        return np.frombuffer(self._map, dtype=_NUMPY[dtype], count=count,
                             offset=start).reshape(shape)


def open_checkpoint(path):
    """name -> tensor view for a safetensors file, a sharded index json, or a folder holding one
    of those (every *.safetensors.index.json in it, else every *.safetensors). Returns (tensors,
    files): `files` keeps the mappings open."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise SafetensorsError(f"{path}: no such file or folder")
    if path.endswith(PICKLE_SUFFIXES):
        raise SafetensorsError(f"{path}: a PyTorch checkpoint, not safetensors; {CONVERT_FIRST}")
    if os.path.isdir(path):
        names = sorted(os.listdir(path))
        index = [n for n in names if n.endswith(INDEX_SUFFIX)]
        parts = index or [n for n in names if n.endswith(".safetensors")]
        if not parts:
            pickles = [n for n in names if n.endswith(PICKLE_SUFFIXES)]
            if pickles:
                raise SafetensorsError(f"{path}: no .safetensors files, only PyTorch checkpoints "
                                       f"({', '.join(pickles[:3])}); {CONVERT_FIRST}")
            raise SafetensorsError(f"{path}: no .safetensors files")
        tensors, files = {}, []
        for n in parts:
            t, f = open_checkpoint(os.path.join(path, n))
            for k in t:
                if k in tensors:
                    raise SafetensorsError(f"{path}: tensor '{k}' is in more than one file")
            tensors.update(t)
            files += f
        return tensors, files
    if path.endswith(".json"):
        try:
            with open(path, encoding="utf-8") as f:
                index = json.load(f)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise SafetensorsError(f"{path}: not a JSON index: {e}") from None
        weight_map = index.get("weight_map") if isinstance(index, dict) else None
        if not isinstance(weight_map, dict) or not all(
                isinstance(v, str) for v in weight_map.values()):
            raise SafetensorsError(f"{path}: no weight_map of tensor names to shard files")
        folder = os.path.dirname(path)
        shards = list(dict.fromkeys(weight_map.values()))
        absent = [s for s in shards if not os.path.isfile(os.path.join(folder, s))]
        if absent:
            raise SafetensorsError(f"{path}: shard {absent[0]} is missing"
                                   + (f" ({len(absent)} of {len(shards)} shards are)"
                                      if len(absent) > 1 else f" (one of {len(shards)})"))
        opened = {}
        tensors = {}
        try:
            for name, shard in weight_map.items():
                if shard not in opened:
                    opened[shard] = SafetensorsFile(os.path.join(folder, shard))
                if name not in opened[shard].entries:
                    raise SafetensorsError(f"{path}: tensor '{name}' is not in its shard {shard}")
                tensors[name] = opened[shard].tensor(name)
        except BaseException:
            for f in opened.values():
                f.close()
            raise
        return tensors, list(opened.values())
    f = SafetensorsFile(path)
    return {k: f.tensor(k) for k in f.keys()}, [f]


def write(path, tensors, metadata=None):
    """Writes name -> numpy array (or BF16) in the given order, header padded to 8 bytes."""
    header, blobs, offset = {}, [], 0
    for name, a in tensors.items():
        if isinstance(a, BF16):
            dtype, data = "BF16", np.ascontiguousarray(a.bits, dtype="<u2")
        else:
            data = np.ascontiguousarray(a)
            key = data.dtype.newbyteorder("<") if data.dtype.byteorder == ">" else data.dtype
            if key not in _FROM_NUMPY:
                raise SafetensorsError(f"tensor '{name}': numpy dtype {data.dtype} has no "
                                       "safetensors dtype")
            dtype = _FROM_NUMPY[key]
            data = data.astype(_NUMPY[dtype], copy=False)
        raw = data.tobytes()
        header[name] = {"dtype": dtype, "shape": list(data.shape),
                        "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    tmp = f"{os.fspath(path)}.tmp.{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for raw in blobs:
            f.write(raw)
    os.replace(tmp, path)


def write_sharded(folder, prefix, tensors, shard_bytes, metadata=None):
    """Writes tensors as `<prefix>-0000i-of-0000n.safetensors` shards of about shard_bytes each
    and `<prefix>.safetensors.index.json`, as Hugging Face's save_pretrained does. Returns the
    index path."""
    shards, current, size = [], {}, 0
    for name, a in tensors.items():
        nbytes = (a.bits.nbytes if isinstance(a, BF16) else np.asarray(a).nbytes)
        if current and size + nbytes > shard_bytes:
            shards.append(current)
            current, size = {}, 0
        current[name] = a
        size += nbytes
    if current:
        shards.append(current)
    weight_map, total = {}, 0
    for i, shard in enumerate(shards):
        fname = f"{prefix}-{i + 1:05d}-of-{len(shards):05d}.safetensors"
        write(os.path.join(folder, fname), shard, metadata)
        for name, a in shard.items():
            weight_map[name] = fname
            total += a.bits.nbytes if isinstance(a, BF16) else np.asarray(a).nbytes
    index = os.path.join(folder, prefix + INDEX_SUFFIX)
    with open(index, "w") as f:
        json.dump({"metadata": {"total_size": total}, "weight_map": weight_map}, f, indent=2)
    return index
