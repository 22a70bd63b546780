"""The exporter's numpy packers (dvr_model.layouts) against the C++ packers, byte for byte.

Runs the C++ test LayoutsCross (tests/weights/test_layouts_python.cpp), which packs known
matrices with gemm_f32_pack_linear, gemm_f32_pack and conv2d_f32_pack_weights and writes inputs
and results to a model file; packs the same inputs here and compares the bytes.
Usage: layouts_cross.py PATH_TO_test_layouts_python
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

from dvr_model import ModelFile, layouts


def main(binary):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "layouts.dvr")
        env = dict(os.environ, DVR_LAYOUTS_OUT=path)
        subprocess.run([binary, "--gtest_filter=LayoutsCross.*", "--gtest_color=no"], env=env,
                       check=True)
        checked = 0
        failures = []
        with ModelFile(path) as mf:
            names = sorted({t.name.rsplit(".", 1)[0] for t in mf.tensors})
            for case in names:
                src = np.array(mf.array(case + ".input"))
                cpp = bytes(mf.tensor_bytes(case + ".packed"))
                if case.startswith("linear"):
                    ours = layouts.gemm_f32_nr16(src)
                elif case == "kn":
                    ours = layouts.gemm_f32_pack(src)
                else:
                    c_out, c_in, kh, kw, groups = mf.metadata["layouts." + case]
                    assert src.shape == (c_out, c_in // groups, kh, kw), case
                    ours = layouts.conv2d_f32(src, groups)
                    assert ours.size == layouts.conv2d_f32_packed_size(c_in, c_out, kh, kw,
                                                                       groups), case
                if ours.astype("<f4").tobytes() != cpp:
                    failures.append(f"{case}: input {list(src.shape)}: numpy packing differs "
                                    "from the C++ packing")
                checked += 1
        if checked < 15:
            failures.append(f"only {checked} cases in the C++ file")
        for f in failures:
            print(f, file=sys.stderr)
        print(f"{checked} packed matrices compared, {len(failures)} mismatches")
        return 1 if failures else 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: layouts_cross.py PATH_TO_test_layouts_python", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
