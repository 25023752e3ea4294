"""``PolicyStack``: the frozen RFM, ψ and π_F behind two calls, one per rate.

* :meth:`PolicyStack.infer_context` (2 Hz): one RFM inference → the action chunk, then ψ (tokens → z)
  and π_F's context branch (``encode_context``) once, cached in a :class:`ContextResult`; the 50 Hz
  calls reuse it until the next chunk arrives.
* :meth:`PolicyStack.predict` (50 Hz): π_F on the cached context + fresh wrench / proprio windows →
  a :class:`~fp2.control.safety.PolicyCommand` (Σ, S probabilities, Ŵ) and, for ``+regen`` variants,
  the re-generated pose chunk.

Each call reports its own wall time (ms), which the episode log keeps per stage.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from fp2.backend import RFMBackend, RFMOutput
from fp2.compressor import ContextCompressor
from fp2.config import ConfigError
from fp2.control.safety import PolicyCommand
from fp2.force_policy import ForcePolicy, ForcePolicyInputs
from fp2.robots.interface import RobotState
from fp2.runtime.config import ControlMode

_POSE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz")


@dataclass(frozen=True)
class ContextResult:
    """One 2 Hz inference, cached for the 50 Hz calls.

    Attributes:
        chunk: ``(H_a, 7|8)`` float64 TCP poses (x, y, z, qw, qx, qy, qz[, gripper]), base frame.
        chunk_period_s: seconds between chunk entries.
        z: ``(1, d)`` ψ's compact token (None without ψ).
        features: ``(1, C)`` π_F's encoded context (None without π_F or for context ``"none"``).
        rfm_ms, psi_ms: wall time of the RFM call and of ψ + π_F's context branch.
        chunk_start_s: time of ``chunk[0]`` after the observation the chunk was predicted from (the
            backend's ``RFMOutput.action_start_s``); None: unknown (alignment places it by DTW alone).
    """

    chunk: np.ndarray
    chunk_period_s: float
    z: torch.Tensor | None
    features: torch.Tensor | None
    rfm_ms: float
    psi_ms: float
    chunk_start_s: float | None = None


@dataclass(frozen=True)
class ForceResult:
    """One 50 Hz π_F output: ``command`` for the safety layer, ``regen`` ``(K, 8)`` a_F or None, ``pi_ms``."""

    command: PolicyCommand
    regen: np.ndarray | None
    pi_ms: float


def _image_tensor(img: np.ndarray, name: str) -> torch.Tensor:
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"camera {name!r}: expected an (H, W, 3) image, got shape {a.shape}")
    t = torch.from_numpy(np.ascontiguousarray(a)).permute(2, 0, 1).unsqueeze(0)
    return t.float() / 255.0 if t.dtype == torch.uint8 else t.float()


class PolicyStack:
    """RFM backend + optional ψ + optional π_F, run at their rates (see the module docstring).

    Args:
        backend: the frozen RFM; its action layout must start with the TCP pose (x, y, z, qw, qx, qy, qz).
        compressor: ψ; required when π_F's context is ``"z"``.
        force_policy: π_F; required except in ``foundation_only`` mode.
        instruction: the task instruction given to the RFM.
    """

    def __init__(
        self,
        backend: RFMBackend,
        compressor: ContextCompressor | None = None,
        force_policy: ForcePolicy | None = None,
        *,
        instruction: str = "",
    ) -> None:
        names = tuple(backend.action_layout.names)
        if names[:7] != _POSE_NAMES or backend.action_layout.rotation != "quat_wxyz":
            raise ConfigError(
                f"PolicyStack: backend {backend.name!r} has action layout {names} "
                f"({backend.action_layout.rotation}); the runtime needs TCP poses "
                "(x, y, z, qw, qx, qy, qz[, gripper])"
            )
        self.backend = backend.eval()
        self.compressor = None if compressor is None else compressor.eval()
        self.force_policy = None if force_policy is None else force_policy.eval()
        self.instruction = instruction
        self._gripper_col = 7 if "gripper" in names else None

    @property
    def name(self) -> str:
        return self.backend.name

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.backend.camera_names)

    @property
    def wants_wrist_image(self) -> bool:
        return self.force_policy is not None and self.force_policy.config.use_wrist_image

    def check_mode(self, mode: ControlMode, history_steps: int) -> None:
        """Raise ConfigError when the stack cannot run ``mode`` with ``history_steps``-long windows."""
        if mode in ("foundation_only", "regulator"):  # the RFM alone; a regulator, not π_F, may set (Σ, S, Ŵ)
            return
        fp = self.force_policy
        if fp is None:
            raise ConfigError(f"PolicyStack: mode {mode!r} needs a force policy π_F (got None)")
        cfg = fp.config
        if cfg.use_wrench_proprio and cfg.history_steps != history_steps:
            raise ConfigError(
                f"RuntimeConfig.history_steps={history_steps} != π_F history_steps={cfg.history_steps}"
            )
        if cfg.context == "z":
            if self.compressor is None:
                raise ConfigError(f"PolicyStack: π_F variant {cfg.variant!r} reads z; give the compressor ψ")
            if self.compressor.cfg.latent_dim != cfg.z_dim:
                raise ConfigError(
                    f"PolicyStack: ψ latent_dim={self.compressor.cfg.latent_dim} != π_F z_dim={cfg.z_dim}"
                )
            if self.compressor.cfg.token_dim != self.backend.token_dim:
                raise ConfigError(
                    f"PolicyStack: ψ token_dim={self.compressor.cfg.token_dim} != RFM token_dim="
                    f"{self.backend.token_dim}"
                )
        if mode == "regen" and not cfg.has_regen:
            raise ConfigError(f"PolicyStack: mode 'regen' needs a '+regen' π_F variant, got {cfg.variant!r}")

    # ------------------------------------------------------------------ 2 Hz
    def make_batch(self, state: RobotState, images: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """The RFM's lerobot-style batch (B = 1) from a complete state and the camera images."""
        proprio = state.proprio
        if proprio is None or state.wrench_tcp is None:
            raise ValueError("PolicyStack.make_batch: the RFM observation needs a complete robot state")
        missing = [cam for cam in self.cameras if cam not in images]
        if missing:
            raise ValueError(
                f"PolicyStack.make_batch: RFM {self.name!r} needs cameras {missing}, got {sorted(images)}"
            )
        batch: dict[str, Any] = {
            f"observation.images.{cam}": _image_tensor(images[cam], cam) for cam in self.cameras
        }
        batch["observation.state"] = torch.as_tensor(proprio, dtype=torch.float32).unsqueeze(0)
        batch["observation.wrench"] = torch.as_tensor(state.wrench_tcp, dtype=torch.float32).unsqueeze(0)
        batch["task"] = [self.instruction]
        return batch

    def infer_context(self, batch: Mapping[str, Any], *, need_context: bool = True) -> ContextResult:
        """RFM → chunk (+ ψ and π_F's context branch when ``need_context``), with wall times."""
        t0 = time.perf_counter()
        out: RFMOutput = self.backend.infer(batch)
        t1 = time.perf_counter()
        chunk = out.actions[0].detach().double().cpu().numpy()
        width = 8 if self._gripper_col is not None else 7
        chunk = np.ascontiguousarray(chunk[:, :width])
        if not np.all(np.isfinite(chunk)):
            raise ValueError(f"RFM {self.name!r} returned a chunk with NaN/Inf")
        z = features = None
        if need_context and self.force_policy is not None:
            with torch.inference_mode():
                if self.compressor is not None:
                    z = self.compressor(out.tokens[:1], out.token_mask[:1])
                latent = out.action_latent[:1] if out.has_action_latent else None
                inputs = ForcePolicyInputs(
                    z=z, context_tokens=out.tokens[:1], context_mask=out.token_mask[:1], action_latent=latent
                )
                features = self.force_policy.encode_context(inputs)
        t2 = time.perf_counter()
        return ContextResult(
            chunk=chunk,
            chunk_period_s=float(out.action_period_s),
            z=z,
            features=features,
            rfm_ms=(t1 - t0) * 1e3,
            psi_ms=(t2 - t1) * 1e3,
            chunk_start_s=out.action_start_s,
        )

    # ------------------------------------------------------------------ 50 Hz
    def predict(
        self,
        context: ContextResult,
        wrench_hist: np.ndarray,
        proprio_hist: np.ndarray,
        wrist_image: np.ndarray | None = None,
    ) -> ForceResult:
        """π_F on ``wrench_hist (H, 6)`` (TCP frame, robot-on-environment) and ``proprio_hist (H, 8)``."""
        fp = self.force_policy
        if fp is None:
            raise ConfigError("PolicyStack.predict: no force policy π_F in this stack")
        t0 = time.perf_counter()
        image = None
        if fp.config.use_wrist_image:
            if wrist_image is None:
                raise ValueError("PolicyStack.predict: π_F reads the wrist camera; got no image")
            image = torch.nn.functional.interpolate(
                _image_tensor(wrist_image, "wrist"),
                size=fp.config.image_size,
                mode="bilinear",
                antialias=True,
            )
        inputs = ForcePolicyInputs(
            wrench_hist=torch.from_numpy(np.asarray(wrench_hist, dtype=np.float32)).unsqueeze(0),
            proprio_hist=torch.from_numpy(np.asarray(proprio_hist, dtype=np.float32)).unsqueeze(0),
            z=context.z,
            context_features=context.features,
            wrist_image=image,
        )
        out = fp.predict(inputs)
        command = PolicyCommand.from_force_policy_output(out)
        regen = out.regen_actions[0].double().numpy() if out.has_regen else None
        return ForceResult(command=command, regen=regen, pi_ms=(time.perf_counter() - t0) * 1e3)


__all__ = ["ContextResult", "ForceResult", "PolicyStack"]
