"""Configuration of the π0 / π0.5 backends: what FP2 adds to lerobot's own ``PI0Config`` / ``PI05Config``.

The lerobot config (saved as the checkpoint's ``config.json``) stays the source of truth for the model:
chunk size, denoising steps, image resolution, tokenizer length, dtype. :class:`PiBackendConfig` holds
only what FP2 needs besides it — cameras, the chunk's sample period, the device, the sampling noise seed
and, for tiny random models, the shrunken architecture (lerobot's config cannot describe it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from fp2.config import ConfigError, require_multiple, require_range

PiVariant = Literal["pi0", "pi05"]
VARIANTS: tuple[str, ...] = ("pi0", "pi05")
GEMMA_NUM_HEADS = 8
"""lerobot's joint VLM/expert attention reshapes to ``8 * head_dim`` (``compute_layer_complete``)."""


@dataclass(frozen=True)
class TinyPiArchitecture:
    """Sizes of a tiny random π0 / π0.5 built offline (tests, ``--tiny``).

    lerobot only knows the ``gemma_2b`` / ``gemma_300m`` variants and fixes SigLIP's sizes in
    ``PaliGemmaWithExpertModel``; :func:`fp2_adapters.pi.tiny.tiny_architecture` patches both while the
    model is built. Both Gemmas need the same depth, head count (8) and head_dim (their attention is joint).
    """

    vlm_width: int = 64
    vlm_mlp_dim: int = 128
    expert_width: int = 32
    expert_mlp_dim: int = 64
    depth: int = 2
    head_dim: int = 16
    num_kv_heads: int = 1
    vision_width: int = 32
    vision_mlp_dim: int = 64
    vision_layers: int = 1
    vision_heads: int = 2
    patch_size: int = 4
    vocab_size: int = 384

    def __post_init__(self) -> None:
        counts = (
            "vlm_width",
            "vlm_mlp_dim",
            "expert_width",
            "expert_mlp_dim",
            "depth",
            "head_dim",
            "num_kv_heads",
            "vision_width",
            "vision_mlp_dim",
            "vision_layers",
            "vision_heads",
            "patch_size",
            "vocab_size",
        )
        require_range(self, **dict.fromkeys(counts, (1, None)))
        if GEMMA_NUM_HEADS % self.num_kv_heads != 0:
            raise ConfigError(
                f"TinyPiArchitecture.num_kv_heads={self.num_kv_heads}: must divide {GEMMA_NUM_HEADS} heads"
            )
        require_multiple(self, vision_width="vision_heads")


@dataclass(frozen=True)
class PiBackendConfig:
    """FP2-side settings of a π0 (``variant="pi0"``) or π0.5 (``"pi05"``) backend.

    ``cameras`` name the ``observation.images.<cam>`` inputs in the order the model sees them.
    ``action_period_s`` is the time between chunk entries (the paper samples chunks at 15 Hz).
    ``device`` ``None`` lets lerobot pick (cuda > mps > cpu). ``noise_seed`` makes every
    :meth:`~fp2_adapters.pi.backend.PiBackend.infer` draw the same flow-matching noise (deterministic
    chunks); ``None`` draws from torch's global RNG like lerobot does. ``tiny`` is the architecture of a
    tiny random model, ``None`` for the real sizes.
    """

    variant: PiVariant = "pi0"
    cameras: tuple[str, ...] = ("global", "wrist")
    action_period_s: float = 1.0 / 15.0
    device: str | None = None
    noise_seed: int | None = None
    tiny: TinyPiArchitecture | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(
                f"PiBackendConfig.variant: expected one of {list(VARIANTS)}, got {self.variant!r}"
            )
        if not self.cameras:
            raise ConfigError("PiBackendConfig.cameras: expected at least one camera name")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"PiBackendConfig.cameras: duplicate names in {list(self.cameras)}")
        if any(not c or "." in c for c in self.cameras):
            raise ConfigError(
                f"PiBackendConfig.cameras: names must be non-empty and dot-free, got {self.cameras}"
            )
        if self.action_period_s <= 0:
            raise ConfigError(f"PiBackendConfig.action_period_s: expected > 0 s, got {self.action_period_s}")


def tiny_policy_overrides(variant: str) -> dict[str, object]:
    """lerobot config values of the tiny models: 32×32 images, 8-step chunks, 4 denoising steps.

    π0.5's prompt carries the discretised 8-D state (``Task: …, State: 8 numbers;\\nAction:``), hence
    its longer token budget.
    """
    return {
        "chunk_size": 8,
        "n_action_steps": 8,
        "num_inference_steps": 4,
        "image_resolution": (32, 32),
        "tokenizer_max_length": 16 if variant == "pi0" else 32,
    }
