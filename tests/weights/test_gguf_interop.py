"""Model files read by a GGUF reader written here from the GGUF specification alone (no code
shared with dvr_model/gguf.py or weights/model_file.cpp): the tiny model (both branches) and the
committed goldens parse as plain GGUF v3; every key and value, tensor name, shape and offset
agrees with what dvr_model.ModelFile reports; the data section sits where general.alignment puts
it; every tensor's bytes match its CRC-32 (zlib) in dvr.tensor.crc32.

    PYTHONPATH=weights/python /usr/bin/python3 tests/weights/test_gguf_interop.py
"""

import glob
import os
import struct
import tempfile
import unittest
import zlib

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir))

# GGUF value types and the struct format of each scalar one.
SCALARS = {0: "<B", 1: "<b", 2: "<H", 3: "<h", 4: "<I", 5: "<i", 6: "<f", 7: "<?", 10: "<Q",
           11: "<q", 12: "<d"}
STRING, ARRAY = 8, 9
# ggml type -> bytes per element, for the types a plain GGUF tool would accept here.
GGML_ELEMENT_BYTES = {0: 4, 1: 2, 24: 1, 26: 4}


class Gguf:
    """A GGUF v3 file: magic, version, counts, key-values, tensor infos, aligned data."""

    def __init__(self, path):
        with open(path, "rb") as f:
            self.buf = f.read()
        self.pos = 0
        magic, self.version = self.read("<4sI")
        assert magic == b"GGUF", magic
        n_tensors, n_kv = self.read("<QQ")
        self.kv, self.types = {}, {}
        for _ in range(n_kv):
            key = self.string()
            (vtype,) = self.read("<I")
            assert key not in self.kv, key
            self.kv[key], self.types[key] = self.value(vtype), vtype
        self.tensors = []
        for _ in range(n_tensors):
            name = self.string()
            (n_dims,) = self.read("<I")
            dims = list(self.read(f"<{n_dims}Q"))
            ggml_type, offset = self.read("<IQ")
            self.tensors.append((name, dims, ggml_type, offset))
        self.alignment = self.kv.get("general.alignment", 32)
        self.data_start = -(-self.pos // self.alignment) * self.alignment

    def read(self, fmt):
        size = struct.calcsize(fmt)
        assert self.pos + size <= len(self.buf), "file ends inside a field"
        out = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += size
        return out

    def string(self):
        (n,) = self.read("<Q")
        s = self.buf[self.pos:self.pos + n].decode("utf-8")
        self.pos += n
        return s

    def value(self, vtype):
        if vtype == STRING:
            return self.string()
        if vtype == ARRAY:
            etype, count = self.read("<IQ")
            return [self.value(etype) for _ in range(count)]
        return self.read(SCALARS[vtype])[0]


def plain(x):
    """A value of the project's reader as Python scalars and lists."""
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, (list, tuple)):
        return [plain(e) for e in x]
    return x


def model_files():
    """The tiny model with both branches, exported here, and every committed golden."""
    from dvr_model import qlayouts
    from dvr_model.export import export_model
    from dvr_model.reference.vla_config import synthetic_prompt, vla_config
    from dvr_model.vla_weights import SeededWeights
    tmp = tempfile.mkdtemp()
    tiny = os.path.join(tmp, "tiny.dvr")
    cfg = vla_config("tiny")
    export_model("tiny", ("e2e", "vla"), 1, tiny, SeededWeights(cfg, 1), synthetic_prompt(cfg),
                 qlayouts.Q4_0_X16, qlayouts.Q4_0_X16)
    return tmp, [tiny] + sorted(glob.glob(os.path.join(REPO, "tests", "golden", "*",
                                                       "golden.dvr")))


class Interop(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp, cls.files = model_files()

    @classmethod
    def tearDownClass(cls):
        import shutil
        shutil.rmtree(cls.tmp)

    def test_every_file_reads_as_gguf_and_agrees_with_the_project_reader(self):
        from dvr_model import ModelFile
        for path in self.files:
            with self.subTest(file=os.path.relpath(path, REPO)):
                g = Gguf(path)
                self.assertEqual(g.version, 3)
                self.assertEqual(g.types["general.alignment"], 4)  # u32, as GGUF requires
                with ModelFile(path) as mf:
                    self.assertEqual(list(g.kv), list(mf.metadata))
                    for k, v in g.kv.items():
                        # Floats compare exactly: both readers widen the same f32 / f64 bits.
                        self.assertEqual(v, plain(mf.metadata[k]), k)
                    self.assertEqual(g.data_start, mf.data_start)
                    self.assertEqual([t[0] for t in g.tensors], [t.name for t in mf.tensors])
                    for (name, dims, ggml_type, offset), t in zip(g.tensors, mf.tensors):
                        self.assertEqual(offset, t.offset, name)
                        self.assertEqual(offset % g.alignment, 0, name)
                        self.check_dims(g, name, dims, ggml_type, list(t.shape), t.layout)

    def check_dims(self, g, name, dims, ggml_type, shape, layout):
        """GGUF dims are innermost first; a tensor that is not plain row-major data is one I8
        row of its bytes (FORMAT.md)."""
        self.assertIn(ggml_type, GGML_ELEMENT_BYTES, name)
        if dims == list(reversed(shape)) or (shape == [] and dims == [1]):
            self.assertEqual(layout, "row_major", name)
        else:
            self.assertEqual((len(dims), ggml_type), (1, 24), name)

    def test_tensor_bytes_match_their_crc32_and_fill_the_data_section(self):
        for path in self.files:
            with self.subTest(file=os.path.relpath(path, REPO)):
                g = Gguf(path)
                crcs = g.kv["dvr.tensor.crc32"]
                self.assertEqual(len(crcs), len(g.tensors))
                expected_offset = 0
                for (name, dims, ggml_type, offset), crc in zip(g.tensors, crcs):
                    n = GGML_ELEMENT_BYTES[ggml_type]
                    for d in dims:
                        n *= d
                    self.assertEqual(offset, expected_offset, name)  # densely packed, in order
                    start = g.data_start + offset
                    self.assertLessEqual(start + n, len(g.buf), name)
                    self.assertEqual(zlib.crc32(g.buf[start:start + n]), crc, name)
                    expected_offset = -(-(offset + n) // g.alignment) * g.alignment
                self.assertEqual(g.data_start + expected_offset, len(g.buf))

    def test_the_metadata_checksum_covers_everything_but_itself(self):
        for path in self.files:
            with self.subTest(file=os.path.relpath(path, REPO)):
                g = Gguf(path)
                key = b"dvr.metadata.crc32"
                # The last entry: u64 key length, key, u32 type, u32 value; it precedes the
                # tensor infos.
                entry = struct.pack("<Q", len(key)) + key + struct.pack("<I", 4)
                begin = g.buf.index(entry)
                end = begin + len(entry) + 4
                crc = zlib.crc32(g.buf[end:g.data_start], zlib.crc32(g.buf[:begin]))
                self.assertEqual(crc, g.kv["dvr.metadata.crc32"])
                self.assertEqual(list(g.kv)[-1], "dvr.metadata.crc32")


if __name__ == "__main__":
    unittest.main()
