"""The one checkpoint format: a directory with ``config.json`` + ``model.safetensors`` (+ stats).

``config.json`` holds ``{"type", "format_version", "fp2_version", "config", "meta"}``. Loading checks the
type, the format version and every tensor's shape against the freshly built module and raises
:class:`CheckpointError` saying which of them is wrong. Writes go to a temporary sibling directory
that is renamed into place, so an interrupted save never leaves a half-written checkpoint and never
destroys the previous one.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from fp2 import __version__
from fp2.atomic_io import atomic_directory, write_files
from fp2.errors import FP2Error

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
STATS_FILE = "stats.safetensors"
HEADER_KEYS = frozenset({"type", "format_version", "fp2_version", "config", "meta"})


class CheckpointError(FP2Error, RuntimeError):
    """A checkpoint directory is missing, of another type or version, truncated, or mismatched."""


@dataclass(frozen=True)
class Checkpoint:
    """What :func:`read_checkpoint` returns: the artefact's type, its config dict and its tensors."""

    type: str
    config: dict[str, Any]
    state_dict: dict[str, torch.Tensor]
    stats: dict[str, torch.Tensor] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)


def write_checkpoint(
    directory: str | os.PathLike[str],
    *,
    type: str,
    config: Mapping[str, Any],
    state_dict: Mapping[str, torch.Tensor],
    stats: Mapping[str, torch.Tensor] | None = None,
    meta: Mapping[str, Any] | None = None,
    extra_files: Mapping[str, bytes] | None = None,
) -> Path:
    """Atomically write a checkpoint directory; an existing one is replaced only after success."""
    target = Path(directory)
    with atomic_directory(target) as tmp:
        header = {
            "type": type,
            "format_version": FORMAT_VERSION,
            "fp2_version": __version__,
            "config": dict(config),
            "meta": dict(meta or {}),
        }
        (tmp / CONFIG_FILE).write_text(json.dumps(header, indent=2, sort_keys=True) + "\n")
        tensors = {k: v.detach().contiguous().cpu() for k, v in state_dict.items()}
        save_file(tensors, str(tmp / WEIGHTS_FILE), metadata={"type": type, "fp2_version": __version__})
        if stats:
            save_file({k: v.detach().contiguous().cpu() for k, v in stats.items()}, str(tmp / STATS_FILE))
        write_files(tmp, extra_files or {})
    return target


def read_json_object(path: Path, *, where: str, hint: str = "") -> dict[str, Any]:
    """A JSON-object file of an artefact; :class:`CheckpointError` ``"<where>: missing <name><hint>"``,
    ``"... is not valid JSON"`` or ``"... is not a JSON object"`` otherwise."""
    if not path.is_file():
        raise CheckpointError(f"{where}: missing {path.name}{hint}")
    try:
        value = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{where}: {path.name} is not valid JSON ({e})") from e
    if not isinstance(value, dict):
        raise CheckpointError(f"{where}: {path.name} is not a JSON object")
    return value


def read_header(directory: str | os.PathLike[str], *, expected_type: str | None = None) -> dict[str, Any]:
    """Read and validate ``config.json``: existence, JSON, type and format version."""
    d = Path(directory)
    if not d.is_dir():
        raise CheckpointError(f"checkpoint {d}: not a directory")
    header = read_json_object(d / CONFIG_FILE, where=f"checkpoint {d}")
    if "type" not in header:
        raise CheckpointError(f"checkpoint {d}: {CONFIG_FILE} has no 'type' key (not an fp2 checkpoint?)")
    if expected_type is not None and header["type"] != expected_type:
        raise CheckpointError(f"checkpoint {d}: is of type {header['type']!r}, expected {expected_type!r}")
    unknown = sorted(set(header) - HEADER_KEYS)
    if unknown:
        raise CheckpointError(
            f"checkpoint {d}: {CONFIG_FILE} has unknown key(s) {unknown}; expected only {sorted(HEADER_KEYS)}"
        )
    version = header.get("format_version")
    if isinstance(version, str):
        raise CheckpointError(
            f"checkpoint {d}: {CONFIG_FILE} format_version is the string {version!r}; "
            f"expected the integer {FORMAT_VERSION}"
        )
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {d}: format_version {version!r} is not supported (this fp2 reads {FORMAT_VERSION}); "
            f"written by fp2 {header.get('fp2_version', '?')}"
        )
    return header


def read_checkpoint(directory: str | os.PathLike[str], *, expected_type: str | None = None) -> Checkpoint:
    """Read a checkpoint directory written by :func:`write_checkpoint`."""
    d = Path(directory)
    header = read_header(d, expected_type=expected_type)
    state = _load_tensors(d / WEIGHTS_FILE, required=True)
    stats = _load_tensors(d / STATS_FILE, required=False)
    return Checkpoint(
        type=header["type"],
        config=header.get("config", {}),
        state_dict=state,
        stats=stats,
        meta=header.get("meta", {}),
    )


def _load_tensors(path: Path, *, required: bool) -> dict[str, torch.Tensor]:
    if not path.is_file():
        if required:
            raise CheckpointError(f"checkpoint {path.parent}: missing {path.name}")
        return {}
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path.parent}: {path.name} is truncated or corrupt ({e})") from e


def load_state_strict(module: torch.nn.Module, state_dict: Mapping[str, torch.Tensor], *, where: str) -> None:
    """Load ``state_dict`` into ``module``, reporting missing/unexpected keys and shape mismatches by name."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    mismatched = [
        f"{k}: checkpoint {tuple(state_dict[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in state_dict and tuple(own[k].shape) != tuple(state_dict[k].shape)
    ]
    problems = []
    if missing:
        problems.append(f"missing tensors {missing[:5]}{'…' if len(missing) > 5 else ''}")
    if unexpected:
        problems.append(f"unexpected tensors {unexpected[:5]}{'…' if len(unexpected) > 5 else ''}")
    if mismatched:
        problems.append("shape mismatch " + "; ".join(mismatched[:5]))
    if problems:
        raise CheckpointError(f"checkpoint {where}: " + ", ".join(problems))
    module.load_state_dict(dict(state_dict), strict=True)
