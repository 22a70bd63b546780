"""The VLA exporter's numpy code against the C++ kernels' packers and tables.

Runs the C++ test VlaLayoutsCross (tests/weights/test_vla_layouts_python.cpp), which quantises
and packs known weights with qgemm_pack_q8_0 / qgemm_pack_q4_0 (and dequantises them), packs
patch-embedding weights with patch_embed_f32_pack_weights and builds RoPE tables with
rope_build_tables, all written to a model file. Here the same inputs go through
dvr_model.qlayouts, dvr_model.layouts.conv2d_f32 and reference.vla.rope_tables:
- packed bytes and dequantised weights must be identical;
- RoPE tables: both round the double-precision value once to float32, from different (each
  ~1e-15 accurate) double implementations of exp/log/sin/cos, so an entry can differ only when
  the exact value lies within ~1e-15 of a rounding boundary: at most 1 ulp, and in a handful of
  the 262144 entries.
Usage: vla_layouts_cross.py PATH_TO_test_vla_layouts_python
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

from dvr_model import ModelFile, layouts, qlayouts
from dvr_model.reference.vla import rope_tables

MAX_ROPE_ULP_MISMATCH_FRACTION = 1e-3


def ulp_distance(a, b):
    """|a - b| in float32 ulps (same-sign finite values)."""
    ia = a.view(np.int32).astype(np.int64)
    ib = b.view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return np.abs(ia - ib)


def main(binary):
    failures, checked = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "vla_layouts.dvr")
        env = dict(os.environ, DVR_VLA_LAYOUTS_OUT=path)
        subprocess.run([binary, "--gtest_filter=VlaLayoutsCross.*", "--gtest_color=no"], env=env,
                       check=True)
        with ModelFile(path) as mf:
            names = {t.name for t in mf.tensors}
            for case in sorted({n.split(".")[0] for n in names}):
                if case.startswith("q"):
                    w = np.array(mf.array(case + ".input"))
                    for layout in qlayouts.LAYOUTS:
                        cpp = bytes(mf.tensor_bytes(f"{case}.{layout}"))
                        ours = qlayouts.pack(layout, w)
                        if ours.tobytes() != cpp:
                            diff = np.nonzero(ours != np.frombuffer(cpp, np.uint8))[0]
                            failures.append(f"{case} {layout} {list(w.shape)}: {diff.size} bytes "
                                            f"differ, first at {diff[0] if diff.size else '-'}")
                        deq = qlayouts.dequantize(layout, cpp, *w.shape)
                        cpp_deq = np.array(mf.array(f"{case}.{layout}.dequantised"))
                        if deq.tobytes() != cpp_deq.tobytes():
                            failures.append(f"{case} {layout}: dequantised weights differ")
                        checked += 1
                elif case.startswith("patch"):
                    w = np.array(mf.array(case + ".input"))
                    ours = layouts.conv2d_f32(w)
                    if ours.astype("<f4").tobytes() != bytes(mf.tensor_bytes(case + ".packed")):
                        failures.append(f"{case} {list(w.shape)}: conv2d_f32 packing differs "
                                        "from patch_embed_f32_pack_weights")
                    checked += 1
                elif case.startswith("rope"):
                    cpp_cos = np.array(mf.array(case + ".cos"))
                    cpp_sin = np.array(mf.array(case + ".sin"))
                    positions, half = cpp_cos.shape
                    cos, sin = rope_tables(positions, 2 * half, 10000.0)
                    for label, a, b in (("cos", cos, cpp_cos), ("sin", sin, cpp_sin)):
                        d = ulp_distance(a, b)
                        frac = np.count_nonzero(d) / d.size
                        print(f"{case}.{label} [{positions}, {half}]: {np.count_nonzero(d)} of "
                              f"{d.size} entries differ, at most {d.max()} ulp")
                        if d.max() > 1 or frac > MAX_ROPE_ULP_MISMATCH_FRACTION:
                            failures.append(f"{case}.{label}: {np.count_nonzero(d)} entries "
                                            f"differ, up to {d.max()} ulp")
                    checked += 1
    if checked < 16:
        failures.append(f"only {checked} cases in the C++ file")
    for f in failures:
        print(f, file=sys.stderr)
    print(f"{checked} cases compared, {len(failures)} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: vla_layouts_cross.py PATH_TO_test_vla_layouts_python", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
