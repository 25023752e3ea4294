"""GR00T N1.7 at its real sizes with random weights, built offline (for :mod:`fp2.bench.gpu_check`).

The architecture is lerobot's own: ``GR00T_N1_7_DEFAULTS`` (the public N1.7 checkpoint's config: 32-block
DiT of width 1536, 4-layer VL self-attention, 40-step horizon, 4 flow-matching steps, backbone cut at
layer 16) and its hard-coded Cosmos-Reason2-2B backbone config (Qwen3-VL-2B: 24-block vision tower,
28-layer text model of width 2048, of which 16 are kept). Offline only the Qwen3-VL tokenizer is missing:
the tiny byte tokenizer stands in, so the backbone's special-token ids (image pad, vision start/end,
bos/eos) are moved to the byte tokenizer's ids — the embedding keeps its 151 936 rows and every tensor
its real shape. Images are 256² (N1.7's target size, 64 tokens each after the 2×2 merge) with the
230/256 centre crop of its eval transform; float32 weights under bfloat16 autocast, lerobot's defaults.
"""

from __future__ import annotations

import copy
from typing import Any

import torch

from fp2.config import config_from_dict, config_to_dict
from fp2_adapters.groot.backend import GrootBackend
from fp2_adapters.groot.config import TINY_SPECIAL_TOKENS, GrootBackendConfig

_TOKEN_IDS = {
    "image_token_id": "<|image_pad|>",
    "video_token_id": "<|video_pad|>",
    "vision_start_token_id": "<|vision_start|>",
    "vision_end_token_id": "<|vision_end|>",
}
_TEXT_TOKEN_IDS = {"bos_token_id": "<|endoftext|>", "eos_token_id": "<|im_end|>"}


def full_size_backend_config(**overrides: Any) -> GrootBackendConfig:
    """256² images with N1.7's 230/256 eval crop, bfloat16 autocast; other fields FP2's defaults."""
    values: dict[str, Any] = {"image_size": 256, "crop_fraction": 230 / 256, "use_bf16": True}
    values.update(overrides)
    return config_from_dict(
        GrootBackendConfig,
        {**config_to_dict(GrootBackendConfig()), **values},
        where="groot full-size config",
    )


def full_size_model_configs() -> tuple[dict[str, Any], dict[str, Any]]:
    """``(GR00TN17Config kwargs, Qwen3VLConfig kwargs)`` of the real N1.7, token ids → byte tokenizer's."""
    from lerobot.policies.groot import groot_n1_7

    model = copy.deepcopy(groot_n1_7.GR00T_N1_7_DEFAULTS)
    backbone = groot_n1_7._cosmos_reason2_qwen3_vl_config().to_dict()
    for key, token in _TOKEN_IDS.items():
        backbone[key] = TINY_SPECIAL_TOKENS.index(token)
    for key, token in _TEXT_TOKEN_IDS.items():
        backbone["text_config"][key] = TINY_SPECIAL_TOKENS.index(token)
    return model, backbone


def build_full_size(device: str, seed: int = 0, **config_overrides: Any) -> GrootBackend:
    """A random full-size GR00T N1.7 on ``device`` (initialised there, not copied from the CPU)."""
    from fp2_adapters.groot.build import build_policy
    from fp2_adapters.groot.inputs import build_tiny_tokenizer

    config = full_size_backend_config(**config_overrides)
    model_config, backbone_config = full_size_model_configs()
    with torch.random.fork_rng(devices=[]), torch.device(device):
        torch.manual_seed(seed)
        policy = build_policy(config, model_config, backbone_config)
    backend = GrootBackend(config, policy, build_tiny_tokenizer(), model_config, backbone_config)
    return backend.to(device)
