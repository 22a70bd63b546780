"""The quantised weight layouts of the LLM linears, in numpy (kernels/qgemm/qgemm.h defines them;
the C++ qgemm_pack_q8_0 / qgemm_pack_q4_0 are the reference these functions reproduce byte for
byte, tests/weights/vla_layouts_cross.py checks it).

A weight W is a PyTorch Linear weight [N, K] (K a multiple of 32). Output columns n are grouped in
panels of 16 (j = n % 16); panel p is qgemm_panel_bytes(K) bytes; inside it, for block b of 32
k values (nb = K / 32 blocks):

  q8_0_x16  codes  at 512 b + 64 g + 4 j + i :  int8 q[16p + j][32 b + 4 g + i]   (g < 8, i < 4)
            scales at 512 nb + 32 b + 2 j    :  fp16 d[16p + j][b]
  q4_0_x16  byte   at 256 b + 64 c + 4 j + i :  low nibble  q[16p + j][32 b + 4 c + i] + 8,
                                                high nibble q[16p + j][32 b + 16 + 4 c + i] + 8
            scales at 256 nb + 32 b + 2 j    :  fp16 d[16p + j][b]

then zero bytes up to a multiple of 64; padding columns (n >= N) hold code 0 and scale +0.

Weight quantiser, per column n and block b of w[0..31] (float32 arithmetic):
  q8_0: d16 = fp16(min(max |w| / 127, 65504)); q = clamp(rint(w / d), -127, 127), d = f32(d16)
  q4_0: m = the w of largest magnitude (first on ties); d16 = fp16(clamp(m / -8, -65504, 65504));
        q = clamp(rint(w / d), -8, 7); a zero scale is stored as +0 and gives q = 0.
fp16() rounds to nearest even, rint rounds half to even.
"""

import numpy as np

QBLOCK = 32
PANEL_COLS = 16
Q8_0_X16 = "q8_0_x16"
Q4_0_X16 = "q4_0_x16"
LAYOUTS = (Q8_0_X16, Q4_0_X16)
_CODE_BYTES = {Q8_0_X16: 512, Q4_0_X16: 256}  # code bytes per block of 32 k, per panel
# Panels quantised at once: bounds the float temporaries to about 20 x 16 x K x 4 bytes each.
_PANELS_PER_STEP = 64


def _check(layout, K):
    if layout not in _CODE_BYTES:
        raise ValueError(f"unknown quantised layout '{layout}' (one of {', '.join(LAYOUTS)})")
    if K % QBLOCK:
        raise ValueError(f"K = {K} is not a multiple of {QBLOCK}")


def panel_bytes(layout, K):
    _check(layout, K)
    nb = K // QBLOCK
    return (_CODE_BYTES[layout] * nb + 32 * nb + 63) // 64 * 64


def panel_count(N):
    return (N + PANEL_COLS - 1) // PANEL_COLS


def packed_bytes(layout, N, K):
    return panel_count(N) * panel_bytes(layout, K)


def scales_offset(layout, K):
    return _CODE_BYTES[layout] * (K // QBLOCK)


def _quantise(layout, w):
    """w [n, nb, 32] f32 -> codes int [n, nb, 32] and fp16 scales [n, nb]."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if layout == Q8_0_X16:
            amax = np.abs(w).max(axis=2)
            d16 = np.minimum(amax / np.float32(127.0), np.float32(65504.0)).astype(np.float16)
            lo, hi = -127.0, 127.0
        else:
            first_largest = np.abs(w).argmax(axis=2)[..., None]
            m = np.take_along_axis(w, first_largest, axis=2)[..., 0]
            d16 = np.clip(m / np.float32(-8.0), np.float32(-65504.0),
                          np.float32(65504.0)).astype(np.float16)
            d16[d16 == 0] = 0  # -0 -> +0
            lo, hi = -8.0, 7.0
        d = d16.astype(np.float32)[..., None]
        q = np.rint(np.clip(w / d, np.float32(lo), np.float32(hi)))
    q = np.where(d == 0, np.float32(0.0), q).astype(np.int8)
    return q, d16


def _pack_panels(layout, w_rows, K):
    """Packs [16 * panels, K] f32 rows (padding rows zero) -> uint8 [panels, panel_bytes]."""
    panels = w_rows.shape[0] // PANEL_COLS
    nb = K // QBLOCK
    q, d16 = _quantise(layout, w_rows.reshape(panels * PANEL_COLS, nb, QBLOCK))
    q = q.reshape(panels, PANEL_COLS, nb, QBLOCK)                        # [p, j, b, k]
    out = np.zeros((panels, panel_bytes(layout, K)), dtype=np.uint8)
    if layout == Q8_0_X16:
        codes = q.reshape(panels, PANEL_COLS, nb, 8, 4).transpose(0, 2, 3, 1, 4)  # [p, b, g, j, i]
        out[:, :512 * nb] = codes.reshape(panels, -1).view(np.uint8)
    else:
        u = (q.astype(np.int16) + 8).astype(np.uint8)
        byte = u[..., :16] | (u[..., 16:] << 4)                                   # [p, j, b, 16]
        # [p, j, b, c, i] -> [p, b, c, j, i]
        codes = byte.reshape(panels, PANEL_COLS, nb, 4, 4).transpose(0, 2, 3, 1, 4)
        out[:, :256 * nb] = codes.reshape(panels, -1)
    so = scales_offset(layout, K)
    scales = d16.reshape(panels, PANEL_COLS, nb).transpose(0, 2, 1).astype("<f2")  # [p, b, j]
    out[:, so:so + 32 * nb] = np.ascontiguousarray(scales).reshape(panels, -1).view(np.uint8)
    return out


def pack(layout, weight_nk, out=None):
    """Quantises and packs a Linear weight [N, K] (any float dtype, converted to float32) into
    uint8 [packed_bytes] (written into `out` when given)."""
    w = np.asarray(weight_nk)
    N, K = w.shape
    return pack_rows(layout, N, K, lambda r0, r1: w[r0:r1], out)


def pack_rows(layout, N, K, rows, out=None):
    """Like pack(), reading the weight through rows(r0, r1) -> [r1 - r0, K] a few panels at a
    time, so a large weight never has to exist in float32 at once."""
    pb = panel_bytes(layout, K)
    P = panel_count(N)
    if out is None:
        out = np.empty(P * pb, dtype=np.uint8)
    if out.shape != (P * pb,) or out.dtype != np.uint8:
        raise ValueError(f"output buffer must be uint8 [{P * pb}]")
    view = out.reshape(P, pb)
    for p0 in range(0, P, _PANELS_PER_STEP):
        p1 = min(P, p0 + _PANELS_PER_STEP)
        r0, r1 = p0 * PANEL_COLS, min(N, p1 * PANEL_COLS)
        block = np.zeros(((p1 - p0) * PANEL_COLS, K), dtype=np.float32)
        block[:r1 - r0] = rows(r0, r1)
        view[p0:p1] = _pack_panels(layout, block, K)
    return out


def dequantize(layout, packed, N, K):
    """The float32 weight [N, K] a packed tensor stands for: W[n, k] = q * d."""
    pb = panel_bytes(layout, K)
    P, nb = panel_count(N), K // QBLOCK
    view = np.frombuffer(packed, dtype=np.uint8, count=P * pb).reshape(P, pb)
    so = scales_offset(layout, K)
    d = view[:, so:so + 32 * nb].copy().view("<f2").reshape(P, nb, PANEL_COLS)
    d = d.astype(np.float32).transpose(0, 2, 1)                                # [p, j, b]
    if layout == Q8_0_X16:
        codes = view[:, :512 * nb].copy().view(np.int8).reshape(P, nb, 8, PANEL_COLS, 4)
        q = codes.transpose(0, 3, 1, 2, 4).reshape(P, PANEL_COLS, nb, QBLOCK)
    else:
        b = view[:, :256 * nb].reshape(P, nb, 4, PANEL_COLS, 4).transpose(0, 3, 1, 2, 4)
        b = b.reshape(P, PANEL_COLS, nb, 16)
        q = np.concatenate([(b & 0x0F).astype(np.int8), (b >> 4).astype(np.int8)], axis=3) - 8
    w = q.astype(np.float32) * d[..., None]
    return np.ascontiguousarray(w.reshape(P * PANEL_COLS, K)[:N])


def quantise_dequantise(layout, weight_nk):
    """dequantize(pack(W)): the weight the runtime multiplies with when W is stored in `layout`."""
    w = np.asarray(weight_nk, dtype=np.float32)
    return dequantize(layout, pack(layout, w), *w.shape)
