"""Python writer against the C++ reader and writer.

Writes the reference content (the same as build_reference() in test_model_file.cpp) with the
Python writer, has the C++ test ModelFileCross read that file and write the same content with the
C++ writer, then checks that both files are byte-identical and that the Python reader reads the
C++ file back. Usage: model_file_cross.py PATH_TO_test_model_file
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

from dvr_model import DType, ModelFile, ModelWriter


def reference_tensors():
    """(name, array or bytes, keyword arguments for add_tensor), as in test_model_file.cpp."""
    i = np.arange
    f32 = ((i(15) * 37 % 101) - 50).astype(np.float32) * np.float32(0.25)
    f16 = ((i(24) * 7919 + 13) & 0x3BFF).astype(np.uint16).view(np.float16)
    i8 = ((i(17) * 53 % 256) - 128).astype(np.int8)
    i32 = (i(16) * 100003 - 500000).astype(np.int32)
    u8 = ((i(36) * 31 + 7) % 256).astype(np.uint8)
    packed = i(48).astype(np.float32) * np.float32(0.5)
    rank5 = i(12).astype(np.float32) - np.float32(6.0)
    q8 = bytes(((i(136) * 13) % 251).astype(np.uint8))
    return [
        ("t.f32", f32.reshape(3, 5), {}),
        ("t.f16", f16.reshape(2, 3, 4), {}),
        ("t.i8", i8, {}),
        ("t.i32", i32.reshape(2, 2, 2, 2), {}),
        ("t.u8", u8.reshape(4, 9), {}),
        ("t.empty", np.zeros((0, 4), np.float32), {}),
        ("t.scalar", np.float32(42.0), {}),
        ("t.rank5", rank5.reshape(1, 2, 1, 2, 3), {}),
        ("t.packed", packed, {"layout": "gemm_f32_panel16", "shape": (3, 5)}),
        # Produced at write time, as an exporter streaming a large model does.
        ("t.q8", lambda: q8, {"layout": "q8_0_x4", "shape": (4, 32), "dtype": DType.U8,
                              "nbytes": len(q8)}),
    ]


def build_reference(w):
    w.set_string("general.name", "cross-test model")
    w.set_u32("diffvla_pp.test.u32", 4000000000)
    w.set_i64("diffvla_pp.test.i64", -1234567890123)
    w.set_f32("diffvla_pp.test.f32", 0.15625)
    w.set_f64("diffvla_pp.test.f64", 1e-5)
    w.set_bool("diffvla_pp.test.flag", True)
    w.set_i64_array("diffvla_pp.test.i64s", [-1, 0, 1, 1 << 40])
    w.set_f32_array("diffvla_pp.test.f32s", [0.5, -1.25, 3.0])
    w.set_string_array("diffvla_pp.test.names", ["CAM_F0", "CAM_L0", ""])
    w.set_i64_array("diffvla_pp.test.empty", [])
    w.set_u32("diffvla_pp.test.u32", 7)  # replaces the value, keeps the place
    for name, data, kw in reference_tensors():
        w.add_tensor(name, data, **kw)


def check_reference(path):
    with ModelFile(path) as mf:
        m = mf.metadata
        expect = {
            "general.architecture": "diffvla_pp", "general.alignment": 64,
            "dvr.format_version": 2, "general.name": "cross-test model",
            "diffvla_pp.test.u32": 7, "diffvla_pp.test.i64": -1234567890123,
            "diffvla_pp.test.f32": 0.15625, "diffvla_pp.test.f64": 1e-5,
            "diffvla_pp.test.flag": True, "diffvla_pp.test.i64s": [-1, 0, 1, 1 << 40],
            "diffvla_pp.test.f32s": [0.5, -1.25, 3.0],
            "diffvla_pp.test.names": ["CAM_F0", "CAM_L0", ""], "diffvla_pp.test.empty": [],
        }
        for key, value in expect.items():
            assert m[key] == value, f"{path}: {key} = {m[key]!r}, expected {value!r}"
        assert list(m)[-1] == "dvr.metadata.crc32", "the metadata checksum is not the last entry"
        assert mf.metadata_crc32 == m["dvr.metadata.crc32"]
        ref = reference_tensors()
        assert [t.name for t in mf.tensors] == [r[0] for r in ref]
        for (name, data, kw), t in zip(ref, mf.tensors):
            data = data() if callable(data) else data
            raw = bytes(np.ascontiguousarray(data)) if not isinstance(data, bytes) else data
            assert bytes(mf.tensor_bytes(t)) == raw, f"{path}: tensor {name} bytes differ"
            assert t.layout == kw.get("layout", "row_major")
            assert t.shape == tuple(kw.get("shape", np.shape(data))), f"{name}: {t.shape}"
            assert t.offset % 64 == 0


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        py_path, cpp_path = os.path.join(d, "python.dvr"), os.path.join(d, "cpp.dvr")
        w = ModelWriter()
        build_reference(w)
        w.write(py_path)
        check_reference(py_path)
        r = subprocess.run([sys.argv[1], "--gtest_filter=ModelFileCross.*", "--gtest_color=no"],
                           env=dict(os.environ, DVR_CROSS_DIR=d))
        if r.returncode != 0:
            print("the C++ side failed", file=sys.stderr)
            return 1
        if not os.path.exists(cpp_path):
            print("the C++ side did not write its file (was the test skipped?)", file=sys.stderr)
            return 1
        with open(py_path, "rb") as a, open(cpp_path, "rb") as b:
            pa, cb = a.read(), b.read()
        if pa != cb:
            first = next((k for k in range(min(len(pa), len(cb))) if pa[k] != cb[k]),
                         min(len(pa), len(cb)))
            print(f"Python and C++ files differ (sizes {len(pa)} and {len(cb)}, first difference "
                  f"at byte {first})", file=sys.stderr)
            return 1
        check_reference(cpp_path)
    print("Python and C++ writers produce identical bytes; each reader reads the other's file")
    return 0


if __name__ == "__main__":
    sys.exit(main())
