"""The packed weight layouts the kernels read, in numpy (the C++ packers are the definition).

gemm_f32_nr16 (kernels/gemm/gemm_f32.h): the GEMM operand W = K x N (the transpose of a PyTorch
Linear weight [N, K]) in column panels of 16: panel p holds columns [16p, 16p + 16) as K
consecutive groups of 16 floats (k-major inside the panel), columns beyond N zero:

    packed[(p * K + k) * 16 + j] = W[k, 16p + j]   (0 where 16p + j >= N)

conv2d_f32 (kernels/conv/conv2d_f32.h), from a PyTorch weight [C_out, C_in / groups, KH, KW]:
  general case: for each group g in turn, the K_g x Cog matrix w_g[(ky * KW + kx) * Cig + c, j] =
  weight[g * Cog + j, c, ky, kx] packed as above (K_g = KH * KW * Cig);
  depthwise (groups == C_in == C_out > 1): packed[(ky * KW + kx) * C + c] = weight[c, 0, ky, kx].
"""

import numpy as np

GEMM_NR = 16
GEMM_F32_NR16 = "gemm_f32_nr16"
CONV2D_F32 = "conv2d_f32"


def gemm_f32_packed_size(K, N):
    return K * ((N + GEMM_NR - 1) // GEMM_NR) * GEMM_NR


def gemm_f32_pack(w_kn):
    """Packs a K x N matrix (gemm_f32_pack)."""
    w_kn = np.asarray(w_kn, dtype=np.float32)
    K, N = w_kn.shape
    panels = (N + GEMM_NR - 1) // GEMM_NR
    padded = np.zeros((K, panels * GEMM_NR), dtype=np.float32)
    padded[:, :N] = w_kn
    # [K, P, 16] -> [P, K, 16]
    return np.ascontiguousarray(padded.reshape(K, panels, GEMM_NR).transpose(1, 0, 2)).reshape(-1)


def gemm_f32_nr16(weight_nk):
    """Packs a PyTorch Linear weight [N, K] (gemm_f32_pack_linear)."""
    return gemm_f32_pack(np.asarray(weight_nk, dtype=np.float32).T)


def conv2d_f32_is_depthwise(c_in, c_out, groups):
    return groups > 1 and groups == c_in and groups == c_out


def conv2d_f32_packed_size(c_in, c_out, kh, kw, groups=1):
    if conv2d_f32_is_depthwise(c_in, c_out, groups):
        return kh * kw * c_in
    return groups * gemm_f32_packed_size(kh * kw * (c_in // groups), c_out // groups)


def conv2d_f32(weight_oihw, groups=1):
    """Packs a PyTorch convolution weight [C_out, C_in / groups, KH, KW]
    (conv2d_f32_pack_weights)."""
    w = np.asarray(weight_oihw, dtype=np.float32)
    c_out, cig, kh, kw = w.shape
    c_in = cig * groups
    if c_out % groups:
        raise ValueError(f"C_out {c_out} is not a multiple of groups {groups}")
    if conv2d_f32_is_depthwise(c_in, c_out, groups):
        return np.ascontiguousarray(w.reshape(c_out, kh * kw).T).reshape(-1)
    cog = c_out // groups
    parts = []
    for g in range(groups):
        wg = w[g * cog:(g + 1) * cog]                          # [Cog, Cig, KH, KW]
        linear = wg.transpose(0, 2, 3, 1).reshape(cog, kh * kw * cig)  # [Cog, (ky, kx, c)]
        parts.append(gemm_f32_nr16(linear))
    return np.concatenate(parts)
