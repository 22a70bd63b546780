"""The DiffVLA++ model file (weights/FORMAT.md): a GGUF v3 container.

ModelWriter writes it byte for byte as the C++ ModelWriter does (the same calls in the same order
give identical files); ModelFile reads and validates it, for tests and inspection.

    w = ModelWriter()
    w.set_u32("diffvla_pp.llm.n_layers", 32)
    w.add_tensor("vla.llm.layers.0.wq", weight_f32)                        # row_major, from numpy
    w.add_tensor("vla.llm.layers.0.wq_q4", blocks, layout="q4_0_x8", shape=(4096, 4096))
    w.write("model.dvr")

Standard library and numpy only. `scripts/dvr-model FILE` prints a file's contents.
"""

import enum
import mmap
import os
import struct
import sys
import zlib

import numpy as np

GGUF_MAGIC = b"GGUF"
GGUF_VERSION = 3
ALIGNMENT = 64
FORMAT_VERSION = 2  # 2: the metadata checksum (KEY_METADATA_CRC32); version 1 files are refused
ARCHITECTURE = "diffvla_pp"
ROW_MAJOR = "row_major"

MAX_GGUF_DIMS = 4
MAX_TENSOR_NAME_BYTES = 63
MAX_RANK = 8
MAX_KEY_BYTES = 255
MAX_LAYOUT_BYTES = 63
MAX_TENSORS = 1 << 20
MAX_METADATA_ENTRIES = 1 << 20
MAX_ARRAY_ELEMENTS = 1 << 24

KEY_ARCHITECTURE = "general.architecture"
KEY_ALIGNMENT = "general.alignment"
KEY_FORMAT_VERSION = "dvr.format_version"
KEY_TENSOR_DTYPE = "dvr.tensor.dtype"
KEY_TENSOR_LAYOUT = "dvr.tensor.layout"
KEY_TENSOR_RANK = "dvr.tensor.rank"
KEY_TENSOR_SHAPE = "dvr.tensor.shape"
KEY_TENSOR_CRC32 = "dvr.tensor.crc32"
KEY_METADATA_CRC32 = "dvr.metadata.crc32"  # the last entry; CRC-32 of the header outside it

GGML_F32, GGML_F16, GGML_I8, GGML_I32 = 0, 1, 24, 26
GGML_TYPE_SIZE = {GGML_F32: 4, GGML_F16: 2, GGML_I8: 1, GGML_I32: 4}

_CHUNK = 64 << 20  # bytes per write and per CRC update when streaming a tensor


class DType(enum.IntEnum):
    """Element storage of a tensor; the GGUF/ggml type id where one exists."""

    F32 = 0
    F16 = 1
    I8 = 24
    I32 = 26
    U8 = 1000  # project-specific: raw bytes (block-quantised layouts, images, tables)


DTYPE_NAME = {DType.F32: "f32", DType.F16: "f16", DType.I8: "i8", DType.I32: "i32", DType.U8: "u8"}
DTYPE_SIZE = {DType.F32: 4, DType.F16: 2, DType.I8: 1, DType.I32: 4, DType.U8: 1}
DTYPE_NUMPY = {DType.F32: "<f4", DType.F16: "<f2", DType.I8: "i1", DType.I32: "<i4", DType.U8: "u1"}
_NUMPY_DTYPE = {np.dtype(v).newbyteorder("="): k for k, v in DTYPE_NUMPY.items()}


class Kind(enum.IntEnum):
    """GGUF metadata value types."""

    U8 = 0
    I8 = 1
    U16 = 2
    I16 = 3
    U32 = 4
    I32 = 5
    F32 = 6
    BOOL = 7
    STRING = 8
    ARRAY = 9
    U64 = 10
    I64 = 11
    F64 = 12


_SCALAR_FMT = {
    Kind.U8: "<B", Kind.I8: "<b", Kind.U16: "<H", Kind.I16: "<h", Kind.U32: "<I", Kind.I32: "<i",
    Kind.F32: "<f", Kind.BOOL: "<B", Kind.U64: "<Q", Kind.I64: "<q", Kind.F64: "<d",
}


class ModelFileError(ValueError):
    """A model file or a writer call the format cannot accept; the message names the problem."""


def _align_up(x, a=ALIGNMENT):
    return (x + a - 1) // a * a


def _as_dtype(dtype):
    if isinstance(dtype, DType):
        return dtype
    if isinstance(dtype, str):
        for k, v in DTYPE_NAME.items():
            if v == dtype:
                return k
        raise ModelFileError(f"unknown dtype '{dtype}'")
    return DType(dtype)


def _elements(shape):
    n = 1
    for d in shape:
        if d < 0:
            raise ModelFileError(f"negative dimension in shape {list(shape)}")
        n *= d
    return n


def gguf_decl(dtype, layout, shape, nbytes):
    """How a tensor is declared to GGUF tools: (ggml type, dims innermost first)."""
    # ggml divides by every dimension but the first: empty tensors are declared as I8 [0].
    if (dtype != DType.U8 and layout == ROW_MAJOR and len(shape) <= MAX_GGUF_DIMS
            and all(d > 0 for d in shape)):
        dims = [int(d) for d in reversed(shape)] or [1]
        return int(dtype), dims
    return GGML_I8, [int(nbytes)]


def _printable_ascii(s):
    return len(s) > 0 and all(0x21 <= ord(ch) <= 0x7E for ch in s)


# ----------------------------------------------------------------------------------------------
# Writer


class _Tensor:
    __slots__ = ("name", "dtype", "shape", "layout", "nbytes", "source")


def _tensor_bytes(source):
    """A flat little-endian byte view of a tensor's data (numpy array or bytes-like object)."""
    if isinstance(source, np.ndarray):
        a = np.ascontiguousarray(source)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        return memoryview(a.reshape(-1).view(np.uint8))
    return memoryview(source).cast("B")


class ModelWriter:
    """Collects metadata and tensors; write() produces the file atomically."""

    def __init__(self):
        self._meta = {}  # key -> (kind, elem kind or None, value); insertion order is file order
        self._tensors = []
        self._names = set()

    # Metadata setters, the same as the C++ writer's. Setting a key again replaces its value and
    # keeps its place; keys the format writes itself are refused.
    def _set(self, key, kind, elem, value):
        if (not isinstance(key, str) or len(key.encode()) > MAX_KEY_BYTES
                or not _printable_ascii(key)):
            raise ModelFileError(
                f"metadata key '{key}' must be 1 to {MAX_KEY_BYTES} bytes of printable ASCII "
                "without spaces")
        if key in (KEY_ARCHITECTURE, KEY_ALIGNMENT) or key.startswith("dvr."):
            raise ModelFileError(f"metadata key '{key}' is written by the format itself and "
                                 "cannot be set")
        self._meta[key] = (kind, elem, value)

    def set_u32(self, key, v):
        v = int(v)
        if not 0 <= v < 1 << 32:
            raise ModelFileError(f"metadata key '{key}': {v} does not fit in u32")
        self._set(key, Kind.U32, None, v)

    def set_i64(self, key, v):
        v = int(v)
        if not -(1 << 63) <= v < 1 << 63:
            raise ModelFileError(f"metadata key '{key}': {v} does not fit in i64")
        self._set(key, Kind.I64, None, v)

    def set_f32(self, key, v):
        self._set(key, Kind.F32, None, float(v))

    def set_f64(self, key, v):
        self._set(key, Kind.F64, None, float(v))

    def set_bool(self, key, v):
        self._set(key, Kind.BOOL, None, bool(v))

    def set_string(self, key, v):
        self._set(key, Kind.STRING, None, str(v))

    def set_i64_array(self, key, values):
        values = [int(x) for x in values]
        for x in values:
            if not -(1 << 63) <= x < 1 << 63:
                raise ModelFileError(f"metadata key '{key}': {x} does not fit in i64")
        self._set(key, Kind.ARRAY, Kind.I64, values)

    def set_f32_array(self, key, values):
        self._set(key, Kind.ARRAY, Kind.F32, [float(x) for x in values])

    def set_string_array(self, key, values):
        self._set(key, Kind.ARRAY, Kind.STRING, [str(x) for x in values])

    def add_tensor(self, name, data, layout=ROW_MAJOR, shape=None, dtype=None, nbytes=None):
        """Adds a tensor. `data` is a numpy array, a bytes-like object, or a callable returning
        one of those at write() time (so an exporter can produce one tensor at a time).

        dtype defaults to the array's (float32, float16, int8, int32, uint8) or u8 for bytes; with
        an explicit dtype the array's bytes are taken as they are (e.g. uint8 blocks);
        shape defaults to the array's shape (the byte count for bytes). A row_major tensor has
        exactly prod(shape) * dtype size bytes; any other layout has the byte size the layout
        gives, and `shape` is its logical shape. A callable needs dtype and shape, and nbytes
        unless the layout is row_major. The data is not copied: it must not change before
        write()."""
        where = f"tensor '{name}'"
        if (not isinstance(name, str) or len(name.encode()) > MAX_TENSOR_NAME_BYTES
                or not _printable_ascii(name)):
            raise ModelFileError(f"{where} name must be 1 to {MAX_TENSOR_NAME_BYTES} bytes of "
                                 "printable ASCII without spaces")
        if name in self._names:
            raise ModelFileError(f"{where} is already in the file")
        if (not isinstance(layout, str) or not 1 <= len(layout) <= MAX_LAYOUT_BYTES or not all(
                ch.isascii() and (ch.isalnum() or ch in "_.-") for ch in layout)):
            raise ModelFileError(f"{where} layout '{layout}' must be 1 to {MAX_LAYOUT_BYTES} "
                                 "characters of [A-Za-z0-9_.-]")
        if isinstance(data, np.generic):
            data = np.asarray(data)
        if callable(data):
            if dtype is None or shape is None:
                raise ModelFileError(f"{where}: a callable source needs dtype and shape")
        elif isinstance(data, np.ndarray):
            if dtype is None:
                key = data.dtype.newbyteorder("=")
                if key not in _NUMPY_DTYPE:
                    raise ModelFileError(
                        f"{where}: numpy dtype {data.dtype} has no model file dtype (convert to "
                        "float32, float16, int8, int32 or uint8, or pass dtype= for raw bytes)")
                dtype = _NUMPY_DTYPE[key]
            if shape is None:
                shape = data.shape
            nbytes_now = data.nbytes
        else:
            nbytes_now = memoryview(data).nbytes
            if dtype is None:
                dtype = DType.U8
            if shape is None:
                shape = (nbytes_now,)
        dtype = _as_dtype(dtype)
        shape = tuple(int(d) for d in shape)
        if len(shape) > MAX_RANK:
            raise ModelFileError(f"{where} has rank {len(shape)} (at most {MAX_RANK})")
        elements = _elements(shape)
        if elements >= 1 << 63:
            raise ModelFileError(f"{where} has an overflowing shape")
        esize = DTYPE_SIZE[dtype]
        if layout == ROW_MAJOR:
            expect = elements * esize
            actual = nbytes if callable(data) and nbytes is not None else (
                expect if callable(data) else nbytes_now)
            if actual != expect or (nbytes is not None and nbytes != expect):
                raise ModelFileError(
                    f"{where} has {actual} bytes; a row_major {DTYPE_NAME[dtype]} tensor of "
                    f"{elements} elements needs {elements} x {esize}")
            nbytes = expect
        else:
            if nbytes is None:
                if callable(data):
                    raise ModelFileError(f"{where}: a callable source in layout '{layout}' needs "
                                         "nbytes")
                nbytes = nbytes_now
            elif not callable(data) and nbytes != nbytes_now:
                raise ModelFileError(f"{where} has {nbytes_now} bytes, expected {nbytes}")
            if nbytes % esize != 0:
                raise ModelFileError(f"{where} has {nbytes} bytes, not a whole number of "
                                     f"{DTYPE_NAME[dtype]} elements")
        t = _Tensor()
        t.name, t.dtype, t.shape, t.layout, t.nbytes, t.source = (
            name, dtype, shape, layout, int(nbytes), data)
        self._tensors.append(t)
        self._names.add(name)

    def _kvs(self, crcs):
        kvs = [(KEY_ARCHITECTURE, Kind.STRING, None, ARCHITECTURE),
               (KEY_ALIGNMENT, Kind.U32, None, ALIGNMENT),
               (KEY_FORMAT_VERSION, Kind.U32, None, FORMAT_VERSION)]
        kvs += [(k, kind, elem, v) for k, (kind, elem, v) in self._meta.items()]
        ts = self._tensors
        kvs += [(KEY_TENSOR_DTYPE, Kind.ARRAY, Kind.U32, [int(t.dtype) for t in ts]),
                (KEY_TENSOR_LAYOUT, Kind.ARRAY, Kind.STRING, [t.layout for t in ts]),
                (KEY_TENSOR_RANK, Kind.ARRAY, Kind.U32, [len(t.shape) for t in ts]),
                (KEY_TENSOR_SHAPE, Kind.ARRAY, Kind.I64, [d for t in ts for d in t.shape]),
                (KEY_TENSOR_CRC32, Kind.ARRAY, Kind.U32, crcs),
                (KEY_METADATA_CRC32, Kind.U32, None, 0)]  # sealed by _seal
        return kvs

    def _header(self, crcs):
        """The header bytes (not yet sealed), the file offset of the CRC array's first element and
        the checksum entry's (start, value offset, end)."""
        out = bytearray()
        kvs = self._kvs(crcs)
        out += GGUF_MAGIC + struct.pack("<IQQ", GGUF_VERSION, len(self._tensors), len(kvs))
        crc_at = None
        for key, kind, elem, v in kvs:
            seal = (len(out),)
            out += _pack_string(key) + struct.pack("<I", kind)
            seal += (len(out),)
            if kind == Kind.ARRAY:
                out += struct.pack("<IQ", elem, len(v))
                if key == KEY_TENSOR_CRC32:
                    crc_at = len(out)
                if elem == Kind.STRING:
                    for s in v:
                        out += _pack_string(s)
                else:
                    out += np.asarray(v, dtype={Kind.U32: "<u4", Kind.I64: "<i8",
                                                Kind.F32: "<f4"}[elem]).tobytes()
            elif kind == Kind.STRING:
                out += _pack_string(v)
            else:
                out += struct.pack(_SCALAR_FMT[kind], v)
        seal += (len(out),)  # the checksum entry is the last one
        offset = 0
        for t in self._tensors:
            gtype, dims = gguf_decl(t.dtype, t.layout, t.shape, t.nbytes)
            out += _pack_string(t.name) + struct.pack("<I", len(dims))
            out += struct.pack(f"<{len(dims)}Q", *dims) + struct.pack("<IQ", gtype, offset)
            offset = _align_up(offset + t.nbytes)
        out += b"\0" * (_align_up(len(out)) - len(out))
        return out, crc_at, seal

    def write(self, path):
        """Writes the file atomically: a temporary file in the same directory, then rename.
        Tensors are streamed in chunks; their CRC-32s are patched into the header at the end,
        then the header is sealed with the metadata checksum over the patched bytes."""
        path = os.fspath(path)
        header, crc_at, seal = self._header([0] * len(self._tensors))
        tmp = f"{path}.tmp.{os.getpid()}.py"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(header)
                crcs = []
                for t in self._tensors:
                    data = t.source() if callable(t.source) else t.source
                    view = _tensor_bytes(data)
                    if view.nbytes != t.nbytes:
                        raise ModelFileError(f"tensor '{t.name}' produced {view.nbytes} bytes, "
                                             f"expected {t.nbytes}")
                    crc = 0
                    for start in range(0, view.nbytes, _CHUNK):
                        chunk = view[start:start + _CHUNK]
                        crc = zlib.crc32(chunk, crc)
                        f.write(chunk)
                    crcs.append(crc)
                    del view, data
                    f.write(b"\0" * (_align_up(t.nbytes) - t.nbytes))
                crc_bytes = np.asarray(crcs, dtype="<u4").tobytes()
                header[crc_at:crc_at + len(crc_bytes)] = crc_bytes
                _seal(header, seal)
                f.seek(0)
                f.write(header)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise


def _metadata_crc32(header, begin, end):
    """The metadata checksum: CRC-32 of the header bytes before the checksum entry [begin, end)
    and after it, up to the data section."""
    return zlib.crc32(header[end:], zlib.crc32(header[:begin]))


def _seal(header, seal):
    begin, value_at, end = seal
    header[value_at:value_at + 4] = struct.pack("<I", _metadata_crc32(header, begin, end))


def _pack_string(s):
    b = s.encode("utf-8")
    return struct.pack("<Q", len(b)) + b


# ----------------------------------------------------------------------------------------------
# Reader


class TensorInfo:
    __slots__ = ("name", "dtype", "shape", "layout", "offset", "nbytes", "crc32", "ggml_type",
                 "gguf_dims")

    def __repr__(self):
        return (f"TensorInfo({self.name!r}, {DTYPE_NAME[self.dtype]}, {list(self.shape)}, "
                f"{self.layout!r}, offset={self.offset}, nbytes={self.nbytes}, "
                f"crc32=0x{self.crc32:08x})")


class _Cursor:
    def __init__(self, buf, path):
        self.buf, self.pos, self.path = buf, 0, path

    def fail(self, msg):
        raise ModelFileError(f"{self.path}: {msg}")

    def need(self, n, what):
        if n > len(self.buf) - self.pos:
            self.fail(f"truncated: {what} needs {n} bytes at offset {self.pos}, the file has "
                      f"{len(self.buf)} bytes")

    def unpack(self, fmt, what):
        n = struct.calcsize(fmt)
        self.need(n, what)
        v = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += n
        return v[0] if len(v) == 1 else v

    def string(self, what):
        at = self.pos
        n = self.unpack("<Q", what)
        if n > len(self.buf) - self.pos:  # a corrupt length or a cut file: cannot tell which
            self.fail(f"corrupt or truncated: {what} declares {n} bytes (length at offset {at}), "
                      f"more than the {len(self.buf) - self.pos} bytes left of the file's "
                      f"{len(self.buf)}")
        s = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        try:
            return s.decode("utf-8")
        except UnicodeDecodeError:
            self.fail(f"{what} is not UTF-8")


def _read_value(c, kind, key):
    if kind == Kind.STRING:
        return c.string(f"value of '{key}'")
    if kind == Kind.ARRAY:
        elem = c.unpack("<I", f"array type of '{key}'")
        if elem == Kind.ARRAY:
            c.fail(f"metadata key '{key}' is an array of arrays, which this format does not use")
        if elem not in Kind.__members__.values():
            c.fail(f"unknown metadata array element type {elem} for key '{key}'")
        count_at = c.pos
        n = c.unpack("<Q", f"array length of '{key}'")
        size = 8 if elem == Kind.STRING else struct.calcsize(_SCALAR_FMT[Kind(elem)])
        if n > MAX_ARRAY_ELEMENTS:
            c.fail(f"metadata key '{key}' declares {n} array elements (this format allows at most "
                   f"{MAX_ARRAY_ELEMENTS})")
        if n > (len(c.buf) - c.pos) // size:
            c.fail(f"corrupt or truncated: metadata key '{key}' declares {n} array elements "
                   f"(count at offset {count_at}, at least {size} bytes each), more than the "
                   f"{len(c.buf) - c.pos} bytes left of the file's {len(c.buf)}")
        if elem == Kind.STRING:
            return Kind(elem), [c.string(f"element of '{key}'") for _ in range(n)]
        fmt = _SCALAR_FMT[Kind(elem)]
        vals = np.frombuffer(c.buf, dtype=np.dtype(fmt), count=n, offset=c.pos).tolist()
        c.pos += n * size
        if elem == Kind.BOOL:
            if any(v > 1 for v in vals):
                c.fail(f"invalid boolean in '{key}'")
            vals = [bool(v) for v in vals]
        return Kind(elem), vals
    if kind not in _SCALAR_FMT:
        c.fail(f"unknown metadata value type {kind} for key '{key}'")
    v = c.unpack(_SCALAR_FMT[Kind(kind)], f"value of '{key}'")
    if kind == Kind.BOOL:
        if v > 1:
            c.fail(f"invalid boolean value {v} in '{key}'")
        v = bool(v)
    return v


class ModelFile:
    """A model file, mapped read-only, its structure, layout and checksums validated (the C++
    reader is the authority and checks more; this one is for tests and inspection).

    metadata: key -> value (int, float, bool, str, or list); kinds: key -> Kind (arrays as
    (Kind.ARRAY, element Kind)); tensors: TensorInfo list in directory order; metadata_crc32:
    the verified metadata checksum.

    verify_checksums: check the tensors' CRC-32s (the metadata checksum is checked either way).
    accept_format_1: also read a format version 1 file, which has no metadata checksum; only for
    rewriting such a file in the current format (golden.reseal)."""

    def __init__(self, path, verify_checksums=True, accept_format_1=False):
        self.path = os.fspath(path)
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            self._map = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        self._buf = memoryview(self._map)
        try:
            self._parse(verify_checksums, accept_format_1)
        except BaseException:
            self.close()
            raise

    def close(self):
        self._buf.release()
        if isinstance(self._map, mmap.mmap):
            self._map.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _parse(self, verify, accept_format_1):
        c = _Cursor(self._buf, self.path)
        magic = bytes(c.buf[:4]) if len(c.buf) >= 4 else None
        c.need(4, "magic")
        if magic != GGUF_MAGIC:
            c.fail(f"not a GGUF file (magic {magic!r}, expected b'GGUF')")
        c.pos = 4
        self.version = c.unpack("<I", "version")
        if self.version != GGUF_VERSION:
            c.fail(f"unsupported GGUF version {self.version} (this reader supports {GGUF_VERSION})")
        n_tensors = c.unpack("<Q", "tensor count")
        n_kv = c.unpack("<Q", "metadata count")
        if n_kv > MAX_METADATA_ENTRIES or n_tensors > MAX_TENSORS:
            c.fail(f"the header declares {n_kv} metadata entries and {n_tensors} tensors (this "
                   f"format allows at most {MAX_METADATA_ENTRIES} and {MAX_TENSORS})")
        if n_kv > (len(c.buf) - c.pos) // 14 or n_tensors > (len(c.buf) - c.pos) // 33:
            c.fail(f"corrupt or truncated: the header declares {n_kv} metadata entries and "
                   f"{n_tensors} tensors, more than the file's {len(c.buf)} bytes can hold")
        self.metadata, self.kinds = {}, {}
        seal = None  # (entry index, start, end) of the checksum entry
        for k in range(n_kv):
            begin = c.pos
            key = c.string("metadata key")
            if not key:
                c.fail("empty metadata key")
            kind = c.unpack("<I", f"value type of '{key}'")
            v = _read_value(c, kind, key)
            if key in self.metadata:
                c.fail(f"duplicate metadata key '{key}'")
            if kind == Kind.ARRAY:
                self.kinds[key], self.metadata[key] = (Kind.ARRAY, v[0]), v[1]
            else:
                self.kinds[key], self.metadata[key] = Kind(kind), v
            if key == KEY_METADATA_CRC32:
                seal = (k, begin, c.pos)
        raw, names = [], set()
        for _ in range(n_tensors):
            name = c.string("tensor name")
            if not name or len(name.encode()) > MAX_TENSOR_NAME_BYTES:
                c.fail(f"tensor name '{name}' must be 1 to {MAX_TENSOR_NAME_BYTES} bytes")
            if name in names:
                c.fail(f"duplicate tensor name '{name}'")
            names.add(name)
            n_dims = c.unpack("<I", f"n_dims of '{name}'")
            if not 1 <= n_dims <= MAX_GGUF_DIMS:
                c.fail(f"tensor '{name}' has n_dims {n_dims} (GGUF allows 1 to {MAX_GGUF_DIMS})")
            dims = [c.unpack("<Q", f"dims of '{name}'") for _ in range(n_dims)]
            gtype = c.unpack("<I", f"type of '{name}'")
            if gtype not in GGML_TYPE_SIZE:
                c.fail(f"tensor '{name}' has unsupported ggml type {gtype}")
            offset = c.unpack("<Q", f"offset of '{name}'")
            n = GGML_TYPE_SIZE[gtype]
            for d in dims:
                n *= d
            if n >= 1 << 63:
                c.fail(f"tensor '{name}' dimensions overflow")
            raw.append((name, dims, gtype, offset, n))

        self.data_start = _align_up(c.pos)
        # The format version first: a version-1 file has no checksum and must be re-exported.
        if self.kinds.get(KEY_FORMAT_VERSION) != Kind.U32:
            c.fail(f"metadata key '{KEY_FORMAT_VERSION}' is missing or not a u32")
        version = self.metadata[KEY_FORMAT_VERSION]
        self.metadata_crc32 = None
        if version == 1 and not accept_format_1:
            c.fail("format version 1 predates the metadata checksum (format version 2): re-export "
                   "it with this release's dvr_model tools")
        if version not in (FORMAT_VERSION, 1):
            c.fail(f"format version {version} is not supported (this build reads "
                   f"{FORMAT_VERSION})")
        if version == FORMAT_VERSION:
            where = f"metadata key '{KEY_METADATA_CRC32}'"
            if seal is None:
                c.fail(f"{where} is missing (format version {FORMAT_VERSION} ends the metadata "
                       "with it)")
            if seal[0] != n_kv - 1:
                c.fail(f"{where} is entry #{seal[0]} of {n_kv}; the format requires it to be the "
                       "last")
            kind = self.kinds[KEY_METADATA_CRC32]
            if kind != Kind.U32:
                shown = (f"array of {kind[1].name.lower()}" if isinstance(kind, tuple)
                         else kind.name.lower())
                c.fail(f"{where} has kind {shown}, expected u32")
            if self.data_start > len(c.buf):
                c.fail(f"truncated: the padding after the tensor infos needs "
                       f"{self.data_start - c.pos} bytes at offset {c.pos}, the file has "
                       f"{len(c.buf)} bytes")
            stored = self.metadata[KEY_METADATA_CRC32]
            computed = _metadata_crc32(c.buf[:self.data_start], seal[1], seal[2])
            if computed != stored:
                c.fail(f"metadata checksum mismatch (stored 0x{stored:08x}, computed "
                       f"0x{computed:08x}): the hyper-parameters or the tensor directory were "
                       "changed after the file was written")
            self.metadata_crc32 = stored
        if self.kinds.get(KEY_ALIGNMENT) != Kind.U32 or self.metadata[KEY_ALIGNMENT] != ALIGNMENT:
            c.fail(f"metadata key '{KEY_ALIGNMENT}' must be a u32 equal to {ALIGNMENT}")
        expected = 0
        for name, dims, gtype, offset, n in raw:
            if offset % ALIGNMENT:
                c.fail(f"tensor '{name}' offset {offset} is not a multiple of {ALIGNMENT}")
            if offset != expected:
                c.fail(f"tensor '{name}' offset {offset}, expected {expected} (tensors are packed "
                       "in directory order)")
            expected = _align_up(offset + n)
        if len(c.buf) != self.data_start + expected:
            c.fail(f"truncated or padded: the file has {len(c.buf)} bytes, its layout needs "
                   f"{self.data_start + expected}")
        if self.metadata.get(KEY_ARCHITECTURE) != ARCHITECTURE:
            c.fail(f"'{KEY_ARCHITECTURE}' is not '{ARCHITECTURE}'")
        arrays = {}
        for key, elem in ((KEY_TENSOR_DTYPE, Kind.U32), (KEY_TENSOR_LAYOUT, Kind.STRING),
                          (KEY_TENSOR_RANK, Kind.U32), (KEY_TENSOR_SHAPE, Kind.I64),
                          (KEY_TENSOR_CRC32, Kind.U32)):
            if self.kinds.get(key) != (Kind.ARRAY, elem):
                c.fail(f"metadata key '{key}' is missing or not an array of {elem.name.lower()}")
            arrays[key] = self.metadata[key]
            if key != KEY_TENSOR_SHAPE and len(arrays[key]) != n_tensors:
                c.fail(f"metadata key '{key}' has {len(arrays[key])} entries, the file has "
                       f"{n_tensors} tensors")
        ranks = arrays[KEY_TENSOR_RANK]
        if any(r > MAX_RANK for r in ranks) or sum(ranks) != len(arrays[KEY_TENSOR_SHAPE]):
            c.fail(f"'{KEY_TENSOR_SHAPE}' does not match the ranks in '{KEY_TENSOR_RANK}'")
        self.tensors, self._index, pos = [], {}, 0
        for i, (name, dims, gtype, offset, n) in enumerate(raw):
            t = TensorInfo()
            t.name, t.offset, t.nbytes, t.ggml_type, t.gguf_dims = name, offset, n, gtype, dims
            try:
                t.dtype = DType(arrays[KEY_TENSOR_DTYPE][i])
            except ValueError:
                c.fail(f"tensor '{name}' has unknown dtype {arrays[KEY_TENSOR_DTYPE][i]}")
            t.layout = arrays[KEY_TENSOR_LAYOUT][i]
            t.shape = tuple(arrays[KEY_TENSOR_SHAPE][pos:pos + ranks[i]])
            pos += ranks[i]
            t.crc32 = arrays[KEY_TENSOR_CRC32][i]
            if any(d < 0 for d in t.shape):
                c.fail(f"tensor '{name}' has a negative dimension")
            esize = DTYPE_SIZE[t.dtype]
            if t.layout == ROW_MAJOR and _elements(t.shape) * esize != n:
                c.fail(f"tensor '{name}' logical shape {list(t.shape)} of {DTYPE_NAME[t.dtype]} "
                       f"does not match its {n} bytes")
            if n % esize:
                c.fail(f"tensor '{name}' has {n} bytes, not a whole number of elements")
            if gguf_decl(t.dtype, t.layout, t.shape, n) != (gtype, dims):
                c.fail(f"tensor '{name}' GGUF declaration disagrees with its dtype, layout and "
                       "shape")
            if verify:
                computed = zlib.crc32(self.tensor_bytes(t))
                if computed != t.crc32:
                    c.fail(f"tensor '{name}' checksum mismatch (stored 0x{t.crc32:08x}, computed "
                           f"0x{computed:08x})")
            self.tensors.append(t)
            self._index[name] = t

    def tensor(self, name):
        try:
            return self._index[name]
        except KeyError:
            raise ModelFileError(f"{self.path}: tensor '{name}' is missing") from None

    def tensor_bytes(self, t):
        """The tensor's bytes, a zero-copy view into the mapping."""
        if isinstance(t, str):
            t = self.tensor(t)
        start = self.data_start + t.offset
        return self._buf[start:start + t.nbytes]

    def array(self, name):
        """A read-only numpy view: shaped for row_major tensors, flat for other layouts."""
        t = self.tensor(name)
        a = np.frombuffer(self.tensor_bytes(t), dtype=DTYPE_NUMPY[t.dtype])
        return a.reshape(t.shape) if t.layout == ROW_MAJOR else a


def main(argv):
    if len(argv) != 2 or argv[1].startswith("-"):
        what = f"unknown command or option '{' '.join(argv[1:])}'" if argv[1:] else "no command"
        raise ValueError(f"{what} (usage: scripts/dvr-model FILE or COMMAND ...; --help lists "
                         "the commands)")
    # A file that does not open is reported by the caller in one line (__main__.run).
    with ModelFile(argv[1]) as mf:
        print(f"{mf.path}: GGUF v{mf.version}, {len(mf.metadata)} metadata keys, "
              f"{len(mf.tensors)} tensors, data at {mf.data_start}, metadata checksum "
              f"0x{mf.metadata_crc32:08x}")
        for key, v in mf.metadata.items():
            kind = mf.kinds[key]
            if isinstance(kind, tuple):
                shown = v if len(v) <= 8 else v[:8] + [f"... ({len(v)} values)"]
                print(f"  {key} [{kind[1].name.lower()} array] = {shown}")
            else:
                print(f"  {key} [{kind.name.lower()}] = {v!r}")
        for t in mf.tensors:
            print(f"  {t.name}: {DTYPE_NAME[t.dtype]} {list(t.shape)} {t.layout} "
                  f"{t.nbytes} bytes at {t.offset} crc32 0x{t.crc32:08x}")
    return 0
