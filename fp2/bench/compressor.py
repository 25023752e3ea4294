"""Benchmark of ψ at batch 1 on one CPU thread: the folded ``forward`` against ``naive_forward``.

The main shape is π0.5-sized (S=968 tokens of D=2048, d=256); the toy shape is what tests and the quick
start use. Both paths are timed in the same run, and their outputs are compared on padded input.
``compressor_floor_ms`` times, in the same run, only the products over the tokens that ψ cannot avoid:
per block one score product ``(H, D) @ Cᵀ`` and one value product ``(H, S) @ C``, plus one statistics
pass (``Σ c`` and ``Σ c²`` per token) — torch's own kernels. ψ instead reads the tokens once per block in a
fused numba pass (:mod:`fp2.compressor.kernels`, ``compressor_passes: "numba"``) unless ``FP2_NUMBA=0``,
so it can beat this floor.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch

from fp2.bench.timing import bench_ms, single_thread
from fp2.compressor import CompressorConfig, ContextCompressor
from fp2.control import using_numba

PI05_SHAPE: tuple[int, int, int] = (968, 2048, 256)  # (S, D, d)
TOY_SHAPE: tuple[int, int, int] = (64, 128, 128)


def _setup(shape: tuple[int, int, int], seed: int) -> tuple[ContextCompressor, torch.Tensor, torch.Tensor]:
    """ψ with default blocks/heads at ``(S, D, d)``, tokens ``(1, S, D)`` and a mask with ~10 % padding."""
    s, dim, d = shape
    torch.manual_seed(seed)
    model = ContextCompressor(CompressorConfig(token_dim=dim, latent_dim=d, num_heads=min(8, d))).eval()
    tokens = torch.randn(1, s, dim)
    mask = torch.ones(1, s, dtype=torch.bool)
    mask[:, s - s // 10 :] = False
    return model, tokens, mask


def time_compressor_at(
    shape: tuple[int, int, int],
    *,
    naive: bool = False,
    iters: int = 100,
    warmup: int = 10,
    seed: int = 0,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """``{"median", "p99"}`` ms of ψ (folded, or ``naive``) at ``shape = (S, D, d)``, batch 1, one thread."""
    model, tokens, mask = _setup(shape, seed)
    fn = model.naive_forward if naive else model.forward
    with single_thread(), torch.inference_mode():
        return bench_ms(lambda: fn(tokens, mask), iters=iters, warmup=warmup, clock=clock)


def time_floor_at(
    shape: tuple[int, int, int],
    *,
    iters: int = 100,
    warmup: int = 10,
    seed: int = 0,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """``{"median", "p99"}`` ms of the token products ψ cannot avoid at ``shape`` (see module docstring)."""
    model, tokens, _ = _setup(shape, seed)
    s, dim, _ = shape
    cfg = model.cfg
    keys = torch.randn(1, cfg.num_heads, dim)  # (B, H, D)
    weights = torch.randn(1, cfg.num_heads, s).softmax(-1)  # (B, H, S)
    cols = tokens.transpose(1, 2)

    def products() -> None:
        tokens.sum(-1), torch.linalg.vector_norm(tokens, dim=-1)
        for _ in range(cfg.num_blocks):
            torch.matmul(keys, cols), torch.bmm(weights, tokens)

    with single_thread(), torch.inference_mode():
        return bench_ms(products, iters=iters, warmup=warmup, clock=clock)


def fast_vs_naive_max_abs_diff(shape: tuple[int, int, int], *, seed: int = 0) -> float:
    """Largest ``|z_folded − z_naive|`` on padded input at ``shape``."""
    model, tokens, mask = _setup(shape, seed)
    with torch.inference_mode():
        return float((model(tokens, mask) - model.naive_forward(tokens, mask)).abs().max())


def run(quick: bool = False) -> dict[str, Any]:
    iters, naive_it, warmup = (30, 10, 3) if quick else (200, 50, 10)
    cpu = time.thread_time
    with single_thread():
        return {
            "compressor_ms": time_compressor_at(PI05_SHAPE, iters=iters, warmup=warmup),
            "compressor_naive_ms": time_compressor_at(PI05_SHAPE, naive=True, iters=naive_it, warmup=warmup),
            "compressor_floor_ms": time_floor_at(PI05_SHAPE, iters=iters, warmup=warmup),
            "compressor_shape": list(PI05_SHAPE),
            "compressor_toy_ms": time_compressor_at(TOY_SHAPE, iters=iters, warmup=warmup),
            "compressor_toy_naive_ms": time_compressor_at(TOY_SHAPE, naive=True, iters=iters, warmup=warmup),
            "compressor_toy_shape": list(TOY_SHAPE),
            "compressor_fast_vs_naive_max_abs_diff": fast_vs_naive_max_abs_diff(PI05_SHAPE),
            "compressor_passes": "numba" if using_numba() else "torch",
            # The same three at the main shape in this thread's CPU time (medians): on a shared machine
            # other processes' time slices inflate the wall times above, not these.
            "compressor_thread_cpu_ms": {
                "psi": time_compressor_at(PI05_SHAPE, iters=iters, warmup=warmup, clock=cpu)["median"],
                "naive": time_compressor_at(PI05_SHAPE, naive=True, iters=naive_it, warmup=warmup, clock=cpu)[
                    "median"
                ],
                "floor": time_floor_at(PI05_SHAPE, iters=iters, warmup=warmup, clock=cpu)["median"],
            },
        }
