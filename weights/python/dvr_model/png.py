"""Minimal PNG (ISO/IEC 15948) writer and reader for 8-bit images, standard library + numpy.

The writer emits 8-bit RGB or greyscale, non-interlaced, every scanline with filter type 1 (Sub),
one IDAT chunk compressed by zlib at level 9: the same pixels always give the same file with a
given zlib.
The reader accepts 8-bit greyscale, RGB, greyscale + alpha and RGBA (alpha is dropped), any of
the five filter types, non-interlaced; it returns u8 [h, w, 3] RGB exactly as stored.
"""

import struct
import zlib

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel


class PngError(ValueError):
    pass


def _chunk(kind, data):
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode(img):
    """u8 [h, w, 3] (RGB) or [h, w] (greyscale) -> PNG bytes."""
    img = np.ascontiguousarray(img)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise PngError(f"expected u8 [h, w, 3] or [h, w], got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    bpp = 1 if img.ndim == 2 else 3
    rows = img.reshape(h, w * bpp)
    sub = rows.copy()
    sub[:, bpp:] = rows[:, bpp:] - rows[:, :-bpp]  # Sub: x - left, modulo 256 (u8 wraps)
    raw = np.concatenate([np.ones((h, 1), np.uint8), sub], axis=1).tobytes()
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0 if bpp == 1 else 2, 0, 0, 0)
    return (SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw, 9))
            + _chunk(b"IEND", b""))


def write(path, img):
    with open(path, "wb") as f:
        f.write(encode(img))


def _paeth_row(line, prev, bpp):
    out = bytearray(line)
    for i in range(len(out)):
        a = out[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
        out[i] = (out[i] + pred) & 0xFF
    return np.frombuffer(bytes(out), np.uint8)


def _average_row(line, prev, bpp):
    out = bytearray(line)
    for i in range(len(out)):
        a = out[i - bpp] if i >= bpp else 0
        out[i] = (out[i] + ((a + int(prev[i])) >> 1)) & 0xFF
    return np.frombuffer(bytes(out), np.uint8)


def decode(data):
    """PNG bytes -> u8 [h, w, 3] RGB."""
    if data[:8] != SIGNATURE:
        raise PngError("not a PNG file")
    pos, header, idat = 8, None, []
    while pos + 12 <= len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if len(body) != n or pos + 12 + n > len(data):
            raise PngError("truncated chunk")
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            raise PngError(f"chunk {kind!r} CRC mismatch")
        pos += 12 + n
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None:
        raise PngError("no IHDR chunk")
    w, h, depth, ctype, _, _, interlace = header
    if depth != 8 or ctype not in _CHANNELS or interlace != 0:
        raise PngError(f"unsupported PNG: bit depth {depth}, colour type {ctype}, interlace "
                       f"{interlace} (8-bit non-interlaced grey/RGB/RGBA only)")
    bpp = _CHANNELS[ctype]
    stride = w * bpp
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    if raw.size != h * (stride + 1):
        raise PngError(f"image data has {raw.size} bytes, expected {h * (stride + 1)}")
    raw = raw.reshape(h, stride + 1)
    img = np.zeros((h, stride), np.uint8)
    prev = np.zeros(stride, np.uint8)
    for y in range(h):
        ftype, line = raw[y, 0], raw[y, 1:]
        if ftype == 0:
            row = line.copy()
        elif ftype == 1:
            row = (np.cumsum(line.reshape(w, bpp), axis=0, dtype=np.uint64) & 0xFF)
            row = row.astype(np.uint8).reshape(-1)
        elif ftype == 2:
            row = line + prev
        elif ftype == 3:
            row = _average_row(line, prev, bpp)
        elif ftype == 4:
            row = _paeth_row(line, prev, bpp)
        else:
            raise PngError(f"unknown filter type {ftype} in row {y}")
        img[y] = row
        prev = row
    img = img.reshape(h, w, bpp)
    if bpp in (1, 2):
        return np.repeat(img[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(img[:, :, :3])


def read(path):
    with open(path, "rb") as f:
        return decode(f.read())
