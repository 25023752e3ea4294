"""Shared timing helpers for ``fp2 bench``: medians and tails, one CPU thread, measured in one run."""

from __future__ import annotations

import contextlib
import statistics
import time
from collections.abc import Callable, Iterator

import torch


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one CPU thread (the benchmarks' stated condition), restoring the old setting."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def percentile(samples: list[float], q: float) -> float:
    """The q-quantile (0..1) by linear interpolation."""
    if not samples:
        raise ValueError("percentile: no samples")
    xs = sorted(samples)
    pos = q * (len(xs) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def summarize_ms(samples_s: list[float]) -> dict[str, float]:
    """``{"median", "p99"}`` in milliseconds from samples in seconds."""
    ms = [s * 1e3 for s in samples_s]
    return {"median": round(statistics.median(ms), 4), "p99": round(percentile(ms, 0.99), 4)}


def time_call(
    fn: Callable[[], object],
    *,
    iters: int = 200,
    warmup: int = 20,
    clock: Callable[[], float] = time.perf_counter,
) -> list[float]:
    """Time of ``fn()`` per call in seconds by ``clock`` (wall time; ``time.thread_time`` for this thread's
    CPU time, which other processes on a shared machine do not inflate), after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(iters):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return out


def bench_ms(
    fn: Callable[[], object],
    *,
    iters: int = 200,
    warmup: int = 20,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """``time_call`` summarised as ``{"median", "p99"}`` ms."""
    return summarize_ms(time_call(fn, iters=iters, warmup=warmup, clock=clock))
