"""ψ's pass over the raw tokens as one numba kernel per block (inference on CPU, float32).

Per block, :meth:`ContextCompressor.forward` needs the scores ``(H, D) @ Cᵀ``, a softmax over the tokens and
the values ``(H, S) @ C``. Done as two products, the ``S × D`` tokens (megabytes) are read twice per block.
:func:`attend` reads them once: it walks the tokens in tiles of :data:`TILE` (a tile stays in L2 between its
score and value sweeps) and keeps a running softmax (the flash-attention recurrence: a running max per head,
the accumulated values rescaled when it grows). The first block's pass also computes each token's mean and
``1/σ`` from the same read. Both sweeps are register-blocked (2 tokens × 4 heads of dot products, 4 heads ×
4 tokens of value updates): BLAS's small-``M`` GEMM leaves most FMA units idle at ψ's shapes (``fp2 bench``
times torch's own products as ``compressor_floor_ms``). Compiled on first use (cached on disk).

No ``nnan``/``ninf`` fast-math flags: padded tokens may hold huge finite values; they are skipped, never
multiplied in.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch import Tensor

TILE = 32  # tokens per tile: 32 × D floats (256 KiB at D = 2048) stay in L2 between the two sweeps
HEAD_GROUP = 4  # heads per register block; keys are padded with zero rows to a multiple of this
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}


@njit(fastmath=_FASTMATH, boundscheck=False, cache=True, nogil=True)
def _tile_stats(tokens, t0, n, valid, eps, mean, rstd) -> bool:  # pragma: no cover - numba
    """Mean and ``1/√(var + eps)`` of tokens ``t0 … t0+n-1`` (0 on padding); False where ``μ² > 4 (σ² + eps)``
    (the folded sums would cancel in float32)."""
    dim = tokens.shape[1]
    inv_dim = np.float32(1.0 / dim)
    for s in range(t0, t0 + n):
        if not valid[s]:
            mean[s] = 0.0
            rstd[s] = 0.0
            continue
        u1 = u2 = np.float32(0.0)
        for j in range(dim):
            c = tokens[s, j]
            u1 += c
            u2 += c * c
        mu = u1 * inv_dim
        var = max(u2 * inv_dim - mu * mu, np.float32(0.0)) + eps
        if mu * mu > 4.0 * var:
            return False
        mean[s] = mu
        rstd[s] = np.float32(1.0) / np.sqrt(var)
    return True


@njit(fastmath=_FASTMATH, boundscheck=False, cache=True, nogil=True)
def _tile_scores(tokens, t0, n, keys, score) -> None:  # pragma: no cover - numba
    """``score[h, i] = keys[h] · tokens[t0 + i]`` for the tile, 2 tokens × 4 heads per sweep over ``D`` (an
    odd tile's last token is paired with itself)."""
    hp, dim = keys.shape
    for i in range(0, n, 2):
        s, s2 = t0 + i, t0 + min(i + 1, n - 1)
        for h in range(0, hp, HEAD_GROUP):
            a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = np.float32(0.0)
            for j in range(dim):
                c, d = tokens[s, j], tokens[s2, j]
                k0, k1, k2, k3 = keys[h, j], keys[h + 1, j], keys[h + 2, j], keys[h + 3, j]
                a0 += k0 * c
                a1 += k1 * c
                a2 += k2 * c
                a3 += k3 * c
                b0 += k0 * d
                b1 += k1 * d
                b2 += k2 * d
                b3 += k3 * d
            score[h, i], score[h + 1, i], score[h + 2, i], score[h + 3, i] = a0, a1, a2, a3
            if i + 1 < n:
                k = i + 1
                score[h, k], score[h + 1, k], score[h + 2, k], score[h + 3, k] = b0, b1, b2, b3


@njit(fastmath=_FASTMATH, boundscheck=False, cache=True, nogil=True)
def _tile_values(tokens, t0, n, weight, out) -> None:  # pragma: no cover - numba
    """``out[h] += Σ_i weight[h, i] · tokens[t0 + i]``, 4 heads × 4 tokens per sweep over ``D``."""
    hp, dim = out.shape
    quads = n - n % 4
    for i in range(0, quads, 4):
        s = t0 + i
        for h in range(0, hp, HEAD_GROUP):
            w = weight[h : h + HEAD_GROUP, i : i + 4]
            a0, a1, a2, a3 = w[0, 0], w[0, 1], w[0, 2], w[0, 3]
            b0, b1, b2, b3 = w[1, 0], w[1, 1], w[1, 2], w[1, 3]
            e0, e1, e2, e3 = w[2, 0], w[2, 1], w[2, 2], w[2, 3]
            f0, f1, f2, f3 = w[3, 0], w[3, 1], w[3, 2], w[3, 3]
            for j in range(dim):
                c0, c1, c2, c3 = tokens[s, j], tokens[s + 1, j], tokens[s + 2, j], tokens[s + 3, j]
                out[h, j] += (a0 * c0 + a1 * c1) + (a2 * c2 + a3 * c3)
                out[h + 1, j] += (b0 * c0 + b1 * c1) + (b2 * c2 + b3 * c3)
                out[h + 2, j] += (e0 * c0 + e1 * c1) + (e2 * c2 + e3 * c3)
                out[h + 3, j] += (f0 * c0 + f1 * c1) + (f2 * c2 + f3 * c3)
    for i in range(quads, n):
        s = t0 + i
        for h in range(hp):
            wh = weight[h, i]
            if wh != 0.0:
                for j in range(dim):
                    out[h, j] += wh * tokens[s, j]


@njit(fastmath=_FASTMATH, boundscheck=False, cache=True, nogil=True)
def _attend(tokens, keys, key_sums, valid, first, eps, mean, rstd, out) -> bool:  # pragma: no cover - numba
    """One block's attention of ``keys (Hp, D)`` to ``tokens (S, D)`` with LayerNorm folded in.

    Scores ``(keys·c_s − key_sums μ_s) / σ_s`` over valid tokens, softmax weights ``a_s``; writes
    ``out (Hp, D) = Σ_s (a_s/σ_s)(c_s − μ_s)``. With ``first`` it also writes ``mean``/``rstd`` ``(S,)``
    (else reads them); returns False (nothing usable written) where folding is not numerically safe.
    """
    s_len, dim = tokens.shape
    hp = keys.shape[0]
    run_max = np.zeros(hp, np.float32)
    run_sum = np.zeros(hp, np.float32)  # Σ exp(score − max)
    run_mean = np.zeros(hp, np.float32)  # Σ exp(score − max) μ_s / σ_s
    score = np.empty((hp, TILE), np.float32)
    out[:] = 0.0
    started = False
    for t0 in range(0, s_len, TILE):
        n = min(TILE, s_len - t0)
        if first and not _tile_stats(tokens, t0, n, valid, eps, mean, rstd):
            return False
        any_valid = False
        for i in range(n):
            any_valid |= valid[t0 + i]
        if not any_valid:
            continue
        _tile_scores(tokens, t0, n, keys, score)
        for h in range(hp):
            tile_max = np.float32(-3.0e38)
            for i in range(n):
                s = t0 + i
                if valid[s]:
                    score[h, i] = (score[h, i] - key_sums[h] * mean[s]) * rstd[s]
                    tile_max = max(tile_max, score[h, i])
            if not started:
                run_max[h] = tile_max
            elif tile_max > run_max[h]:  # rescale what was accumulated under the old max
                f = np.exp(run_max[h] - tile_max)
                run_sum[h] *= f
                run_mean[h] *= f
                for j in range(dim):
                    out[h, j] *= f
                run_max[h] = tile_max
            for i in range(n):
                s = t0 + i
                if valid[s]:
                    e = np.exp(score[h, i] - run_max[h])
                    run_sum[h] += e
                    score[h, i] = e * rstd[s]
                    run_mean[h] += score[h, i] * mean[s]
                else:
                    score[h, i] = 0.0
        started = True
        _tile_values(tokens, t0, n, score, out)
    for h in range(hp):
        inv = np.float32(1.0) / run_sum[h]
        for j in range(dim):
            out[h, j] = (out[h, j] - run_mean[h]) * inv
    return True


def _array(t: Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def attend(
    keys: Tensor, tokens: Tensor, mask: Tensor, eps: float, stats: tuple[np.ndarray, np.ndarray] | None
) -> tuple[Tensor, tuple[np.ndarray, np.ndarray]] | None:
    """One block's pooled, centred values ``(B, H, D) = Σ_s (a_s/σ_s)(c_s − μ_s)`` for ``keys`` ``(H, D)``
    or ``(B, H, D)`` (LayerNorm gain folded in) against ``tokens (B, S, D)``, ``mask (B, S)`` True = valid.

    ``stats=None`` (the first block) computes the per-token ``(mean, rstd)`` ``(B, S)`` in the same read and
    returns them for the next blocks; ``None`` overall where folding is not numerically safe.
    """
    b, s_len, dim = tokens.shape
    heads = keys.shape[-2]
    padded = -(-heads // HEAD_GROUP) * HEAD_GROUP
    key_rows = np.zeros((b, padded, dim), np.float32)
    key_rows[:, :heads] = _array(keys.expand(b, heads, dim))
    key_sums = key_rows.sum(-1)
    cols, valid = _array(tokens), _array(mask)
    first = stats is None
    mean, rstd = (np.empty((b, s_len), np.float32), np.empty((b, s_len), np.float32)) if first else stats
    out = np.empty((b, padded, dim), np.float32)
    eps32 = np.float32(eps)
    for i in range(b):
        if not _attend(cols[i], key_rows[i], key_sums[i], valid[i], first, eps32, mean[i], rstd[i], out[i]):
            return None
    return torch.from_numpy(out[:, :heads]), (mean, rstd)
