"""Small dense products and solves in a fixed summation order, without BLAS.

numpy's ``@`` and ``np.linalg.solve`` call OpenBLAS/LAPACK, whose kernels are chosen per CPU (Haswell,
SkylakeX, Zen, ...) and round differently; in a contact simulation those last bits grow into different
outcomes (measured: the same expert episodes end differently under OpenBLAS's Sandybridge and Haswell
kernels). The sim's per-step maths (IK at reset, the TCP twist, the 1 kHz law in :mod:`fp2.control.law`)
use these loops instead, compiled by Numba when available (no fastmath: no reassociation, no FMA
contraction), so the same seed gives the same bits on every x86-64 machine.
"""

from __future__ import annotations

import math

import numpy as np

from fp2.control.law import compile_kernel


def _matvec(a: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        acc = 0.0
        for j in range(a.shape[1]):
            acc += a[i, j] * x[j]
        out[i] = acc


def _matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc


def _solve_spd(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out`` (n, m) = a⁻¹ b for symmetric positive definite ``a`` (n, n) by Cholesky."""
    n = a.shape[0]
    chol = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = a[i, j]
            for k in range(j):
                acc -= chol[i, k] * chol[j, k]
            chol[i, j] = math.sqrt(acc) if i == j else acc / chol[j, j]
    for c in range(b.shape[1]):
        for i in range(n):
            acc = b[i, c]
            for k in range(i):
                acc -= chol[i, k] * out[k, c]
            out[i, c] = acc / chol[i, i]
        for i in range(n - 1, -1, -1):
            acc = out[i, c]
            for k in range(i + 1, n):
                acc -= chol[k, i] * out[k, c]
            out[i, c] = acc / chol[i, i]


def matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` for ``a`` (n, m), ``x`` (m,), summed in index order."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    out = np.zeros(a.shape[0])
    compile_kernel(_matvec)(a, np.ascontiguousarray(x, dtype=np.float64), out)
    return out


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for (n, k) × (k, m), summed in index order."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    out = np.zeros((a.shape[0], b.shape[1]))
    compile_kernel(_matmul)(a, b, out)
    return out


def solve_spd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a⁻¹ b`` for a symmetric positive definite (n, n) ``a`` and (n,) or (n, m) ``b``."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b2 = np.ascontiguousarray(b, dtype=np.float64).reshape(a.shape[0], -1)
    out = np.zeros_like(b2)
    compile_kernel(_solve_spd)(a, b2, out)
    return out.reshape(np.shape(b))


__all__ = ["matmul", "matvec", "solve_spd"]
