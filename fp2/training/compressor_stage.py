"""Stage 2: cache the frozen adapted RFM's tokens at the RFM rate and train ψ with its decoder.

Output directory::

    compressor/      ψ alone (fp2 checkpoint, type fp2.compressor) — what ships with the policy
    decoder/         the reconstruction decoder (only with ``save_decoder=True``; not needed downstream)
    token_cache/     fp16 safetensors shards of tokens, masks, pooled tokens and action latents
    report.json      held-out reconstruction MSE / cosine of the trained vs an untrained ψ
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from fp2.compressor import (
    CompressorConfig,
    ContextCompressor,
    DecoderConfig,
    ReconstructionDecoder,
    reconstruction_loss,
    save_compressor,
    save_decoder,
)
from fp2.config import require_range
from fp2.fingerprint import datasets_fingerprints
from fp2.training.data import load_dataset, split_episodes
from fp2.training.loop import TrainConfig, train
from fp2.training.rfm_stages import adapted_backend_name, adapted_fingerprint, load_adapted_backend
from fp2.training.token_cache import INDEX_FILE, CachedTokens, TokenCache, build_token_cache
from fp2.training.train_config import COMPRESSOR_TRAIN


@dataclass(frozen=True)
class CompressorStageConfig:
    latent_dim: int = 128
    num_heads: int = 4
    num_blocks: int = 2
    decoder_dim: int = 128
    decoder_layers: int = 2
    cos_weight: float = 1.0
    rfm_stride: int = 25  # frames between RFM calls: 25 = 2 Hz at 50 fps
    held_out_fraction: float = 0.2
    train: TrainConfig = COMPRESSOR_TRAIN

    def __post_init__(self) -> None:
        require_range(self, held_out_fraction=(0.0, 1.0), rfm_stride=(1, None), latent_dim=(1, None))


class _Reconstructor(torch.nn.Module):
    """ψ + decoder as one module, so the shared training loop optimises both."""

    def __init__(self, compressor: ContextCompressor, decoder: ReconstructionDecoder) -> None:
        super().__init__()
        self.compressor = compressor
        self.decoder = decoder

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.compressor(tokens, mask), tokens.shape[1], mask)


def _evaluate(model: _Reconstructor, data: CachedTokens, cos_weight: float) -> dict[str, float]:
    model.eval()
    totals = {"mse": 0.0, "cos_sim": 0.0}
    n = 0
    with torch.no_grad():
        for start in range(0, len(data), 64):
            items = [data[i] for i in range(start, min(start + 64, len(data)))]
            tokens = torch.stack([x["tokens"] for x in items])
            mask = torch.stack([x["mask"] for x in items])
            _, parts = reconstruction_loss(model(tokens, mask), tokens, mask, cos_weight)
            for k in totals:
                totals[k] += float(parts[k]) * len(items)
            n += len(items)
    return {k: v / max(n, 1) for k, v in totals.items()}


def _cached_sources(cache_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((cache_dir / INDEX_FILE).read_text()).get("sources")
    except (OSError, json.JSONDecodeError):
        return None


def train_compressor_stage(
    adapted: str | os.PathLike[str],
    datasets: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    config: CompressorStageConfig = CompressorStageConfig(),
    save_decoder_too: bool = False,
    show_progress: bool = True,
) -> dict[str, Any]:
    out = Path(out)
    backend = load_adapted_backend(adapted)
    cache_dir = out / "token_cache"
    sources = {
        "adapted": adapted_fingerprint(adapted),
        "datasets": datasets_fingerprints(datasets),
        "stride": config.rfm_stride,
    }
    if _cached_sources(cache_dir) != sources:  # missing, or built from other inputs: (re)build
        loaded = [load_dataset(r, backend.camera_names) for r in datasets]
        build_token_cache(backend, loaded, cache_dir, stride=config.rfm_stride, sources=sources)
        del loaded
    cache = TokenCache(cache_dir)
    s, d = cache.tokens_shape
    train_pairs, held_pairs = split_episodes(
        [len(set(cache.episode[cache.dataset == i].tolist())) for i in range(len(datasets))],
        config.held_out_fraction,
        config.train.seed,
    )
    train_idx = [j for di, e in train_pairs for j in cache.samples_of(di, e)]
    held_idx = [j for di, e in held_pairs for j in cache.samples_of(di, e)] or train_idx
    torch.manual_seed(config.train.seed)
    comp_cfg = CompressorConfig(
        token_dim=d, latent_dim=config.latent_dim, num_heads=config.num_heads, num_blocks=config.num_blocks
    )
    dec_cfg = DecoderConfig(
        token_dim=d,
        latent_dim=config.latent_dim,
        max_tokens=s,
        model_dim=config.decoder_dim,
        num_heads=config.num_heads,
        num_layers=config.decoder_layers,
    )
    model = _Reconstructor(ContextCompressor(comp_cfg), ReconstructionDecoder(dec_cfg))
    held = CachedTokens(cache, held_idx)
    untrained = _evaluate(model, held, config.cos_weight)

    def loss_fn(m: torch.nn.Module, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        loss, parts = reconstruction_loss(
            m(batch["tokens"], batch["mask"]), batch["tokens"], batch["mask"], config.cos_weight
        )
        return loss, {k: float(v) for k, v in parts.items()}

    result = train(
        model,
        loss_fn,
        CachedTokens(cache, train_idx),
        config.train,
        out_dir=out,
        description="stage 2: compressor",
        show_progress=show_progress,
        resume_key={"stage": "compressor", **sources},
    )
    trained = _evaluate(model, held, config.cos_weight)
    meta = {"backend": adapted_backend_name(adapted), "adapted_fingerprint": sources["adapted"]}
    save_compressor(out / "compressor", model.compressor, meta=meta)
    if save_decoder_too:
        save_decoder(out / "decoder", model.decoder)
    report = {
        "stage": "compressor",
        "adapted": str(Path(adapted).resolve()),
        "backend": adapted_backend_name(adapted),
        "tokens_shape": [s, d],
        "cache_samples": len(cache),
        "train_samples": len(train_idx),
        "held_out_samples": len(held_idx),
        "held_out_untrained": untrained,
        "held_out_trained": trained,
        "final_train_loss": result.final_loss,
        "steps": result.steps,
        "sources": sources,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    from fp2.training.loop import clear_resume

    clear_resume(out)
    return report
