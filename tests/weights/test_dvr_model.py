"""The Python side of the model file (weights/python/dvr_model): writer and reader."""

import os
import struct
import tempfile
import unittest
import zlib

import numpy as np

from dvr_model import DType, ModelFile, ModelFileError, ModelWriter


def small_writer():
    w = ModelWriter()
    w.set_u32("diffvla_pp.llm.n_layers", 2)
    w.set_f32_array("diffvla_pp.scorer.weights", [4.0, 0.8, 0.01])
    w.set_string_array("diffvla_pp.cameras", ["CAM_F0", "CAM_B0"])
    w.add_tensor("w", (np.arange(20, dtype=np.float32) - 7).reshape(4, 5))
    w.add_tensor("h", np.arange(6, dtype=np.float16))
    w.add_tensor("blocks", bytes(range(70)), layout="q4_0_x8", shape=(4, 32))
    return w


class DvrModelTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name
        self.path = os.path.join(self.dir, "m.dvr")
        small_writer().write(self.path)
        with open(self.path, "rb") as f:
            self.bytes = f.read()

    def tearDown(self):
        self.tmp.cleanup()

    def open_bytes(self, data):
        path = os.path.join(self.dir, "bad.dvr")
        with open(path, "wb") as f:
            f.write(data)
        with self.assertRaises(ModelFileError) as cm:
            ModelFile(path).close()
        return str(cm.exception)

    def test_round_trip_keeps_metadata_tensors_and_alignment(self):
        with ModelFile(self.path) as mf:
            self.assertEqual(mf.metadata["diffvla_pp.llm.n_layers"], 2)
            self.assertEqual(mf.metadata["diffvla_pp.scorer.weights"],
                             [4.0, np.float32(0.8).item(), np.float32(0.01).item()])
            self.assertEqual(mf.metadata["diffvla_pp.cameras"], ["CAM_F0", "CAM_B0"])
            np.testing.assert_array_equal(mf.array("w"),
                                          (np.arange(20, dtype=np.float32) - 7).reshape(4, 5))
            self.assertEqual(mf.array("h").dtype, np.float16)
            blocks = mf.tensor("blocks")
            self.assertEqual((blocks.dtype, blocks.shape, blocks.layout, blocks.nbytes),
                             (DType.U8, (4, 32), "q4_0_x8", 70))
            for t in mf.tensors:
                self.assertEqual(t.offset % 64, 0)
                self.assertEqual((mf.data_start + t.offset) % 64, 0)
                # The stored checksum is zlib's CRC-32 of the tensor's bytes.
                self.assertEqual(t.crc32, zlib.crc32(bytes(mf.tensor_bytes(t))))

    def test_truncation_at_every_byte_is_rejected(self):
        for n in range(len(self.bytes)):
            msg = self.open_bytes(self.bytes[:n])
            self.assertIn("truncated", msg, f"cut at {n}")

    def test_checksum_mismatch_names_the_tensor(self):
        with ModelFile(self.path) as mf:
            at = mf.data_start + mf.tensor("h").offset
        data = bytearray(self.bytes)
        data[at] ^= 1
        self.assertIn("tensor 'h' checksum mismatch", self.open_bytes(bytes(data)))

    def walk(self):
        """{key: (start, value offset, end)} of every metadata entry and the end of the tensor
        infos, found by walking the header as GGUF defines it."""
        b = self.bytes
        n_tensors, n_kv = struct.unpack_from("<QQ", b, 8)
        pos, entries = 24, {}
        sizes = {4: 4, 5: 4, 6: 4, 7: 1, 10: 8, 11: 8, 12: 8}
        for _ in range(n_kv):
            start = pos
            (n,) = struct.unpack_from("<Q", b, pos)
            name = b[pos + 8:pos + 8 + n].decode()
            pos += 8 + n
            (kind,) = struct.unpack_from("<I", b, pos)
            pos += 4
            value_at = pos
            if kind == 8:
                pos += 8 + struct.unpack_from("<Q", b, pos)[0]
            elif kind == 9:
                elem, count = struct.unpack_from("<IQ", b, pos)
                pos += 12
                for _ in range(count):
                    pos += 8 + struct.unpack_from("<Q", b, pos)[0] if elem == 8 else sizes[elem]
            else:
                pos += sizes[kind]
            entries[name] = (start, value_at, pos)
        for _ in range(n_tensors):
            pos += 8 + struct.unpack_from("<Q", b, pos)[0]
            pos += 4 + 8 * struct.unpack_from("<I", b, pos)[0] + 12
        return entries, pos

    def entry(self, key):
        return self.walk()[0][key]

    def test_metadata_checksum_is_last_and_covers_the_header(self):
        start, value_at, end = self.entry("dvr.metadata.crc32")
        with ModelFile(self.path) as mf:
            data_start = mf.data_start
            self.assertEqual(list(mf.metadata)[-1], "dvr.metadata.crc32")
            stored = mf.metadata_crc32
        self.assertEqual(stored, struct.unpack_from("<I", self.bytes, value_at)[0])
        self.assertEqual(stored, zlib.crc32(self.bytes[end:data_start],
                                            zlib.crc32(self.bytes[:start])))

    def test_one_byte_edit_of_a_hyper_parameter_is_refused_by_the_metadata_checksum(self):
        _, value_at, _ = self.entry("diffvla_pp.llm.n_layers")
        data = bytearray(self.bytes)
        data[value_at] ^= 1  # 2 layers become 3
        path = os.path.join(self.dir, "edited.dvr")
        with open(path, "wb") as f:
            f.write(data)
        for verify in (True, False):  # checked either way
            with self.assertRaisesRegex(ModelFileError, r"metadata checksum mismatch \(stored "
                                        r"0x[0-9a-f]{8}, computed 0x[0-9a-f]{8}\): the "
                                        "hyper-parameters or the tensor directory were changed"):
                ModelFile(path, verify_checksums=verify).close()

    def test_format_version_1_is_told_to_re_export(self):
        _, value_at, _ = self.entry("dvr.format_version")
        data = bytearray(self.bytes)
        data[value_at:value_at + 4] = struct.pack("<I", 1)
        self.assertIn("format version 1 predates the metadata checksum (format version 2): "
                      "re-export it with this release's dvr_model tools",
                      self.open_bytes(bytes(data)))
        path = os.path.join(self.dir, "v1.dvr")
        with open(path, "wb") as f:
            f.write(data)
        with ModelFile(path, accept_format_1=True) as mf:  # for rewriting it
            self.assertEqual(mf.metadata["diffvla_pp.llm.n_layers"], 2)

    def test_checksum_entry_missing_or_of_the_wrong_kind_is_refused(self):
        entries, header_end = self.walk()
        start, _, end = entries["dvr.metadata.crc32"]
        with ModelFile(self.path) as mf:
            data_start = mf.data_start
        (n_kv,) = struct.unpack_from("<Q", self.bytes, 16)
        header = bytearray(self.bytes[:start] + self.bytes[end:header_end])
        header[16:24] = struct.pack("<Q", n_kv - 1)
        header += b"\0" * (-len(header) % 64)
        self.assertIn("metadata key 'dvr.metadata.crc32' is missing",
                      self.open_bytes(bytes(header) + self.bytes[data_start:]))
        data = bytearray(self.bytes)
        data[end - 8:end - 4] = struct.pack("<I", 5)  # i32
        self.assertIn("'dvr.metadata.crc32' has kind i32, expected u32",
                      self.open_bytes(bytes(data)))

    def version_1_bytes(self):
        """The file as a format version 1 writer would have written it: no checksum entry."""
        entries, header_end = self.walk()
        start, _, end = entries["dvr.metadata.crc32"]
        with ModelFile(self.path) as mf:
            data_start = mf.data_start
        header = bytearray(self.bytes[:start] + self.bytes[end:header_end])
        (n_kv,) = struct.unpack_from("<Q", self.bytes, 16)
        header[16:24] = struct.pack("<Q", n_kv - 1)
        _, version_at, _ = entries["dvr.format_version"]
        header[version_at:version_at + 4] = struct.pack("<I", 1)
        header += b"\0" * (-len(header) % 64)
        return bytes(header) + self.bytes[data_start:]

    def test_a_version_1_file_rewritten_in_the_current_format_is_what_the_writer_writes(self):
        from dvr_model.golden_reseal import copy_model_file
        old = os.path.join(self.dir, "v1.dvr")
        with open(old, "wb") as f:
            f.write(self.version_1_bytes())
        self.assertIn("format version 1 predates", self.open_bytes(self.version_1_bytes()))
        new = os.path.join(self.dir, "v2.dvr")
        copy_model_file(old, new, {})
        with open(new, "rb") as f:
            self.assertEqual(f.read(), self.bytes)

    def test_writer_refuses_the_checksum_key(self):
        with self.assertRaisesRegex(ModelFileError, "written by the format"):
            ModelWriter().set_u32("dvr.metadata.crc32", 0)

    def test_bad_magic_and_version_are_rejected(self):
        self.assertIn("not a GGUF file", self.open_bytes(b"GGUX" + self.bytes[4:]))
        self.assertIn("unsupported GGUF version 2",
                      self.open_bytes(self.bytes[:4] + struct.pack("<I", 2) + self.bytes[8:]))

    def test_writer_refuses_what_the_format_cannot_store(self):
        w = ModelWriter()
        with self.assertRaisesRegex(ModelFileError, "written by the format"):
            w.set_u32("general.alignment", 32)
        with self.assertRaisesRegex(ModelFileError, "written by the format"):
            w.set_string("dvr.tensor.layout", "x")
        with self.assertRaisesRegex(ModelFileError, "no model file dtype"):
            w.add_tensor("x", np.zeros(3))  # float64
        with self.assertRaisesRegex(ModelFileError, "needs 6 x 4"):
            w.add_tensor("x", np.zeros(4, np.float32), shape=(2, 3))
        with self.assertRaisesRegex(ModelFileError, "not a whole number"):
            w.add_tensor("x", b"abc", layout="panel", dtype=DType.F32, shape=(1,))
        w.add_tensor("x", np.zeros(4, np.float32))
        with self.assertRaisesRegex(ModelFileError, "already in the file"):
            w.add_tensor("x", np.zeros(4, np.float32))
        with self.assertRaisesRegex(ModelFileError, "1 to 63 bytes"):
            w.add_tensor("n" * 64, np.zeros(4, np.float32))

    def test_failed_write_leaves_nothing_behind(self):
        w = small_writer()
        w.add_tensor("late", lambda: b"short", dtype=DType.U8, shape=(8,))
        target = os.path.join(self.dir, "failed.dvr")
        with self.assertRaisesRegex(ModelFileError, "produced 5 bytes, expected 8"):
            w.write(target)
        self.assertEqual(sorted(os.listdir(self.dir)), ["m.dvr"])

    def test_big_endian_arrays_are_stored_little_endian(self):
        w = ModelWriter()
        w.add_tensor("be", np.arange(5, dtype=">i4"))
        path = os.path.join(self.dir, "be.dvr")
        w.write(path)
        with ModelFile(path) as mf:
            self.assertEqual(bytes(mf.tensor_bytes("be")), np.arange(5, dtype="<i4").tobytes())


if __name__ == "__main__":
    unittest.main()
