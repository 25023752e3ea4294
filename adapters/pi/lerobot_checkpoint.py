"""Build lerobot's π0 / π0.5 policies and read/write them in lerobot's ``save_pretrained`` layout, offline.

A backend directory is a lerobot policy directory plus FP2's additions::

    config.json                      lerobot PI0Config / PI05Config (draccus, "type": "pi0" | "pi05")
    model.safetensors                base weights (LoRA never folded in)
    policy_preprocessor.json  + policy_preprocessor_step_*_normalizer_processor.safetensors
    policy_postprocessor.json + policy_postprocessor_step_*_unnormalizer_processor.safetensors
    tokenizer/                       the tokenizer (tokenizer.json, tokenizer_config.json, …)
    adapter/                         optional peft LoRA adapter (written by the core, fp2.lora)
    fp2_backend.json                 FP2 metadata: backend name, PiBackendConfig, action layout, subfolders

lerobot's own ``PI0Policy.from_pretrained`` is not used for loading: it returns a randomly initialised
model (with a printed warning) when the weights file is missing or does not match. Here a missing file,
a missing/unexpected tensor or a shape mismatch is a :class:`fp2.checkpoint.CheckpointError`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from fp2.checkpoint import CheckpointError, atomic_directory, load_state_strict
from fp2.config import ConfigError
from fp2_adapters.pi.action_space import IMAGE_PREFIX, policy_features
from fp2_adapters.pi.config import VARIANTS, PiBackendConfig, TinyPiArchitecture
from fp2_adapters.pi.tiny import tiny_architecture

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
META_FILE = "fp2_backend.json"
META_FORMAT = "fp2.pi_backend"
TOKENIZER_DIR = "tokenizer"
_FP2_OWNED = ("input_features", "output_features", "type", "device")


@contextlib.contextmanager
def hub_offline() -> Iterator[None]:
    """``HF_HUB_OFFLINE=1`` for the duration (env var and huggingface_hub's cached flag, which is read at
    import): any hub request made while building or loading fails instead of downloading."""
    import huggingface_hub.constants as hub

    saved_env, saved_flag = os.environ.get("HF_HUB_OFFLINE"), hub.HF_HUB_OFFLINE
    os.environ["HF_HUB_OFFLINE"] = "1"
    hub.HF_HUB_OFFLINE = True
    try:
        yield
    finally:
        hub.HF_HUB_OFFLINE = saved_flag
        if saved_env is None:
            os.environ.pop("HF_HUB_OFFLINE", None)
        else:
            os.environ["HF_HUB_OFFLINE"] = saved_env


def policy_classes(variant: str) -> tuple[type, type]:
    """``(ConfigClass, PolicyClass)`` of lerobot's π0 (``"pi0"``) or π0.5 (``"pi05"``). Imports lerobot."""
    if variant == "pi0":
        from lerobot.policies.pi0 import PI0Config, PI0Policy

        return PI0Config, PI0Policy
    from lerobot.policies.pi05 import PI05Config, PI05Policy

    return PI05Config, PI05Policy


def resolve_device(device: str | None) -> str:
    """``None`` → cuda, else mps, else cpu (lerobot's order, without its log line on CPU-only machines)."""
    if device is not None:
        return device
    if torch.cuda.is_available():
        return "cuda"
    return "mps" if torch.backends.mps.is_available() else "cpu"


def policy_config_fields(variant: str) -> set[str]:
    config_cls, _ = policy_classes(variant)
    return {f.name for f in dataclasses.fields(config_cls)} - set(_FP2_OWNED)


def make_policy_config(config: PiBackendConfig, base: Any | None, overrides: dict[str, Any]) -> Any:
    """The lerobot config: ``base`` (from a checkpoint) or defaults, ``overrides`` applied, FP2's 8-D
    state/action features and cameras set, device resolved."""
    config_cls, _ = policy_classes(config.variant)
    values = (
        {f.name: getattr(base, f.name) for f in dataclasses.fields(config_cls)} if base is not None else {}
    )
    unknown = sorted(set(overrides) - policy_config_fields(config.variant))
    if unknown:
        raise ConfigError(
            f"{config.variant} backend: unknown setting(s) {unknown}; expected PiBackendConfig fields "
            f"{sorted(f.name for f in dataclasses.fields(PiBackendConfig))} or lerobot "
            f"{config_cls.__name__} fields (e.g. chunk_size, n_action_steps, num_inference_steps, "
            "image_resolution, tokenizer_max_length, dtype)"
        )
    values.update(overrides)
    default_resolution = next(
        f.default for f in dataclasses.fields(config_cls) if f.name == "image_resolution"
    )
    resolution = tuple(values.get("image_resolution", default_resolution))
    inputs, outputs = policy_features(config.cameras, resolution)  # type: ignore[arg-type]
    values.update(input_features=inputs, output_features=outputs, device=resolve_device(config.device))
    try:
        return config_cls(**values)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{config.variant} backend: invalid lerobot {config_cls.__name__}: {e}") from e


def build_policy(variant: str, policy_config: Any, tiny: TinyPiArchitecture | None) -> Any:
    """lerobot's ``PI0Policy`` / ``PI05Policy`` for ``policy_config`` (random weights; tiny sizes if set)."""
    _, policy_cls = policy_classes(variant)
    context = tiny_architecture(tiny, variant) if tiny is not None else contextlib.nullcontext()
    with context:
        return policy_cls(policy_config)


def check_layout(directory: Path, variant: str | None) -> dict[str, Any]:
    """Validate a lerobot π policy directory (of ``variant``, or either if ``None``); return its raw
    ``config.json``."""
    what = f"{variant or 'π'} checkpoint {directory}"
    if not directory.is_dir():
        raise CheckpointError(f"{what}: not a directory")
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        if not (directory / name).is_file():
            raise CheckpointError(
                f"{what}: missing {name} (expected lerobot's save_pretrained layout: "
                f"{CONFIG_FILE} + {WEIGHTS_FILE})"
            )
    try:
        raw = json.loads((directory / CONFIG_FILE).read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{what}: {CONFIG_FILE} is not valid JSON ({e})") from e
    kind = raw.get("type") if isinstance(raw, dict) else None
    expected = (variant,) if variant is not None else VARIANTS
    if kind not in expected:
        hint = f"; load it with backend {kind!r}" if kind in VARIANTS else ""
        raise CheckpointError(
            f"{what}: {CONFIG_FILE} has type {kind!r}, expected {' or '.join(expected)}{hint}"
        )
    return raw


def read_policy_config(directory: Path, variant: str) -> Any:
    """lerobot's own config decoding of ``config.json`` (a local file; the hub is never asked)."""
    from lerobot.configs import PreTrainedConfig

    policy_classes(variant)  # registers the "pi0"/"pi05" config subclass
    try:
        return PreTrainedConfig.from_pretrained(directory, local_files_only=True)
    except Exception as e:  # draccus raises its own decoding errors
        raise CheckpointError(f"{variant} checkpoint {directory}: cannot decode {CONFIG_FILE}: {e}") from e


def read_meta(directory: Path) -> dict[str, Any] | None:
    path = directory / META_FILE
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"checkpoint {directory}: {META_FILE} is not valid JSON ({e})") from e
    if not isinstance(meta, dict) or meta.get("format") != META_FORMAT:
        raise CheckpointError(f"checkpoint {directory}: {META_FILE} is not an {META_FORMAT} file")
    return meta


def cameras_of(policy_config: Any) -> tuple[str, ...]:
    """Camera names of a lerobot config's VISUAL features, in the model's slot order."""
    return tuple(k[len(IMAGE_PREFIX) :] for k in policy_config.image_features if k.startswith(IMAGE_PREFIX))


def write_directory(
    target: Path,
    *,
    policy: Any,
    state_dict: dict[str, torch.Tensor],
    processors: tuple[Any, ...],
    tokenizer: Any,
    meta: dict[str, Any],
) -> None:
    """Atomically write the layout above: lerobot's own ``save_pretrained`` for the policy (with
    ``state_dict``, the base weights) and its processors, the tokenizer's (the core adds the adapter)."""
    with atomic_directory(target) as tmp:
        policy.save_pretrained(tmp, state_dict=state_dict)
        for pipeline in processors:
            pipeline.save_pretrained(tmp)
        tokenizer.save_pretrained(str(tmp / TOKENIZER_DIR))
        (tmp / META_FILE).write_text(json.dumps(meta, indent=2))


def load_weights(policy: torch.nn.Module, directory: Path) -> None:
    """Load ``model.safetensors`` strictly. Keys without lerobot's ``model.`` prefix (openpi conversions)
    go through lerobot's own ``_fix_pytorch_state_dict_keys`` first; tensors that
    ``save_pretrained`` de-duplicated (tied weights) are restored from their storage mate."""
    from safetensors.torch import load_file

    path = directory / WEIGHTS_FILE
    try:
        raw = load_file(str(path))
    except Exception as e:  # safetensors raises its own error types on corrupt files
        raise CheckpointError(f"checkpoint {directory}: cannot read {WEIGHTS_FILE}: {e}") from e
    own = policy.state_dict()
    state = raw
    if not set(raw) <= set(own):
        fixed = policy._fix_pytorch_state_dict_keys(raw, policy.config)
        state = {k if k.startswith("model.") else f"model.{k}": v for k, v in fixed.items()}
    by_storage: dict[int, list[str]] = {}
    for name, tensor in own.items():
        by_storage.setdefault(tensor.data_ptr(), []).append(name)
    for names in by_storage.values():
        present = [n for n in names if n in state]
        for name in names:
            if name not in state and present:
                state[name] = state[present[0]]
    load_state_strict(policy, state, where=str(directory))
