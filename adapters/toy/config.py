"""Configuration of the toy RFM: a small VLA (conv keypoints or ViT patches) that learns sim tasks on CPU."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from fp2.config import ConfigError, require_multiple, require_range


@dataclass(frozen=True)
class ToyRFMConfig:
    """Shapes and rates of :class:`fp2_adapters.toy.model.ToyVLA`.

    Images are ``(3, image_size, image_size)`` per camera. ``image_encoder="keypoints"`` (the default)
    encodes each with a conv stack of ``conv_channels`` into ``num_keypoints`` spatial-soft-argmax keypoint
    tokens plus ``feature_grid²`` pooled appearance tokens (:mod:`fp2_adapters.toy.vision`);
    ``"patches"`` cuts it into ``(image_size / patch_size)²`` ViT patch tokens learnt from scratch (the
    original toy, kept for the comparison in docs/results.md). ``shift_px`` > 0 applies DrQ random-shift
    augmentation to the cameras in ``shift_cameras`` during training.

    State and actions use :data:`fp2.backend.TCP_POSE_QUAT_GRIPPER` (8-D). ``proprio_xy=False`` (the
    default) hides the TCP's absolute x and y from the proprio token: actions are deltas from the current
    pose, so the model needs no absolute position, and with a few dozen demos "start xy → offset" can be
    memorised per training world instead of read off the cameras (a guard; alone it did not change the
    closed-loop result, see docs/results.md). The chunk has
    ``chunk_length`` (H_a) absolute TCP targets spaced ``action_period_s`` apart (the paper samples
    chunks at 15 Hz). ``wrench_token=True`` adds ``"observation.wrench"`` (B, 6) as one more input
    token: the force-aware RFM baseline (ForceVLA / TA-VLA style), not FP2's own method.

    ``pose_loss`` is the stage-1 loss on normalised pose deltas. MSE is the default because L1's
    sign-only gradients let training settle on per-group medians (e.g. one answer per gripper state)
    before the model has learnt to localise objects; ``"l1"`` remains available.
    """

    cameras: tuple[str, ...] = ("global", "wrist")
    image_size: int = 64
    patch_size: int = 8
    state_dim: int = 8
    action_dim: int = 8
    d_model: int = 128
    num_layers: int = 4
    num_heads: int = 4
    mlp_ratio: float = 4.0
    action_head_layers: int = 2
    chunk_length: int = 16
    action_period_s: float = 1.0 / 15.0
    vocab_size: int = 1024
    max_instruction_tokens: int = 16
    dropout: float = 0.0
    pose_loss: Literal["mse", "l1"] = "mse"
    wrench_token: bool = False
    image_encoder: Literal["keypoints", "patches"] = "keypoints"
    conv_channels: int = 16
    num_keypoints: int = 16
    feature_grid: int = 4
    shift_px: int = 0
    shift_cameras: tuple[str, ...] = ("global",)
    proprio_xy: bool = False

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ConfigError("ToyRFMConfig.cameras: expected at least one camera name")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"ToyRFMConfig.cameras: duplicate names in {list(self.cameras)}")
        require_multiple(self, image_size="patch_size", d_model="num_heads")
        if self.image_encoder not in ("keypoints", "patches"):
            raise ConfigError(
                f"ToyRFMConfig.image_encoder: expected 'keypoints' or 'patches', got {self.image_encoder!r}"
            )
        if self.image_encoder == "keypoints" and self.image_size % 4 != 0:
            raise ConfigError(
                f"ToyRFMConfig.image_size={self.image_size}: the keypoint encoder needs a multiple of 4"
            )
        unknown = sorted(set(self.shift_cameras) - set(self.cameras))
        if unknown:
            raise ConfigError(f"ToyRFMConfig.shift_cameras: {unknown} not in cameras {list(self.cameras)}")
        if self.shift_px < 0:
            raise ConfigError(f"ToyRFMConfig.shift_px: expected >= 0, got {self.shift_px}")
        if self.patch_size % 2 != 0:
            raise ConfigError(f"ToyRFMConfig.patch_size={self.patch_size}: expected an even number")
        if self.state_dim != 8 or self.action_dim != 8:
            raise ConfigError(
                "ToyRFMConfig.state_dim/action_dim: the toy RFM uses TCP_POSE_QUAT_GRIPPER "
                f"(x, y, z, qw, qx, qy, qz, gripper), i.e. 8; got {self.state_dim}/{self.action_dim}"
            )
        counts = ("num_layers", "num_heads", "action_head_layers", "chunk_length", "max_instruction_tokens",
                  "conv_channels", "num_keypoints", "feature_grid")  # fmt: skip
        require_range(self, **dict.fromkeys(counts, (1, None)))
        if self.vocab_size < 2:
            raise ConfigError(f"ToyRFMConfig.vocab_size: expected >= 2 (pad + words), got {self.vocab_size}")
        if self.action_period_s <= 0:
            raise ConfigError(f"ToyRFMConfig.action_period_s: expected > 0 s, got {self.action_period_s}")
        if self.pose_loss not in ("mse", "l1"):
            raise ConfigError(f"ToyRFMConfig.pose_loss: expected 'mse' or 'l1', got {self.pose_loss!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"ToyRFMConfig.dropout: expected in [0, 1), got {self.dropout}")

    @property
    def patches_per_camera(self) -> int:
        """Vision tokens per camera: keypoints + pooled grid, or ViT patches."""
        if self.image_encoder == "keypoints":
            return self.num_keypoints + self.feature_grid**2
        return (self.image_size // self.patch_size) ** 2

    @property
    def num_tokens(self) -> int:
        """S: image patches of every camera + proprio (+ wrench) + instruction tokens."""
        extra = 2 if self.wrench_token else 1
        return len(self.cameras) * self.patches_per_camera + extra + self.max_instruction_tokens


def tiny_config(**overrides: object) -> ToyRFMConfig:
    """A config that builds in milliseconds, for tests and ``--tiny`` runs (16×16 images, d=32)."""
    base = {
        "image_size": 16,
        "patch_size": 4,
        "d_model": 32,
        "num_layers": 2,
        "num_heads": 2,
        "mlp_ratio": 2.0,
        "action_head_layers": 1,
        "chunk_length": 4,
        "vocab_size": 256,
        "max_instruction_tokens": 8,
        "conv_channels": 8,
        "num_keypoints": 4,
        "feature_grid": 2,
    }
    base.update(overrides)
    return ToyRFMConfig(**base)  # type: ignore[arg-type]
