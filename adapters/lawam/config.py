"""Configuration of the LaWAM-style world-action model (see :mod:`fp2_adapters.lawam.model`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from fp2.config import ConfigError, require_multiple, require_range

# Image normalisation each encoder family was trained with.
ENCODER_IMAGE_STATS = {
    "siglip": ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
    "dinov2": ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225)),
}


@dataclass(frozen=True)
class VisualEncoderConfig:
    """A frozen transformers vision encoder: ``SiglipVisionModel`` or ``Dinov2Model``.

    The sizes describe a *randomly initialised* encoder (tiny models, tests). A pretrained encoder is
    loaded from ``LawamConfig.encoder_path`` (transformers ``save_pretrained`` layout) and its own
    ``config.json`` wins; ``kind`` must match it.
    """

    kind: Literal["siglip", "dinov2"] = "siglip"
    hidden_size: int = 768
    num_layers: int = 12
    num_heads: int = 12
    intermediate_size: int = 3072
    patch_size: int = 16

    def __post_init__(self) -> None:
        if self.kind not in ENCODER_IMAGE_STATS:
            raise ConfigError(f"VisualEncoderConfig.kind: expected 'siglip' or 'dinov2', got {self.kind!r}")
        require_multiple(self, hidden_size="num_heads")


@dataclass(frozen=True)
class LawamConfig:
    """Shapes, rates and losses of :class:`~fp2_adapters.lawam.model.LawamModel`.

    Every camera image ``(3, image_size, image_size)`` gives ``(image_size / patch_size)²`` encoder patch
    tokens; the world model predicts the same number of **subgoal** tokens (the future frame's latent) from
    them, the instruction and ``latent_action_tokens`` learned latent-action tokens. The action expert reads
    the chunk (``chunk_length`` absolute TCP targets, ``action_period_s`` apart) from the subgoal and latent
    action.

    ``world_model_weight`` scales the latent world-model loss (future-frame encoder features), used when a
    batch carries ``next_observation.images.<cam>``; ``future_offset_s`` documents how far ahead that frame
    is.
    """

    cameras: tuple[str, ...] = ("global", "wrist")
    image_size: int = 224
    encoder: VisualEncoderConfig = field(default_factory=VisualEncoderConfig)
    encoder_path: str | None = None
    d_model: int = 256
    num_heads: int = 4
    world_model_layers: int = 4
    expert_layers: int = 2
    mlp_ratio: float = 4.0
    latent_action_tokens: int = 4
    chunk_length: int = 16
    action_period_s: float = 1.0 / 15.0
    vocab_size: int = 1024
    max_instruction_tokens: int = 16
    world_model_weight: float = 1.0
    future_offset_s: float = 1.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"LawamConfig.cameras: expected distinct names, got {list(self.cameras)}")
        require_multiple(self, image_size="encoder.patch_size", d_model="num_heads")
        counts = (
            "world_model_layers",
            "expert_layers",
            "latent_action_tokens",
            "chunk_length",
            "max_instruction_tokens",
        )
        require_range(self, **dict.fromkeys(counts, (1, None)))
        if self.vocab_size < 2:
            raise ConfigError(f"LawamConfig.vocab_size: expected >= 2 (pad + words), got {self.vocab_size}")
        if self.action_period_s <= 0 or self.future_offset_s <= 0:
            raise ConfigError("LawamConfig.action_period_s / future_offset_s: expected > 0 s")
        if self.world_model_weight < 0:
            raise ConfigError(f"LawamConfig.world_model_weight: expected >= 0, got {self.world_model_weight}")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"LawamConfig.dropout: expected in [0, 1), got {self.dropout}")

    @property
    def patches_per_camera(self) -> int:
        return (self.image_size // self.encoder.patch_size) ** 2

    @property
    def num_visual_tokens(self) -> int:
        return len(self.cameras) * self.patches_per_camera

    @property
    def num_tokens(self) -> int:
        """S of the contextual tokens: current visual + instruction + predicted subgoal tokens."""
        return 2 * self.num_visual_tokens + self.max_instruction_tokens


def tiny_config(**overrides: Any) -> LawamConfig:
    """32×32 images, a 2-layer SigLIP encoder (d=32, patch 8: 16 tokens/camera), d_model=32, 4-step chunks."""
    values: dict[str, Any] = {
        "image_size": 32,
        "encoder": VisualEncoderConfig(
            kind="siglip", hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64, patch_size=8
        ),
        "d_model": 32,
        "num_heads": 2,
        "world_model_layers": 2,
        "expert_layers": 1,
        "mlp_ratio": 2.0,
        "latent_action_tokens": 2,
        "chunk_length": 4,
        "vocab_size": 256,
        "max_instruction_tokens": 8,
    }
    values.update(overrides)
    return LawamConfig(**values)
