"""Stage 0 (toy pre-training, sim only) and stage 1 (task adaptation of any backend, no force).

Stage 1's artefact is a directory with ``fp2_adapted.json`` (backend name, base checkpoint, LoRA or
full, training summary) and either ``adapter/`` (a peft adapter on top of the base) or ``weights/`` (the
full fine-tuned backend in its own format). :func:`load_adapted_backend` rebuilds the frozen backend.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from fp2 import __version__, lora
from fp2.backend import RFMBackend
from fp2.checkpoint import CheckpointError, atomic_directory, read_json_object
from fp2.fingerprint import datasets_fingerprints, tree_fingerprint
from fp2.plugins import get_plugin_manager
from fp2.training.data import ChunkDataset, collate, load_dataset, oversample_moving_frames, split_episodes
from fp2.training.loop import TrainConfig, TrainResult, train
from fp2.training.rfm_diagnostics import chunk_errors, format_chunk_errors
from fp2.training.train_config import ADAPT_TRAIN

ADAPTED_FILE = "fp2_adapted.json"
ADAPTED_TYPE = "fp2.adapted_backend"


@dataclass(frozen=True)
class AdaptConfig:
    lora_rank: int = 16
    lora_alpha: float = 32.0
    lora_dropout: float = 0.0
    full: bool = False  # full fine-tuning instead of LoRA
    held_out_fraction: float = 0.1  # demo episodes kept out of training for the chunk-error report
    train: TrainConfig = ADAPT_TRAIN


def _chunk_datasets(
    backend: RFMBackend, roots: Sequence[str | os.PathLike[str]], held_out_fraction: float, seed: int
) -> tuple[ChunkDataset, ChunkDataset]:
    """(train, held-out) frames of ``roots``, split by whole episodes (none held out for 1-episode sets);
    the training part oversamples moving frames (:func:`fp2.training.data.oversample_moving_frames`)."""
    datasets = [load_dataset(r, backend.camera_names) for r in roots]
    train_eps, held_eps = split_episodes([len(d.episodes) for d in datasets], held_out_fraction, seed)
    if held_out_fraction <= 0:
        train_eps, held_eps = train_eps + held_eps, []

    def frames(episodes: list[tuple[int, int]]) -> ChunkDataset:
        return ChunkDataset(
            datasets,
            cameras=backend.camera_names,
            chunk_length=backend.chunk_length,
            action_period_s=backend.action_period_s,
            clip_offsets_s=backend.training_clip_offsets_s,
            episodes=sorted(episodes),
        )

    return oversample_moving_frames(frames(train_eps)), frames(held_eps)


def _held_out_report(backend: RFMBackend, held: ChunkDataset, log: Any) -> dict[str, Any]:
    report = chunk_errors(backend, held)
    if report.get("samples"):
        log(f"[{backend.name}] {format_chunk_errors(report)}")
    return report


def _fit_normalization(
    backend: RFMBackend, data: ChunkDataset, max_samples: int = 4096, seed: int = 0
) -> None:
    """Set the backend's data-dependent normalisers from the demos before training
    (:meth:`RFMBackend.fit_normalization`, optional: the default does nothing)."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randperm(len(data), generator=g)[:max_samples].tolist()
    batch = collate([data[i] for i in idx])
    backend.fit_normalization(
        batch["observation.state"],
        batch["action"],
        action_is_pad=batch["action_is_pad"],
        wrench=batch.get("observation.wrench"),
    )


def _loss(backend: RFMBackend):
    def loss_fn(module: torch.nn.Module, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        return backend.training_loss(batch), {}

    return loss_fn


def pretrain_toy(
    datasets: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    config: TrainConfig = TrainConfig(steps=2000, batch_size=32, lr=1e-3, warmup_steps=100),
    toy_overrides: dict[str, Any] | None = None,
    show_progress: bool = True,
    held_out_fraction: float = 0.1,
    log: Any = print,
) -> TrainResult:
    """Stage 0: train the toy RFM from scratch on demos of several tasks (stands in for pre-training).

    ``held_out_fraction`` of each dataset's episodes is kept out of training; the held-out chunk errors
    (:func:`fp2.training.rfm_diagnostics.chunk_errors`) go to ``fp2_train.json``."""
    from fp2_adapters.toy.backend import ToyBackend

    backend = ToyBackend.create(seed=config.seed, **(toy_overrides or {}))
    data, held = _chunk_datasets(backend, datasets, held_out_fraction, config.seed)
    _fit_normalization(backend, data, seed=config.seed)
    key = {"stage": "pretrain", "toy": toy_overrides or {}, "datasets": datasets_fingerprints(datasets)}
    result = train(
        backend.module,
        _loss(backend),
        data,
        config,
        out_dir=out,
        description="stage 0: pretrain toy",
        show_progress=show_progress,
        resume_key=key,
    )
    held_out = _held_out_report(backend, held, log)
    backend.save(out)  # replaces the directory (and its resume state) atomically
    _write_summary(
        Path(out) / "fp2_train.json",
        {"stage": "pretrain", "result": _summary(result), "datasets": _paths(datasets), "held_out": held_out},
    )
    return result


def adapt_backend(
    backend_name: str,
    base: str | os.PathLike[str] | None,
    datasets: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    config: AdaptConfig = AdaptConfig(),
    tiny: bool = False,
    show_progress: bool = True,
    log: Any = print,
) -> TrainResult:
    """Stage 1: task-adapt ``backend_name`` (loaded from the local ``base``) with LoRA or full fine-tuning.

    ``config.held_out_fraction`` of the demo episodes is kept out; ``fp2_adapted.json`` records the held-out
    chunk errors before and after adaptation (``held_out_before`` / ``held_out``)."""
    spec = get_plugin_manager().backend(backend_name)
    torch.manual_seed(config.train.seed)
    backend = spec.factory(checkpoint=None if base is None else str(base), tiny=tiny)
    if not getattr(backend, "trainable", True):  # e.g. the privileged oracle: nothing to adapt
        return _save_untrained(backend_name, backend, datasets, out)
    data, held = _chunk_datasets(backend, datasets, config.held_out_fraction, config.train.seed)
    fitted = base is None or backend.needs_normalization  # e.g. a checkpoint lerobot saved, no fp2 stats
    if fitted:
        _fit_normalization(backend, data, seed=config.train.seed)
    held_before = chunk_errors(backend, held) if base is not None else None
    if config.full:
        for p in backend.module.parameters():
            p.requires_grad_(True)
    else:
        lora.apply_lora(backend, rank=config.lora_rank, alpha=config.lora_alpha, dropout=config.lora_dropout)
    mode_text = "full" if config.full else f"LoRA r={config.lora_rank}"
    key = {
        "stage": "adapt",
        "backend": backend_name,
        "base": None if base is None else tree_fingerprint(base),
        "mode": mode_text,
        "datasets": datasets_fingerprints(datasets),
    }
    result = train(
        backend.module,
        _loss(backend),
        data,
        config.train,
        out_dir=out,
        description=f"stage 1: adapt {backend_name} ({mode_text})",
        show_progress=show_progress,
        resume_key=key,
    )
    held_out = _held_out_report(backend, held, log)
    target = Path(out)
    with atomic_directory(target) as tmp:
        base_ref: str | None = str(Path(base).resolve()) if base is not None else None
        if config.full or fitted:
            # self-contained: a random init, or statistics fitted here, are in no checkpoint to refer to
            backend.save(tmp / "weights")
            kind = "full" if config.full else "lora_with_base"
        else:
            lora.save_lora_adapter(backend, tmp / "adapter")
            kind = "lora"
        header = {
            "type": ADAPTED_TYPE,
            "fp2_version": __version__,
            "backend": backend_name,
            "base": base_ref,
            "mode": kind,
            "lora_rank": None if config.full else config.lora_rank,
            "reads_wrench": backend.info.reads_wrench,
            "datasets": _paths(datasets),
            "result": _summary(result),
            "held_out_before": held_before,
            "held_out": held_out,
        }
        _write_summary(tmp / ADAPTED_FILE, header)
    return result


def _save_untrained(
    backend_name: str,
    backend: RFMBackend,
    datasets: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
) -> TrainResult:
    """Stage 1 for a backend with ``trainable = False``: its weights as they are, marked ``untrained``."""
    result = TrainResult(steps=0)
    with atomic_directory(Path(out)) as tmp:
        backend.save(tmp / "weights")
        header = {
            "type": ADAPTED_TYPE,
            "fp2_version": __version__,
            "backend": backend_name,
            "base": None,
            "mode": "untrained",
            "lora_rank": None,
            "reads_wrench": backend.info.reads_wrench,
            "datasets": _paths(datasets),
            "result": _summary(result),
        }
        _write_summary(tmp / ADAPTED_FILE, header)
    return result


def load_adapted_backend(directory: str | os.PathLike[str]) -> RFMBackend:
    """The frozen stage-1 backend from ``directory`` (base + adapter, or full weights)."""
    d = Path(directory)
    header = read_adapted_header(d)
    spec = get_plugin_manager().backend(header["backend"])
    if header["mode"] == "lora":
        if header["base"] is None or not Path(header["base"]).exists():
            raise CheckpointError(f"adapted backend {d}: its base checkpoint {header['base']} is missing")
        backend = spec.factory(checkpoint=header["base"])
        lora.load_lora_adapter(backend, d / "adapter")
    else:
        backend = spec.factory(checkpoint=str(d / "weights"))
    return backend.freeze()


def adapted_backend_name(directory: str | os.PathLike[str]) -> str:
    return str(read_adapted_header(directory)["backend"])


def read_adapted_header(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """``fp2_adapted.json`` of a stage-1 output, checked (a clear error for a missing or foreign one)."""
    d = Path(directory)
    header = read_json_object(d / ADAPTED_FILE, where=f"adapted backend {d}", hint=" (run `fp2 adapt` first)")
    if header.get("type") != ADAPTED_TYPE:
        raise CheckpointError(
            f"adapted backend {d}: {ADAPTED_FILE} has type {header.get('type')!r}, expected {ADAPTED_TYPE!r}"
        )
    return header


def adapted_fingerprint(directory: str | os.PathLike[str]) -> str:
    """Fingerprint of a stage-1 output, including the base checkpoint a LoRA adapter sits on."""
    header = read_adapted_header(directory)
    own = tree_fingerprint(directory)
    if header.get("mode") == "lora" and header.get("base"):
        return tree_fingerprint(header["base"])[:8] + own[:8]
    return own


def _paths(datasets: Sequence[str | os.PathLike[str]]) -> list[str]:
    return [str(Path(p).resolve()) for p in datasets]


def _summary(result: TrainResult) -> dict[str, Any]:
    first = result.history[0]["loss"] if result.history else None
    return {
        "steps": result.steps,
        "resumed_from": result.resumed_from,
        "first_loss": first,
        "final_loss": result.final_loss,
    }


def _write_summary(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    os.replace(tmp, path)
