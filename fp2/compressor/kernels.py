"""ψ's passes over the raw tokens as numba kernels (inference on CPU, float32).

They compute the products of :meth:`ContextCompressor.forward` — scores ``(H, D) @ Cᵀ`` (the first also
each token's ``Σ c`` and ``Σ c²``, from the same read) and values ``(H, S) @ C`` — for ψ's shapes, where
``H`` is a handful of heads and ``S × D`` is megabytes: BLAS's small-``M`` GEMM leaves most of the FMA
units idle there (``fp2 bench`` times torch's own products as ``compressor_floor_ms``). Each token row is
read once per group of eight heads, while it sits in L1. Compiled on first use (cached on disk).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch import Tensor

HEAD_GROUP = 8  # heads per read of a token row: 8 dot products (+ 2 sums) stay in vector registers


@njit(fastmath=True, boundscheck=False, cache=True, nogil=True)
def _scores(tokens: np.ndarray, keys: np.ndarray, out: np.ndarray, stats: np.ndarray) -> None:
    """``out (Hp, S) = keys (Hp, D) @ tokens (S, D)ᵀ`` (``Hp`` a multiple of 8), ``stats[0, s] = Σ_j c_sj``
    and ``stats[1, s] = Σ_j c_sj²`` (two more accumulators: nearly free in a loop bound by its loads)."""
    s_len, dim = tokens.shape
    for s in range(s_len):
        for h in range(0, keys.shape[0], HEAD_GROUP):
            a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = np.float32(0.0)
            t1 = t2 = np.float32(0.0)
            for j in range(dim):
                c = tokens[s, j]
                a0 += keys[h, j] * c
                a1 += keys[h + 1, j] * c
                a2 += keys[h + 2, j] * c
                a3 += keys[h + 3, j] * c
                a4 += keys[h + 4, j] * c
                a5 += keys[h + 5, j] * c
                a6 += keys[h + 6, j] * c
                a7 += keys[h + 7, j] * c
                t1 += c
                t2 += c * c
            out[h, s], out[h + 1, s], out[h + 2, s], out[h + 3, s] = a0, a1, a2, a3
            out[h + 4, s], out[h + 5, s], out[h + 6, s], out[h + 7, s] = a4, a5, a6, a7
        stats[0, s], stats[1, s] = t1, t2


@njit(fastmath=True, boundscheck=False, cache=True, nogil=True)
def _pool(weights: np.ndarray, tokens: np.ndarray, out: np.ndarray) -> None:
    """``out (H, D) = weights (H, S) @ tokens (S, D)``, four tokens per update of ``out``."""
    heads, s_len = weights.shape
    dim = tokens.shape[1]
    out[:] = 0.0
    full = s_len - s_len % 4
    for s in range(0, full, 4):
        for h in range(heads):
            w0, w1, w2, w3 = weights[h, s], weights[h, s + 1], weights[h, s + 2], weights[h, s + 3]
            for j in range(dim):
                out[h, j] += (w0 * tokens[s, j] + w1 * tokens[s + 1, j]) + (
                    w2 * tokens[s + 2, j] + w3 * tokens[s + 3, j]
                )
    for s in range(full, s_len):
        for h in range(heads):
            w = weights[h, s]
            for j in range(dim):
                out[h, j] += w * tokens[s, j]


def _array(t: Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def score_pass(keys: Tensor, tokens: Tensor) -> tuple[Tensor, Tensor]:
    """Raw scores ``(B, H, S)`` of ``keys`` ``(H, D)`` or ``(B, H, D)`` against ``tokens`` ``(B, S, D)``,
    and ``(B, 2, S)``: each token's ``Σ c`` and ``Σ c²`` from the same read."""
    b, s_len, _ = tokens.shape
    heads = keys.shape[-2]
    padded = -(-heads // HEAD_GROUP) * HEAD_GROUP
    key_rows = np.zeros((b, padded, keys.shape[-1]), np.float32)
    key_rows[:, :heads] = _array(keys.expand(b, heads, -1))
    out = np.empty((b, padded, s_len), np.float32)
    stats = np.empty((b, 2, s_len), np.float32)
    cols = _array(tokens)
    for i in range(b):
        _scores(cols[i], key_rows[i], out[i], stats[i])
    return torch.from_numpy(out[:, :heads]), torch.from_numpy(stats)


def value_pass(weights: Tensor, tokens: Tensor) -> Tensor:
    """``weights (B, H, S) @ tokens (B, S, D)`` → ``(B, H, D)``."""
    w, cols = _array(weights), _array(tokens)
    out = np.empty((w.shape[0], w.shape[1], cols.shape[2]), np.float32)
    for i in range(w.shape[0]):
        _pool(w[i], cols[i], out[i])
    return torch.from_numpy(out)
