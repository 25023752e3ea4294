"""``RuntimeConfig``: rates, modes, chunk handling and the latency model of the multi-rate runtime."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from fp2.config import ConfigError
from fp2.control.alignment import AlignmentConfig
from fp2.control.safety import SafetyConfig
from fp2.control.spline import SplineConfig

ControlMode = Literal["fp2", "foundation_only", "regen", "regulator"]
"""``fp2``: RFM chunk as reference + π_F's (Σ, S, Ŵ). ``foundation_only``: the RFM alone, pure impedance
(S = 0, Ŵ = 0; ψ and π_F are not run) — the "foundation policy alone" baseline. ``regen``: a Force-Policy-
like baseline: π_F's re-generation head a_F replaces the RFM reference (π_F must be a ``+regen`` variant).
``regulator``: sim diagnostics — the RFM's reference with (Σ, S, Ŵ) from the robot's ``regulator_command()``
(a sim task's feedback-only regulator, :mod:`fp2_plugins.mujoco.regulated_robot`) in place of π_F, through the
same safety layer: the runtime bound of that RFM."""

Clock = Literal["sim", "realtime"]
"""``sim``: deterministic sim time, simulated RFM latency. ``realtime``: wall clock, RFM in a thread."""

ChunkAlignment = Literal["dtw", "latency_drop"]
"""``dtw``: :func:`fp2.control.alignment.align_chunk` (waypoint dropout by open-end DTW + the inference
latency). ``latency_drop``: drop ``ceil(latency / chunk period)`` waypoints (the Force Policy's fast path)."""

BACKEND_LATENCY_S: dict[str, float] = {"toy": 0.1, "oracle": 0.1}
"""Simulated RFM + ψ latency per backend name (sim-time mode) when ``rfm_latency_s`` is None. Set
``rfm_latency_s`` to the latency measured on the deployment machine (``fp2 bench``) for other backends."""
DEFAULT_RFM_LATENCY_S = 0.2

RUNTIME_SPLINE = SplineConfig(fit_tolerance_mm=1.0, fit_tolerance_deg=0.5, blend_window_s=0.5)
"""The runtime's re-timing: a smoothing fit within 1 mm / 0.5° RMS of the waypoints and a 0.5 s blend
of each new chunk into the committed reference (``SplineConfig()`` alone interpolates and switches at
once, the pre-issue-12 behaviour)."""


def _ratio(fast: float, slow: float, what: str) -> int:
    r = fast / slow
    n = round(r)
    if n < 1 or abs(r - n) > 1e-9:
        raise ConfigError(f"RuntimeConfig: {what} = {r:g} must be a positive integer")
    return n


@dataclass(frozen=True)
class RuntimeConfig:
    """Every knob of :func:`fp2.runtime.run_episode`.

    Rates (Hz): the RFM + ψ run every ``policy_hz / rfm_hz`` policy steps (z and the chunk are cached
    in between); π_F, the safety layer and the robot command run at ``policy_hz``; the robot's law runs
    ``control_hz / policy_hz`` ticks per command (checked against the robot).

    Attributes:
        history_steps: H of π_F's wrench / proprio windows (must equal the policy's ``history_steps``).
        alignment_history_steps: measured 50 Hz poses kept for chunk alignment (1 s).
        chunk_alignment, alignment, spline: how a new chunk is aligned, blended and re-timed
            (``spline.rate_hz`` is forced to ``policy_hz``; default :data:`RUNTIME_SPLINE`).
        release_speed_mps: speed at which the reference on an axis leaving force mode returns to the
            RFM trajectory (see :class:`fp2.runtime.reference.ForceAxisRelease`).
        stiffness_recovery_per_s: the safety layer's stiffness scale drops at once but rises back at
            most this much per second, so leaving a degraded mode does not double a pressing force at once.
        rfm_latency_s: sim-time latency of one RFM + ψ call (None: :data:`BACKEND_LATENCY_S`); in
            real-time mode the latency is measured instead.
        safety: the safety layer between π_F and the robot (S probabilities go to it as is; it debounces).
        spin_s: real-time scheduler: sleep until ``deadline − spin_s``, then spin to the deadline.
        gil_switch_interval_s: real-time mode sets :func:`sys.setswitchinterval` to this while it runs,
            so the worker thread cannot hold the GIL across a deadline for the default 5 ms (None: keep).
        torch_threads: real-time mode limits torch's intra-op threads to this while it runs (None: keep).
        prefetch_images: real-time mode reads the RFM's cameras one per period over the periods before an
            RFM step, each after that period's command (see :mod:`fp2.runtime.realtime_loop`); sim-time
            mode always reads them at the observation.
        realtime_priority: real-time mode runs the 50 Hz loop thread under ``SCHED_FIFO`` at this
            priority (1–99, Linux; needs CAP_SYS_NICE, else a warning and normal scheduling); the RFM worker
            keeps normal priority. None: normal scheduling.
        prime_first_call: run the first RFM + ψ call before the clock starts (the robot holds its start
            pose meanwhile, as a deployment waits for the first chunk), so π_F has a context from step 0
            and every stage runs exactly at its rate; False starts with no chunk and no context (the
            robot holds and π_F is skipped until the first call's latency has passed).
        stop_when_done: end the episode when the robot reports ``done`` (sim task terminated/truncated).
    """

    mode: ControlMode = "fp2"
    clock: Clock = "sim"
    rfm_hz: float = 2.0
    policy_hz: float = 50.0
    control_hz: float = 1000.0
    history_steps: int = 25
    alignment_history_steps: int = 50
    chunk_alignment: ChunkAlignment = "dtw"
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    spline: SplineConfig = RUNTIME_SPLINE
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    release_speed_mps: float = 0.02
    stiffness_recovery_per_s: float = 2.0
    rfm_latency_s: float | None = None
    spin_s: float = 0.0005
    gil_switch_interval_s: float | None = 0.0005
    torch_threads: int | None = None
    realtime_priority: int | None = None
    prefetch_images: bool = True
    prime_first_call: bool = True
    stop_when_done: bool = True

    def __post_init__(self) -> None:
        if self.mode not in ("fp2", "foundation_only", "regen", "regulator"):
            raise ConfigError(
                f"RuntimeConfig.mode={self.mode!r}: expected fp2 | foundation_only | regen | regulator"
            )
        if self.clock not in ("sim", "realtime"):
            raise ConfigError(f"RuntimeConfig.clock={self.clock!r}: expected sim | realtime")
        if self.chunk_alignment not in ("dtw", "latency_drop"):
            raise ConfigError(
                f"RuntimeConfig.chunk_alignment={self.chunk_alignment!r}: expected dtw | latency_drop"
            )
        for name in ("rfm_hz", "policy_hz", "control_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"RuntimeConfig.{name}={v}: expected a rate > 0 Hz")
        _ratio(self.policy_hz, self.rfm_hz, "policy_hz / rfm_hz")
        _ratio(self.control_hz, self.policy_hz, "control_hz / policy_hz")
        if self.history_steps < 1 or self.alignment_history_steps < 2:
            raise ConfigError("RuntimeConfig: history_steps >= 1 and alignment_history_steps >= 2 expected")
        if self.rfm_latency_s is not None and not (
            math.isfinite(self.rfm_latency_s) and self.rfm_latency_s >= 0
        ):
            raise ConfigError(f"RuntimeConfig.rfm_latency_s={self.rfm_latency_s}: expected >= 0 s or None")
        if not (math.isfinite(self.release_speed_mps) and self.release_speed_mps > 0):
            raise ConfigError(f"RuntimeConfig.release_speed_mps={self.release_speed_mps}: expected > 0 m/s")
        if not self.stiffness_recovery_per_s > 0:
            raise ConfigError("RuntimeConfig.stiffness_recovery_per_s: expected > 0 per s")
        if not 0 <= self.spin_s < 1.0 / self.policy_hz:
            raise ConfigError(f"RuntimeConfig.spin_s={self.spin_s}: expected in [0, policy period)")
        if self.gil_switch_interval_s is not None and not self.gil_switch_interval_s > 0:
            raise ConfigError("RuntimeConfig.gil_switch_interval_s: expected > 0 s or None")
        if self.realtime_priority is not None and not 1 <= self.realtime_priority <= 99:
            raise ConfigError("RuntimeConfig.realtime_priority: expected 1..99 or None")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ConfigError("RuntimeConfig.torch_threads: expected >= 1 or None")

    @property
    def policy_period_s(self) -> float:
        return 1.0 / self.policy_hz

    @property
    def steps_per_rfm(self) -> int:
        """Policy steps between RFM calls (25 at 2 Hz / 50 Hz)."""
        return _ratio(self.policy_hz, self.rfm_hz, "policy_hz / rfm_hz")

    @property
    def ticks_per_step(self) -> int:
        """Law ticks per policy step (20 at 1 kHz / 50 Hz)."""
        return _ratio(self.control_hz, self.policy_hz, "control_hz / policy_hz")

    def latency_for(self, backend_name: str) -> float:
        """The sim-time RFM latency (s) for a backend: ``rfm_latency_s`` or its table entry."""
        if self.rfm_latency_s is not None:
            return float(self.rfm_latency_s)
        return BACKEND_LATENCY_S.get(backend_name, DEFAULT_RFM_LATENCY_S)
