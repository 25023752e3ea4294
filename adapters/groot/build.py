"""Offline construction of lerobot's ``GrootPolicy``, and lerobot's on-disk policy layout (shared by the
lerobot-policy backends: GR00T, LingBot-VA).

``GrootPolicy.__init__`` always calls ``GR00TN17.from_pretrained(base_model_path)`` (a hub snapshot), and the
backbone's config comes from a hard-coded Cosmos-Reason2-2B function or ``AutoConfig`` (the hub again). Two
scoped patches, active only while one policy is being built, make construction local:

- ``Qwen3Backbone._from_backbone_config`` → build the Qwen3-VL model from the given config (no weights);
- ``GrootPolicy._create_groot_model`` → return the ``GR00TN17`` built here (cast to fp32 as lerobot does).

Weights use lerobot's ``save_pretrained`` layout: ``config.json`` (``GrootConfig``, ``"type": "groot"``) and
``model.safetensors`` with tied tensors (the unused LM head is tied to the embeddings) stored once.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any
from unittest import mock

import torch

from fp2.checkpoint import CheckpointError, load_state_strict
from fp2_adapters.groot.config import GrootBackendConfig
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM, TCP_STATE_DIM

WEIGHTS_FILE = "model.safetensors"
LEROBOT_CONFIG_FILE = "config.json"


@contextmanager
def _local_construction(backbone_config: Any) -> Iterator[None]:
    from lerobot.policies.groot import groot_n1_7
    from transformers import Qwen3VLForConditionalGeneration

    def from_backbone_config(self: Any, *, model_name: str, model_kwargs: dict, config_kwargs: dict) -> Any:
        return Qwen3VLForConditionalGeneration._from_config(backbone_config, **model_kwargs)

    with mock.patch.object(groot_n1_7.Qwen3Backbone, "_from_backbone_config", from_backbone_config):
        yield


def policy_config(backend: GrootBackendConfig, model_config: Mapping[str, Any], device: str = "cpu") -> Any:
    """lerobot's ``GrootConfig`` for FP2's batch layout: one VISUAL feature per camera, the 8-D TCP state,
    the 7-D normalised pose-delta action (see :mod:`fp2_adapters.groot.tcp_codec`)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.groot.configuration_groot import GrootConfig

    size = backend.image_size
    inputs = {
        f"observation.images.{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=(3, size, size))
        for cam in backend.cameras
    }
    inputs["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(TCP_STATE_DIM,))
    horizon = int(model_config["action_horizon"])
    return GrootConfig(
        input_features=inputs,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(MODEL_ACTION_DIM,))},
        chunk_size=horizon,
        n_action_steps=horizon,
        max_state_dim=int(model_config["max_state_dim"]),
        max_action_dim=int(model_config["max_action_dim"]),
        use_bf16=backend.use_bf16,
        device=device,
    )


def build_policy(
    backend: GrootBackendConfig,
    model_config: Mapping[str, Any],
    backbone_config: Mapping[str, Any],
    *,
    lerobot_config: Any | None = None,
    skip_init: bool = False,
) -> Any:
    """A randomly initialised ``GrootPolicy`` (``skip_init``: uninitialised, weights are loaded next)."""
    from lerobot.policies.groot import groot_n1_7
    from lerobot.policies.groot.modeling_groot import GrootPolicy
    from transformers import Qwen3VLConfig
    from transformers.initialization import no_init_weights

    if int(model_config["action_horizon"]) < backend.chunk_length:
        raise ValueError(
            f"GR00T backend: chunk_length={backend.chunk_length} exceeds the model's action_horizon="
            f"{model_config['action_horizon']}"
        )
    if (
        int(model_config["max_action_dim"]) < MODEL_ACTION_DIM
        or int(model_config["max_state_dim"]) < TCP_STATE_DIM
    ):
        raise ValueError(
            f"GR00T backend: max_action_dim/max_state_dim must be >= {MODEL_ACTION_DIM}/{TCP_STATE_DIM}, got "
            f"{model_config['max_action_dim']}/{model_config['max_state_dim']}"
        )
    qwen = Qwen3VLConfig(**dict(backbone_config))
    cfg = groot_n1_7.GR00TN17Config(**dict(model_config))
    init = no_init_weights() if skip_init else nullcontext()
    with _local_construction(qwen), init:
        model = groot_n1_7.GR00TN17(cfg, load_backbone_weights=False)
    pcfg = lerobot_config if lerobot_config is not None else policy_config(backend, model_config)

    def create_groot_model(self: Any) -> Any:
        if self.config.model_params_fp32:
            self._cast_model_parameters_to_fp32(model)
        return model

    with mock.patch.object(GrootPolicy, "_create_groot_model", create_groot_model):
        policy = GrootPolicy(pcfg)
    return policy.eval()


# --- lerobot layout --------------------------------------------------------------------------------
def _untied(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop tensors that alias an earlier one (safetensors refuses shared storage)."""
    seen: set[tuple[int, tuple[int, ...], torch.dtype]] = set()
    out: dict[str, torch.Tensor] = {}
    for name, tensor in state.items():
        key = (tensor.untyped_storage().data_ptr(), tuple(tensor.shape), tensor.dtype)
        if key in seen:
            continue
        seen.add(key)
        out[name] = tensor
    return out


def write_lerobot_layout(directory: Path, lerobot_config: Any, state: Mapping[str, torch.Tensor]) -> None:
    """``config.json`` + ``model.safetensors`` as ``GrootPolicy.save_pretrained`` writes them."""
    from safetensors.torch import save_file

    lerobot_config._save_pretrained(directory)
    tensors = {k: v.detach().contiguous().cpu() for k, v in _untied(state).items()}
    save_file(tensors, str(directory / WEIGHTS_FILE), metadata={"format": "pt"})


def read_lerobot_config(directory: str | os.PathLike[str], policy_type: str = "groot") -> Any:
    """The lerobot policy config in ``directory/config.json``; its ``type`` must be ``policy_type``."""
    import lerobot.policies  # noqa: F401  (registers every policy's config type for the decoder)
    from lerobot.configs.policies import PreTrainedConfig

    d = Path(directory)
    if not (d / LEROBOT_CONFIG_FILE).is_file():
        raise CheckpointError(f"{policy_type} checkpoint {d}: missing {LEROBOT_CONFIG_FILE}")
    try:
        cfg = PreTrainedConfig.from_pretrained(str(d), local_files_only=True)
    except Exception as e:  # draccus raises a variety of decoding errors
        raise CheckpointError(
            f"{policy_type} checkpoint {d}: {LEROBOT_CONFIG_FILE} is not a lerobot config ({e})"
        ) from e
    if getattr(cfg, "type", None) != policy_type:
        raise CheckpointError(
            f"{policy_type} checkpoint {d}: policy type is {getattr(cfg, 'type', None)!r}, "
            f"expected {policy_type!r}"
        )
    return cfg


def load_lerobot_weights(policy: torch.nn.Module, directory: str | os.PathLike[str]) -> None:
    """Load ``model.safetensors`` into ``policy`` strictly; tied tensors stored once are re-filled."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(directory) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"lerobot checkpoint {path.parent}: missing {WEIGHTS_FILE}")
    try:
        state = load_file(str(path))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"lerobot checkpoint {path.parent}: {WEIGHTS_FILE} is unreadable ({e})") from e
    own = policy.state_dict()
    by_storage: dict[int, list[str]] = {}
    for name, tensor in own.items():
        by_storage.setdefault(tensor.untyped_storage().data_ptr(), []).append(name)
    for names in by_storage.values():
        present = [n for n in names if n in state]
        for name in names:
            if name not in state and present:
                state[name] = state[present[0]]
    load_state_strict(policy, state, where=str(path.parent))
