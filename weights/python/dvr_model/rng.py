"""Deterministic, counter-based random numbers for synthetic weights.

Every parameter's values depend only on the global seed and the parameter's name, never on the
order in which parameters are created, and the formula below uses nothing but unsigned 64-bit
integer arithmetic and one IEEE double multiply-add, so any language reproduces it bit for bit.

All integer arithmetic is modulo 2^64:

    GAMMA = 0x9E3779B97F4A7C15
    mix(z):     z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9
                z = (z ^ (z >> 27)) * 0x94D049BB133111EB
                return z ^ (z >> 31)                      (the SplitMix64 finaliser)
    fnv1a64(s): h = 0xCBF29CE484222325; for each UTF-8 byte b of s: h = (h ^ b) * 0x100000001B3
    key(seed, name) = mix(fnv1a64(name) ^ mix(seed + GAMMA))
    bits_i          = mix(key + (i + 1) * GAMMA)          i = 0, 1, 2, ...

so bits_0, bits_1, ... is the output of SplitMix64 started from the state `key` (mix(seed + GAMMA)
is SplitMix64's first output for the state `seed`). Element i of a tensor, in row-major order, is

    f_i  = (bits_i >> 40) * 2^-24                          (the top 24 bits: exact in float32)
    x_i  = float32(lo + (hi - lo) * f_i)                   (lo, hi and the arithmetic in double)

i.e. uniform in [lo, hi). `seed` is an unsigned 64-bit integer.
"""

import numpy as np

GAMMA = 0x9E3779B97F4A7C15
MASK64 = (1 << 64) - 1
FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_CHUNK = 1 << 22  # elements generated at once


def mix64(z):
    """The SplitMix64 finaliser on a Python int."""
    z &= MASK64
    z = ((z ^ (z >> 30)) * _M1) & MASK64
    z = ((z ^ (z >> 27)) * _M2) & MASK64
    return z ^ (z >> 31)


def fnv1a64(name):
    h = FNV_OFFSET
    for b in name.encode("utf-8"):
        h = ((h ^ b) * FNV_PRIME) & MASK64
    return h


def stream_key(seed, name):
    seed = int(seed)
    if not 0 <= seed <= MASK64:
        raise ValueError(f"seed {seed} is not an unsigned 64-bit integer")
    return mix64(fnv1a64(name) ^ mix64(seed + GAMMA))


def _mix64_inplace(z, tmp):
    np.right_shift(z, np.uint64(30), out=tmp)
    z ^= tmp
    z *= np.uint64(_M1)
    np.right_shift(z, np.uint64(27), out=tmp)
    z ^= tmp
    z *= np.uint64(_M2)
    np.right_shift(z, np.uint64(31), out=tmp)
    z ^= tmp


def bits(seed, name, count, start=0):
    """bits_i for i in [start, start + count) as uint64."""
    z = np.arange(start + 1, start + count + 1, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z *= np.uint64(GAMMA)
        z += np.uint64(stream_key(seed, name))
        _mix64_inplace(z, np.empty_like(z))
    return z


def uniform01(seed, name, count):
    """f_i in [0, 1) as float64 (exact multiples of 2^-24)."""
    out = np.empty(count, dtype=np.float64)
    for s in range(0, count, _CHUNK):
        n = min(_CHUNK, count - s)
        b = bits(seed, name, n, s)
        b >>= np.uint64(40)
        out[s:s + n] = b
    out *= 2.0 ** -24
    return out


def uniform(seed, name, shape, lo, hi):
    """A float32 array of `shape` whose row-major elements are x_i, uniform in [lo, hi)."""
    shape = (int(shape),) if np.isscalar(shape) else tuple(int(d) for d in shape)
    count = int(np.prod(shape, dtype=np.int64))
    f = uniform01(seed, name, count)
    lo, hi = float(lo), float(hi)
    f *= hi - lo
    f += lo
    return f.astype(np.float32).reshape(shape)


def mix64_array(z):
    """mix() applied to every element of a uint64 array (returns a new array)."""
    z = np.array(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        _mix64_inplace(z, np.empty_like(z))
    return z
