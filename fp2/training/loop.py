"""The one training loop of FP2: seeded, deterministic on CPU, resumable, accelerate-aware.

Determinism and resumption: the examples of step ``s`` are a pure function of ``(seed, s)`` (a
per-epoch permutation drawn from ``seed + epoch``) and the torch RNG is re-seeded with ``seed + s``
before each step, so a run resumed from its last checkpoint continues exactly as if it had not stopped.
Resume state (trainable weights, optimiser moments, step) lives in ``<out>/.resume`` as safetensors +
JSON (no pickles) and is removed once the stage's artefact is written.

Scale-out: the loop runs under ``accelerate``. Without ``accelerate launch`` it is a single CPU (or GPU)
process; with ``accelerate launch --num_processes N -m fp2.cli.app ...`` each process takes a 1/N slice of
every global batch and the gradients are averaged across processes (``accelerator.reduce``) before
each optimiser step. The model itself is not wrapped, so a backend's own ``training_loss`` (which calls
its ``module``) trains the same parameters in every process.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from fp2.config import config_to_dict
from fp2.errors import FP2Error
from fp2.training.data import collate
from fp2.training.train_config import TrainConfig

RESUME_DIR = ".resume"
# TrainConfig fields that may change between an interrupted run and its resumption.
_RESUME_FREE = ("checkpoint_every", "log_every")


class ResumeError(FP2Error):
    """Resume state left by an interrupted run does not match the run asked for now."""


@dataclass
class TrainResult:
    steps: int
    history: list[dict[str, float]] = field(default_factory=list)
    resumed_from: int = 0

    @property
    def final_loss(self) -> float:
        return self.history[-1]["loss"] if self.history else float("nan")


def batch_indices(num_examples: int, batch_size: int, seed: int, step: int) -> list[int]:
    """The example indices of global batch ``step`` (epochs are seeded permutations)."""
    if num_examples <= 0:
        raise ValueError("training data is empty")
    out: list[int] = []
    pos = step * batch_size
    while len(out) < batch_size:
        epoch, offset = divmod(pos, num_examples)
        perm = torch.randperm(num_examples, generator=torch.Generator().manual_seed(seed * 100_003 + epoch))
        take = min(batch_size - len(out), num_examples - offset)
        out.extend(perm[offset : offset + take].tolist())
        pos += take
    return out


def _accelerator() -> Any:
    from accelerate import Accelerator

    return Accelerator(cpu=not torch.cuda.is_available())


def _trainable(module: torch.nn.Module) -> dict[str, torch.nn.Parameter]:
    return {n: p for n, p in module.named_parameters() if p.requires_grad}


def _save_resume(
    directory: Path, module: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int, run: dict[str, Any]
) -> None:
    tmp = directory.with_name(directory.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(
        {n: p.detach().cpu().contiguous() for n, p in _trainable(module).items()},
        str(tmp / "trainable.safetensors"),
    )
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, slot in state["state"].items():
        for key, value in slot.items():
            if torch.is_tensor(value):
                tensors[f"{idx}.{key}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(idx), {})[key] = value
    if tensors:
        save_file(tensors, str(tmp / "optimizer.safetensors"))
    meta = {"step": step, "param_groups": state["param_groups"], "scalars": scalars, "run": run}
    (tmp / "state.json").write_text(json.dumps(meta))
    shutil.rmtree(directory, ignore_errors=True)
    os.replace(tmp, directory)


def run_identity(
    module: torch.nn.Module, config: TrainConfig, num_examples: int, key: Mapping[str, Any] | None
) -> dict[str, Any]:
    """What a resumed run must share with the interrupted one: the training config (steps, batch size,
    schedule, seed), the optimiser, the trainable parameters' names and shapes, the number of examples,
    and the stage's own ``key`` (variant, input fingerprints). JSON-normalised, so it compares to disk."""
    train = {k: v for k, v in config_to_dict(config).items() if k not in _RESUME_FREE}
    shapes = {n: list(p.shape) for n, p in _trainable(module).items()}
    run = {
        "train": train,
        "optimizer": "AdamW",
        "examples": num_examples,
        "parameters": shapes,
        **(key or {}),
    }
    return json.loads(json.dumps(run))


def _describe_mismatch(saved: dict[str, Any], now: dict[str, Any]) -> str:
    diffs = []
    # The stage's own keys (variant, inputs) first: they say most about what changed.
    for group in sorted(set(saved) | set(now), key=lambda g: (g in ("train", "parameters"), g)):
        a, b = saved.get(group), now.get(group)
        if a == b:
            continue
        if group == "parameters":
            diffs.append("trainable parameter shapes")
        elif isinstance(a, dict) and isinstance(b, dict):
            diffs += [
                f"{k} {a.get(k)!r} → {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
            ]
        else:
            diffs.append(f"{group} {a!r} → {b!r}")
    return ", ".join(diffs[:4]) + (", …" if len(diffs) > 4 else "")


def check_resume(directory: Path, run: dict[str, Any]) -> None:
    """Refuse resume state written by a run with another configuration, naming what differs."""
    try:
        meta = json.loads((directory / "state.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ResumeError(
            f"resume state {directory}: unreadable ({e}); pass --overwrite to start over"
        ) from e
    saved = meta.get("run")
    if saved != run:
        what = "it predates run checks" if saved is None else _describe_mismatch(saved, run)
        raise ResumeError(
            f"--out {directory.parent}: holds an interrupted run with another configuration ({what}); "
            "rerun with its settings to resume, or pass --overwrite to start over"
        )


def _load_resume(directory: Path, module: torch.nn.Module, optimizer: torch.optim.Optimizer) -> int:
    meta = json.loads((directory / "state.json").read_text())
    saved = load_file(str(directory / "trainable.safetensors"))
    params = _trainable(module)
    with torch.no_grad():
        for name, value in saved.items():
            params[name].copy_(value)
    opt_path = directory / "optimizer.safetensors"
    tensors = load_file(str(opt_path)) if opt_path.exists() else {}
    slots: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        idx, name = key.split(".", 1)
        slots.setdefault(int(idx), {})[name] = value
    for idx, extra in meta["scalars"].items():
        slots.setdefault(int(idx), {}).update(extra)
    optimizer.load_state_dict({"state": slots, "param_groups": meta["param_groups"]})
    return int(meta["step"])


def train(
    module: torch.nn.Module,
    loss_fn: Callable[[torch.nn.Module, dict[str, Any]], tuple[torch.Tensor, dict[str, float]]],
    dataset: torch.utils.data.Dataset,
    config: TrainConfig,
    *,
    out_dir: str | os.PathLike[str] | None = None,
    description: str = "train",
    show_progress: bool = True,
    collate_fn: Callable[[list[Any]], Any] = collate,
    resume_key: Mapping[str, Any] | None = None,
) -> TrainResult:
    """Optimise the trainable parameters of ``module`` on ``loss_fn(module, batch)`` for ``config.steps``.

    With ``out_dir``, resume state is saved every ``config.checkpoint_every`` steps and an interrupted run
    continues from it, after :func:`check_resume` confirmed it is the same run (``resume_key``: the stage's
    variant and input fingerprints)."""
    from tqdm.auto import tqdm

    params = [p for p in module.parameters() if p.requires_grad]
    if not params:
        raise ValueError(f"{description}: the module has no trainable parameters")
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    resume_dir = Path(out_dir) / RESUME_DIR if out_dir is not None else None
    start = 0
    run = run_identity(module, config, len(dataset), resume_key)
    if resume_dir is not None and (resume_dir / "state.json").is_file():
        check_resume(resume_dir, run)
        start = _load_resume(resume_dir, module, optimizer)
    accelerator = _accelerator()
    device = accelerator.device
    module.to(device)
    world, rank = accelerator.num_processes, accelerator.process_index

    def lr_at(step: int) -> float:
        if config.warmup_steps and step < config.warmup_steps:
            return config.lr * (step + 1) / config.warmup_steps
        progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
        return config.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))

    result = TrainResult(steps=config.steps, resumed_from=start)
    bar = tqdm(
        total=config.steps,
        initial=start,
        desc=description,
        disable=not show_progress or not accelerator.is_main_process,
        dynamic_ncols=True,
    )
    module.train()
    for step in range(start, config.steps):
        torch.manual_seed(config.seed + step)
        idx = batch_indices(len(dataset), config.batch_size, config.seed, step)[rank::world]
        batch = _to_device(collate_fn([dataset[i] for i in idx]), device)
        for group in optimizer.param_groups:
            group["lr"] = lr_at(step)
        loss, metrics = loss_fn(module, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if world > 1:
            for p in params:
                if p.grad is not None:
                    p.grad = accelerator.reduce(p.grad, reduction="mean")
        if config.grad_clip_norm > 0:
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip_norm)
        optimizer.step()
        record = {"step": step, "loss": float(loss.detach()), **{k: float(v) for k, v in metrics.items()}}
        result.history.append(record)
        bar.update(1)
        if step % config.log_every == 0 or step == config.steps - 1:
            bar.set_postfix(loss=f"{record['loss']:.4f}")
        done = step + 1
        if (
            resume_dir is not None
            and config.checkpoint_every
            and done % config.checkpoint_every == 0
            and done < config.steps
            and accelerator.is_main_process
        ):
            _save_resume(resume_dir, module, optimizer, done, run)
    bar.close()
    module.eval()
    accelerator.wait_for_everyone()
    return result


def _to_device(batch: Any, device: torch.device) -> Any:
    if device.type == "cpu":
        return batch
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    return batch.to(device) if torch.is_tensor(batch) else batch


def clear_resume(out_dir: str | os.PathLike[str]) -> None:
    shutil.rmtree(Path(out_dir) / RESUME_DIR, ignore_errors=True)
