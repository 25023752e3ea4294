"""``fp2 inspect --backend B [--tiny]``: what a backend gives FP2 from one inference call."""

from __future__ import annotations

import json
import statistics
import time
from typing import Any

import typer


def inspect_backend(
    name: str, *, tiny: bool, checkpoint: str | None, batch_size: int = 1, repeats: int = 5
) -> dict:
    import torch

    from fp2.lora import apply_lora, count_lora_modules
    from fp2.plugins import get_plugin_manager

    spec = get_plugin_manager().backend(name)
    torch.manual_seed(0)
    backend = spec.factory(checkpoint=checkpoint, tiny=tiny)
    backend.freeze()
    batch = backend.make_fake_batch(batch_size, seed=0)
    before = backend.num_forward_calls
    out = backend.infer(batch)
    forward_calls = backend.num_forward_calls - before
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        backend.infer(batch)
        times.append(time.perf_counter() - t0)
    latent: Any = list(out.action_latent.shape) if out.has_action_latent else None
    lora_backend = spec.factory(checkpoint=checkpoint, tiny=tiny)
    apply_lora(lora_backend, rank=4)
    return {
        "backend": name,
        "tokens_shape": list(out.tokens.shape),
        "mask_shape": list(out.token_mask.shape),
        "valid_tokens": int(out.token_mask.sum()),
        "chunk_shape": list(out.actions.shape),
        "action_period_s": out.action_period_s,
        "action_layout": list(backend.action_layout.names),
        "action_latent_shape": latent,
        "lora_target_modules": list(backend.lora_target_modules),
        "lora_modules": count_lora_modules(lora_backend.module),
        "forward_calls": forward_calls,
        "chunk_ms": round(statistics.median(times) * 1e3, 3),
    }


def register(app: typer.Typer) -> None:
    @app.command()
    def inspect(
        backend: str = typer.Option("toy", "--backend", help="Backend name (see `fp2 plugins`)."),
        tiny: bool = typer.Option(False, "--tiny", help="Build a tiny random config offline."),
        checkpoint: str | None = typer.Option(None, "--checkpoint", help="Local checkpoint directory."),
        batch_size: int = typer.Option(
            1, "--batch-size", min=1, help="Fake-batch size of the inference call."
        ),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """Run one inference call and report tokens, mask, chunk, LoRA modules and backbone passes."""
        report = inspect_backend(backend, tiny=tiny, checkpoint=checkpoint, batch_size=batch_size)
        if as_json:
            typer.echo(json.dumps(report))
            return
        for key, value in report.items():
            typer.echo(f"{key:22s} {value}")
