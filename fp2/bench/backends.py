"""Backend-relative overhead: (ψ + one π_F step) / the backend's own chunk time, side by side at tiny
shapes, and ψ at each backend's *real* token shape (full-size backbones are too slow to time on a CPU).

Real token shapes (S, D) of the full-size models, batch 1:
- pi0: 3 cameras × 256 SigLIP tokens + 48 language tokens = 816, PaliGemma width 2048;
- pi05: 3 × 256 + 200 language/state tokens = 968, width 2048;
- groot: GR00T N1.7 backbone (Cosmos-Reason2 / Qwen3-VL-2B) features: two 256² cameras at patch 16 with 2×2
  merging (64 tokens each) + FP2's prompt = 188 tokens of width 2048 (the full-size build of
  :mod:`fp2.bench.gpu_check`, pinned in tests/test_gpu_check.py);
- lingbot_va: the predicted future-frame tokens tapped on its transformer, (128, 3072) (lerobot note);
- lawam: FP2's LaWAM-style model at full size — visual 2 × 256 + instruction 32 + subgoal 64, width 1024;
- toy: the default toy RFM, (145, 128).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from fp2.bench.timing import single_thread

REAL_TOKEN_SHAPES: dict[str, tuple[int, int]] = {
    "toy": (145, 128),
    "pi0": (816, 2048),
    "pi05": (968, 2048),
    "groot": (188, 2048),
    "lingbot_va": (128, 3072),
    "lawam": (608, 1024),
}
LATENT_DIM = 256


def _median_ms(fn: Any, iters: int) -> float:
    for _ in range(max(2, iters // 5)):
        fn()
    samples = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples) * 1e3


def fp2_step(tokens: torch.Tensor, mask: torch.Tensor) -> Callable[[], None]:
    """One FP2 step on ``tokens (1, S, D)`` / ``mask (1, S)``: ψ (latent 256) then one π_F forward, both
    random, float32, on the tokens' device (the same work a 50 Hz tick does after a new chunk)."""
    from fp2.compressor import CompressorConfig, ContextCompressor
    from fp2.force_policy import ForcePolicy, fake_inputs, make_force_policy_config

    device = tokens.device
    psi = ContextCompressor(CompressorConfig(token_dim=tokens.shape[-1], latent_dim=LATENT_DIM))
    psi = psi.eval().to(device)
    policy = ForcePolicy(make_force_policy_config("fp2", z_dim=LATENT_DIM)).eval().to(device)
    inputs = fake_inputs(policy.config, 1)
    on_device = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in vars(inputs).items()}

    def step() -> None:
        with torch.inference_mode():
            z = psi(tokens, mask)
            policy(inputs.__class__(**{**on_device, "z": z}))

    return step


def _fp2_step_ms(tokens: torch.Tensor, mask: torch.Tensor, iters: int) -> float:
    return _median_ms(fp2_step(tokens, mask), iters)


def run(quick: bool = False) -> dict[str, Any]:
    from fp2.bench.compressor import time_compressor_at
    from fp2.plugins import get_plugin_manager

    iters = 10 if quick else 30
    pm = get_plugin_manager()
    ratios: dict[str, float] = {}
    chunk_ms: dict[str, float] = {}
    real: dict[str, dict[str, float]] = {}
    with single_thread():
        for name, (s, d) in REAL_TOKEN_SHAPES.items():
            real[name] = time_compressor_at((s, d, LATENT_DIM), iters=20 if quick else 60, warmup=5)
        for name in REAL_TOKEN_SHAPES:
            try:
                spec = pm.backend(name)
            except KeyError:
                continue
            torch.manual_seed(0)
            backend = spec.factory(tiny=True).freeze()
            batch = backend.make_fake_batch(1, seed=0)
            out = backend.infer(batch)
            backend_ms = _median_ms(lambda b=backend, x=batch: b.infer(x), max(3, iters // 3))
            fp2_ms = _fp2_step_ms(out.tokens, out.token_mask, iters)
            chunk_ms[name] = round(backend_ms, 3)
            ratios[name] = round(fp2_ms / backend_ms, 4)
    return {
        "overhead_vs_backend": ratios,
        "backend_tiny_chunk_ms": chunk_ms,
        "compressor_ms_real": {k: v["median"] for k, v in real.items()},
        "compressor_real_shapes": {k: [s, d, LATENT_DIM] for k, (s, d) in REAL_TOKEN_SHAPES.items()},
    }
