"""``OracleBackend``: PRIVILEGED, sim diagnostics only — the camera-only plan of the world as RFM chunks.

What it measures: FP2's contribution apart from the RFM's learning. Its chunks are the motion a perfect
camera-only planner gives (:mod:`fp2_plugins.mujoco.camera_plan`: the expert's reference recorded in a twin
world with the same visible part), so "oracle alone" (S = 0) vs "oracle + FP2" isolates what ψ + π_F add when
the motion is right. It is labelled privileged in ``fp2 plugins`` and in every report that uses it.

Inputs. At run time the sim robot supplies ``privileged.camera_plan`` and ``privileged.time_s``
(:meth:`fp2.robots.sim.TaskEnvRobot.privileged_observation`; the runtime adds them only for a backend with
``privileged = True``). On dataset frames (stage 2's token cache) the plan is the dataset's own ``action``
chunk — the demo expert's commanded reference, i.e. the camera-only plan of the demo world — and the time is
``timestamp``.

Contextual tokens carry what a competent RFM's context carries, from frozen random weights (nothing is
trained; stage 1 is a no-op): per camera a ``grid × grid`` patch encoding of the image, one token for the
proprio state, one for the time since the episode started (sinusoidal), and one per chunk waypoint relative to
the current TCP (what the plan is about to do: approach, descend, hold, ...). Shapes: ``tokens (B, S, D)``
with ``S = len(cameras) · grid² + 2 + chunk_length``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from fp2.backend import BackendCapabilityError, BackendInfo, RFMOutput
from fp2.checkpoint import Checkpoint, load_state_strict
from fp2.config import ConfigError, config_from_dict, config_to_dict, require_multiple, require_range
from fp2.config_backend import ConfigBackend

CHECKPOINT_TYPE = "fp2.oracle_backend"
PLAN_KEY = "privileged.camera_plan"
TIME_KEY = "privileged.time_s"
_TIME_FREQS_HZ = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 6.4)


@dataclass(frozen=True)
class OracleConfig:
    cameras: tuple[str, ...] = ("global", "wrist")
    image_size: int = 64  # images are resized to this before the patch encoding
    grid: int = 4  # image tokens per camera: grid × grid
    token_dim: int = 64
    chunk_length: int = 16
    action_period_s: float = 1.0 / 15.0
    seed: int = 0  # the frozen encoder's weights

    def __post_init__(self) -> None:
        require_range(self, grid=(1, None), token_dim=(1, None), chunk_length=(1, None))
        require_multiple(self, image_size="grid")
        if not self.action_period_s > 0:
            raise ConfigError(f"OracleConfig.action_period_s={self.action_period_s}: expected > 0")


class OracleEncoder(nn.Module):
    """Frozen random token encoder (see the module docstring)."""

    def __init__(self, cfg: OracleConfig) -> None:
        super().__init__()
        patch = cfg.image_size // cfg.grid
        d = cfg.token_dim
        self.cfg = cfg
        self.patch = nn.Conv2d(3, d, kernel_size=patch, stride=patch)
        self.camera = nn.Parameter(torch.randn(len(cfg.cameras), 1, d) * 0.5)
        self.state = nn.Linear(8, d)
        self.time = nn.Linear(2 * len(_TIME_FREQS_HZ), d)
        self.waypoint = nn.Linear(8, d)
        self.step = nn.Parameter(torch.randn(cfg.chunk_length, d) * 0.5)
        self.norm = nn.LayerNorm(d, elementwise_affine=False)

    def forward(
        self, images: list[torch.Tensor], state: torch.Tensor, time_s: torch.Tensor, chunk: torch.Tensor
    ) -> torch.Tensor:
        """Per camera (B, 3, H, W) in [0, 1]; state (B, 8); time_s (B,); chunk (B, H_a, 8) → (B, S, D)."""
        tokens = []
        for i, img in enumerate(images):
            x = nn.functional.interpolate(img, size=self.cfg.image_size, mode="bilinear", antialias=True)
            tokens.append(self.patch(x * 2.0 - 1.0).flatten(2).transpose(1, 2) + self.camera[i])
        tokens.append(self.state(state)[:, None])
        freqs = torch.tensor(_TIME_FREQS_HZ, dtype=time_s.dtype) * 2 * math.pi
        phase = time_s[:, None] * freqs
        tokens.append(self.time(torch.cat([phase.sin(), phase.cos()], dim=1))[:, None])
        rel = chunk.clone()
        rel[..., :3] = (chunk[..., :3] - state[:, None, :3]) * 100.0  # cm from the current TCP
        tokens.append(self.waypoint(rel) + self.step)
        return self.norm(torch.cat(tokens, dim=1))


class OracleBackend(ConfigBackend):
    """The privileged camera-only plan as an RFM (see the module docstring)."""

    name = "oracle"
    config_class = OracleConfig
    checkpoint_type = CHECKPOINT_TYPE
    privileged = True
    """The runtime adds the robot's ``privileged_observation()`` to this backend's batches."""
    trainable = False
    """Stage 1 is a no-op: there is nothing to adapt."""

    def __init__(self, config: OracleConfig) -> None:
        self.config = config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self._module: nn.Module = OracleEncoder(config)
        self.freeze()
        self.num_forward_calls = 0

    @classmethod
    def create(
        cls, checkpoint: str | None = None, tiny: bool = False, seed: int = 0, **overrides: Any
    ) -> OracleBackend:
        """Load a saved oracle from ``checkpoint`` or build one (``tiny``: 16×16 images, D = 16)."""
        if checkpoint is not None:
            return cls.load(checkpoint)
        values = {**config_to_dict(OracleConfig(seed=seed)), **overrides}
        if tiny:
            values.update(image_size=16, grid=2, token_dim=16)
        return cls(config_from_dict(OracleConfig, values, where="oracle config"))

    # --- what it is --------------------------------------------------------------------------
    @property
    def info(self) -> BackendInfo:
        c = self.config
        return BackendInfo(c.token_dim, c.chunk_length, c.action_period_s, cameras=tuple(c.cameras))

    # --- running it --------------------------------------------------------------------------
    def _plan_chunk(self, batch: Any, b: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, H_a, 8) chunk and (B,) time (s) from the privileged plan, or from a dataset batch."""
        h, dt = self.chunk_length, self.action_period_s
        if PLAN_KEY in batch:
            plans = batch[PLAN_KEY]
            plans = list(plans) if isinstance(plans, list | tuple) else [plans] * b
            times = torch.as_tensor(batch[TIME_KEY], dtype=torch.float64).reshape(-1).expand(b)
            chunks = [
                p.sample(float(t) + np.arange(h) * dt) for p, t in zip(plans, times.tolist(), strict=True)
            ]
            return torch.as_tensor(np.stack(chunks), dtype=torch.float32), times.float()
        if "action" in batch and "timestamp" in batch:
            chunk = torch.as_tensor(batch["action"], dtype=torch.float32)
            if chunk.shape[1:] != (h, 8):
                raise ValueError(
                    f"oracle: dataset action chunk has shape {tuple(chunk.shape)}; expected (B, {h}, 8)"
                )
            return chunk, torch.as_tensor(batch["timestamp"], dtype=torch.float32).reshape(-1)
        raise ValueError(
            f"oracle: the batch has neither {PLAN_KEY!r} (+ {TIME_KEY!r}) from a sim robot nor a dataset "
            "'action' chunk with 'timestamp' (the oracle is privileged: FP2's sim and its demos only)"
        )

    @torch.no_grad()
    def infer(self, batch: Any) -> RFMOutput:
        state = torch.as_tensor(batch["observation.state"], dtype=torch.float32)
        b = state.shape[0]
        chunk, time_s = self._plan_chunk(batch, b)
        images = [torch.as_tensor(batch[f"observation.images.{cam}"]).float() for cam in self.camera_names]
        tokens = self._module(images, state, time_s, chunk)
        self.num_forward_calls += 1
        # The first waypoint is the plan at the observation time.
        return self.output(chunk, tokens, action_start_s=0.0)

    def training_loss(self, batch: Any) -> torch.Tensor:
        raise BackendCapabilityError(
            "oracle: nothing to train (stage 1 is a no-op for the privileged oracle)"
        )

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        g = torch.Generator().manual_seed(seed)
        b, s, h = batch_size, self.config.image_size, self.chunk_length
        state = torch.cat(
            [0.1 * torch.randn(b, 3, generator=g), torch.tensor([[0.0, 1.0, 0.0, 0.0, 1.0]] * b)], 1
        )
        batch: dict[str, Any] = {
            f"observation.images.{c}": torch.rand(b, 3, s, s, generator=g) for c in self.camera_names
        }
        batch["observation.state"] = state
        batch["task"] = ["insert the peg into the hole"] * b
        steps = torch.arange(h, dtype=torch.float32)[None, :, None]
        chunk = state[:, None, :].repeat(1, h, 1)
        chunk[..., 2:3] -= 0.002 * steps  # a slow descent
        batch["action"] = chunk
        batch["timestamp"] = torch.rand(b, generator=g) * 5.0
        if with_actions:
            batch["action_is_pad"] = torch.zeros(b, h, dtype=torch.bool)
        return batch

    # --- persistence (the checkpoint: :class:`~fp2.config_backend.ConfigBackend`'s) ------------
    def checkpoint_meta(self) -> dict[str, Any]:
        return {"privileged": True}

    @classmethod
    def from_checkpoint(cls, config: OracleConfig, checkpoint: Checkpoint, directory: Path) -> OracleBackend:
        backend = cls(config)
        load_state_strict(backend._module, checkpoint.state_dict, where=str(directory))
        return backend.freeze()


__all__ = ["CHECKPOINT_TYPE", "OracleBackend", "OracleConfig"]
