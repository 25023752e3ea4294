"""π_F latency: batch 1, one CPU thread, ``predict`` (inference mode) on fresh-initialised weights.

``fp2`` and ``fp2+regen`` (whose a_F head samples ``regen_denoise_steps`` denoising steps) are timed in
the same run, interleaved in rounds so that load from other processes hits both alike, and their ratio
of medians is reported. Every Table II variant is timed too:

- ``force_policy_variant_ms``: one full inference from raw inputs (the paper's latency column); the
  pooled-context variants read π0-sized inputs (816 prefix tokens of D = 2048; a 50 × 1024 latent).
- ``force_policy_variant_tick_ms``: one 50 Hz tick with the context branch cached between 2 Hz RFM
  calls (``ForcePolicyInputs.context_features``), i.e. what a runtime pays every 20 ms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import torch

from fp2.bench.timing import single_thread, summarize_ms, time_call
from fp2.force_policy import FORCE_POLICY_VARIANTS, ForcePolicy, fake_inputs, make_force_policy_config

NUM_TOKENS = 816
TOKEN_DIM = 2048
LATENT_LEN = 50
LATENT_DIM = 1024


def _calls(variant: str) -> tuple[Callable[[], object], Callable[[], object]]:
    """(full inference, cached-context tick) for ``variant`` at the default dims."""
    dims = {"context_dim": LATENT_DIM if variant.startswith("latent_wp") else TOKEN_DIM}
    policy = ForcePolicy(make_force_policy_config(variant, **dims)).eval()
    g = torch.Generator().manual_seed(0)
    inputs = fake_inputs(policy.config, 1, num_tokens=NUM_TOKENS, latent_len=LATENT_LEN, generator=g)
    with torch.inference_mode():
        cached = dataclasses.replace(
            inputs, z=None, context_tokens=None, context_mask=None, action_latent=None,
            context_features=policy.encode_context(inputs),
        )  # fmt: skip
    return (lambda: policy.predict(inputs)), (lambda: policy.predict(cached))


def run(quick: bool = False) -> dict[str, Any]:
    rounds, iters, warmup = (2, 100, 20) if quick else (5, 400, 50)
    torch.manual_seed(0)
    with single_thread():
        main, _ = _calls("fp2")
        regen, _ = _calls("fp2+regen")
        main_s: list[float] = []
        regen_s: list[float] = []
        for _ in range(rounds):
            main_s += time_call(main, iters=iters, warmup=warmup)
            regen_s += time_call(regen, iters=iters, warmup=warmup)
        full_ms: dict[str, float] = {}
        tick_ms: dict[str, float] = {}
        for name in FORCE_POLICY_VARIANTS:
            full, tick = _calls(name)
            full_ms[name] = summarize_ms(time_call(full, iters=iters, warmup=warmup))["median"]
            tick_ms[name] = summarize_ms(time_call(tick, iters=iters, warmup=warmup))["median"]
    main_ms, regen_ms = summarize_ms(main_s), summarize_ms(regen_s)
    return {
        "force_policy_ms": main_ms,
        "force_policy_regen_ms": regen_ms,
        # Table II's latency comparison (the paper: 13.03 / 4.48 ms = 2.9×), from the interleaved rounds
        "force_policy_regen_over_fp2": round(regen_ms["median"] / main_ms["median"], 2),
        "force_policy_variant_ms": full_ms,
        "force_policy_variant_tick_ms": tick_ms,
    }
