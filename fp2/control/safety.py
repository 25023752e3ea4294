"""The safety layer between π_F (50 Hz) and the hybrid control law: nothing unsafe or malformed gets through.

:meth:`SafetyLayer.filter` turns π_F's ``(Σ, S, Ŵ)`` and the latest measurements into a
:class:`SafeCommand`, in this order:

1. measurements (wrench, TCP pose, clock) must be finite and well-shaped — otherwise the last safe
   command is held as pure impedance (S = 0, Ŵ = 0, reference frozen, stiffness reduced);
2. π_F's output must be finite and well-shaped, S probabilities in [0, 1] — otherwise S = 0, Ŵ = 0;
   a non-orthonormal Σ is projected onto SO(3), an unusable one (reflection, far off) replaced by the
   last good Σ;
3. stale context (no new z / chunk within ``stale_timeout_s``, see :meth:`notify_context`): hold the
   last reference compliantly (S = 0, stiffness reduced, reference frozen);
4. S is debounced per axis (on above ``mask_on_threshold`` for ``mask_on_steps`` consecutive steps, off
   below ``mask_off_threshold`` for ``mask_off_steps``) so that a probability hovering near 0.5 cannot
   make an axis chatter;
5. Ŵ is clamped per axis and by force / torque norm;
6. contact gate: before contact (measured force norm below ``contact_force_n``; contact ends after
   ``contact_release_steps`` below ``contact_release_force_n``) a force axis that pushes (|Ŵ_i| ≥
   ``contact_force_n``) is a *guarded search* (the other force axes and every torque axis hold position
   until contact): Ŵ's norm is capped at ``search_force_n`` (the law caps the search speed), and once
   the TCP has gone ``search_travel_m`` along the searching axes past the motion reference (or, when the
   caller gives no reference, since the search began) they go back to position mode until contact.
   With the reference given, the axes stay in position mode while it still moves or leads the TCP
   towards the contact: the search only continues the motion where the reference stops short.
   This is how a surface lower than the cameras placed it is found (the reference stops short, a force
   axis goes on); ``search_travel_m = 0`` keeps every force axis in position mode until contact;
7. measured-wrench watchdog: above the soft limit the commanded force (torque) is scaled down linearly,
   reaching 0 at the hard limit; above the hard limit those axes switch to position mode and the arm
   retreats along −Σz (Σz points into the contact) by ``retreat_distance_m`` — or holds its reference
   (``watchdog_action="hold"``) — until the measurement stays below the soft limit.

Each intervention appends a :class:`SafetyEvent` (``kind`` in :data:`EVENT_KINDS`) to the step's list
and to the episode log :attr:`SafetyLayer.events`; transitions are also logged with :mod:`logging`.
``filter`` never raises: an unexpected error inside it yields an ``"internal_error"`` event and the
degraded hold command.

Frames and signs follow :mod:`fp2.control.law`: Σ is relative to the TCP frame, Ŵ is a robot-on-
environment wrench in Σ, the measured wrench is robot-on-environment in the base frame.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from fp2.control.frames import quat_to_mat
from fp2.control.quat import project_to_so3

logger = logging.getLogger(__name__)

Vec6 = tuple[float, float, float, float, float, float]

EVENT_KINDS: tuple[str, ...] = (
    "bad_sensor",
    "bad_policy_output",
    "frame_reorthonormalized",
    "frame_fallback",
    "stale_context",
    "context_restored",
    "mask_debounced",
    "mask_switched",
    "wrench_clamped",
    "contact_gate",
    "force_watchdog",
    "internal_error",
)


@dataclass(frozen=True)
class SafetyConfig:
    """Limits, thresholds and timeouts of :class:`SafetyLayer`; per-axis tuples are in Σ (forces, torques)."""

    max_wrench: Vec6 = (50.0, 50.0, 50.0, 5.0, 5.0, 5.0)  # |Ŵ_i| bound, N and N m
    max_force_norm_n: float = 60.0
    max_torque_norm_nm: float = 6.0
    # |Ŵ| may grow by at most this per second (it may drop at once): a commanded force step — π_F switching
    # on, an overdrive — becomes a ramp the force loop follows without overshooting the clamp.
    max_force_rate_nps: float = 150.0
    max_torque_rate_nmps: float = 15.0
    mask_on_threshold: float = 0.6
    mask_off_threshold: float = 0.4
    mask_on_steps: int = 3  # consecutive 50 Hz steps above the on-threshold before an axis turns force
    mask_off_steps: int = 5
    require_contact: bool = True
    # Before contact a pushing force axis only searches (module docstring, step 6): this far (m, along
    # the searching axes, past the reference) and with at most this much force (N).
    search_travel_m: float = 0.015
    # With the reference given, the approach stays in position mode while the reference leads the TCP
    # along the force axes; the search starts within search_start_lag_m of it (and gives the axis back to
    # the reference if it leads by more than search_stop_lag_m again).
    search_start_lag_m: float = 0.001
    search_stop_lag_m: float = 0.005
    # ... and only while the reference has stopped along them (slower than this; it ends above twice this):
    # a search never overtakes a reference on its way (an insertion's descent, whose x/y still aligns).
    search_reference_speed_mps: float = 0.002
    search_force_n: float = 3.0
    contact_force_n: float = 2.0
    contact_release_force_n: float = 1.0
    contact_release_steps: int = 10
    watchdog_soft_force_n: float = 60.0
    watchdog_hard_force_n: float = 80.0
    watchdog_soft_torque_nm: float = 6.0
    watchdog_hard_torque_nm: float = 9.0
    watchdog_action: Literal["retreat", "hold"] = "retreat"
    watchdog_release_steps: int = 25
    retreat_distance_m: float = 0.01
    retreat_ramp_steps: int = 10  # the retreat offset grows (and later shrinks) over this many steps
    stale_timeout_s: float = 1.5  # three RFM periods at 2 Hz
    stale_stiffness_scale: float = 0.5
    degraded_stiffness_scale: float = 0.5  # while sensors or the policy output are bad
    frame_orthonormal_tol: float = 1e-6  # max |ΣᵀΣ − I| accepted as is
    frame_fallback_tol: float = 0.2  # beyond this Σ is rejected rather than re-orthonormalised
    max_log_events: int = 10_000  # the episode log keeps the first ones; counts are always complete

    def __post_init__(self) -> None:
        if len(self.max_wrench) != 6 or any(not (math.isfinite(x) and x >= 0) for x in self.max_wrench):
            raise ValueError(f"SafetyConfig.max_wrench={self.max_wrench}: expected 6 finite numbers >= 0")
        if not 0 <= self.mask_off_threshold <= self.mask_on_threshold <= 1:
            raise ValueError(
                f"SafetyConfig: expected 0 <= mask_off_threshold ({self.mask_off_threshold}) <= "
                f"mask_on_threshold ({self.mask_on_threshold}) <= 1"
            )
        if (
            min(
                self.mask_on_steps,
                self.mask_off_steps,
                self.contact_release_steps,
                self.watchdog_release_steps,
            )
            < 1
        ):
            raise ValueError("SafetyConfig: step counts must be >= 1")
        if not (self.search_travel_m >= 0 and self.search_force_n >= 0):
            raise ValueError("SafetyConfig: expected search_travel_m >= 0 and search_force_n >= 0")
        if not self.search_reference_speed_mps >= 0:
            raise ValueError("SafetyConfig.search_reference_speed_mps: expected >= 0")
        if not 0 <= self.search_start_lag_m <= self.search_stop_lag_m:
            raise ValueError("SafetyConfig: expected 0 <= search_start_lag_m <= search_stop_lag_m")
        if not 0 <= self.contact_release_force_n <= self.contact_force_n:
            raise ValueError("SafetyConfig: expected 0 <= contact_release_force_n <= contact_force_n")
        if not (0 < self.watchdog_soft_force_n < self.watchdog_hard_force_n):
            raise ValueError("SafetyConfig: expected 0 < watchdog_soft_force_n < watchdog_hard_force_n")
        if not (0 < self.watchdog_soft_torque_nm < self.watchdog_hard_torque_nm):
            raise ValueError("SafetyConfig: expected 0 < watchdog_soft_torque_nm < watchdog_hard_torque_nm")
        if self.watchdog_action not in ("retreat", "hold"):
            raise ValueError(f"SafetyConfig.watchdog_action={self.watchdog_action!r}: expected retreat|hold")
        if not (self.stale_timeout_s > 0 and self.retreat_distance_m >= 0 and self.retreat_ramp_steps >= 1):
            raise ValueError(
                "SafetyConfig: stale_timeout_s > 0, retreat_distance_m >= 0, retreat_ramp_steps >= 1"
            )
        for name in ("stale_stiffness_scale", "degraded_stiffness_scale"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"SafetyConfig.{name}={getattr(self, name)}: expected (0, 1]")
        if not (self.max_force_rate_nps > 0 and self.max_torque_rate_nmps > 0):
            raise ValueError("SafetyConfig: expected max_force_rate_nps > 0 and max_torque_rate_nmps > 0")
        if not 0 < self.frame_orthonormal_tol < self.frame_fallback_tol:
            raise ValueError("SafetyConfig: expected 0 < frame_orthonormal_tol < frame_fallback_tol")


@dataclass(frozen=True)
class SafetyEvent:
    """One intervention: ``kind`` (see :data:`EVENT_KINDS`), the 50 Hz ``step`` it happened at, a detail."""

    kind: str
    step: int
    detail: str
    time_s: float = float("nan")


@dataclass(frozen=True)
class PolicyCommand:
    """π_F's output for one robot: sigma_rel (3, 3) Σ in the TCP frame, selection (6,) probabilities or bits,
    wrench_des (6,) desired robot-on-environment wrench in Σ (N, N m). Values are checked by the layer."""

    sigma_rel: Any
    selection: Any
    wrench_des: Any

    @classmethod
    def from_force_policy_output(cls, output: Any, index: int = 0) -> PolicyCommand:
        """Row ``index`` of a :class:`fp2.force_policy.model.ForcePolicyOutput`; S = sigmoid(logits)."""
        import torch

        with torch.no_grad():
            return cls(
                sigma_rel=output.frame[index].detach().double().cpu().numpy(),
                selection=torch.sigmoid(output.mask_logits[index]).detach().double().cpu().numpy(),
                wrench_des=output.desired_wrench()[index].detach().double().cpu().numpy(),
            )


@dataclass(frozen=True)
class SensorReading:
    """Measurements the layer reads; :class:`fp2.control.law.ArmState` has the same attribute names.

    wrench_base: (6,) robot-on-environment wrench about the TCP, base frame (N, N m). tcp_pos: (3,) m.
    tcp_quat: (4,) wxyz. ``None`` = missing sample.
    """

    wrench_base: Any
    tcp_pos: Any
    tcp_quat: Any


@dataclass(frozen=True)
class SafeCommand:
    """What the law may execute this step.

    Attributes:
        sigma_rel: (3, 3) Σ relative to the TCP (a proper rotation).
        selection: (6,) 1.0 = force axis, 0.0 = position axis.
        wrench_des: (6,) Ŵ in Σ (N, N m), within the limits; zero on position axes.
        stiffness_scale: multiply the law's position stiffness by this (1 = nominal).
        hold_reference: freeze the reference at its last value instead of advancing the trajectory.
        reference_offset_base_m: (3,) add to the reference position (the watchdog's retreat), base frame.
        mode: "nominal" | "watchdog" | "bad_policy" | "stale" | "bad_sensor" (also after an internal error).
    """

    sigma_rel: np.ndarray
    selection: np.ndarray
    wrench_des: np.ndarray
    stiffness_scale: float = 1.0
    hold_reference: bool = False
    reference_offset_base_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mode: str = "nominal"


def _finite(x: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """``x`` as a float array of ``shape`` when it is one and finite, else None (never raises)."""
    if x is None:
        return None
    try:
        a = np.asarray(x, dtype=np.float64).copy()  # asarray: torch tensors convert without a warning
    except (TypeError, ValueError, RuntimeError):
        return None
    if a.shape != shape or not np.all(np.isfinite(a)):
        return None
    return a


class SafetyLayer:
    """Stateful filter between π_F and the law; call :meth:`filter` once per 50 Hz step and
    :meth:`notify_context` whenever a new z / chunk arrives. :meth:`reset` starts a new episode.

    Example::

        safety = SafetyLayer(SafetyConfig())
        safety.notify_context(now_s)                       # after each RFM + ψ call
        cmd, events = safety.filter(PolicyCommand(sigma, s_prob, w_hat), arm_state, now_s)
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self.reset()

    def reset(self) -> None:
        """Forget all state and the episode log."""
        self.step = 0
        self.events: list[SafetyEvent] = []
        self.event_counts: Counter[str] = Counter()
        self._mask = np.zeros(6, dtype=bool)
        self._mask_count = np.zeros(6, dtype=np.int64)
        self._in_contact = False
        self._release_count = 0
        self._search_from: np.ndarray | None = None  # TCP position (3,) where the current search began
        self._previous_reference: tuple[np.ndarray, float] | None = None  # last step's, and its time
        self._search_spent = False  # this search has used its travel: position mode until contact
        self._searching = False  # the TCP has caught up with the reference: the force axes search on
        self._tripped = np.zeros(2, dtype=bool)  # force block, torque block
        self._trip_release = np.zeros(2, dtype=np.int64)
        self._retreat_dir = np.zeros(3)
        self._retreat_m = 0.0
        self._last_w: np.ndarray | None = None  # the last output Ŵ and its time, for the rate limit
        self._last_w_s = 0.0
        self._last_context_s: float | None = None
        self._stale = False
        self._last_sigma = np.eye(3)
        self._last_safe = SafeCommand(np.eye(3), np.zeros(6), np.zeros(6))
        self._active: set[str] = set()  # conditions warned about, so only transitions are logged
        self._raised: set[str] = set()

    def notify_context(self, now_s: float) -> None:
        """A new context token z / action chunk arrived at ``now_s`` (resets the stale-context timer)."""
        try:
            t = float(now_s)
        except (TypeError, ValueError):
            logger.warning("safety: notify_context(%r) ignored: not a time", now_s)
            return
        if math.isfinite(t):
            self._last_context_s = t

    def _emit(self, out: list[SafetyEvent], kind: str, detail: str, now_s: float) -> None:
        ev = SafetyEvent(kind, self.step, detail, now_s)
        out.append(ev)
        self.event_counts[kind] += 1
        if len(self.events) < self.config.max_log_events:
            self.events.append(ev)

    def _warn(self, condition: str, message: str) -> None:
        if condition not in self._active:
            logger.warning("safety: %s", message)
        self._raised.add(condition)

    def filter(
        self,
        policy_cmd: PolicyCommand | None,
        measured: Any,
        now_s: float,
        reference_pos: Any = None,
    ) -> tuple[SafeCommand, list[SafetyEvent]]:
        """``(safe_cmd, events)`` for this step; ``policy_cmd=None`` means π_F produced nothing.

        ``measured`` is any object with ``wrench_base``, ``tcp_pos``, ``tcp_quat`` (:class:`SensorReading`,
        :class:`fp2.control.law.ArmState`); ``now_s`` is the step's time (s, monotonic);
        ``reference_pos`` the (3,) base-frame position of the motion reference (m) the law tracks on the
        position axes, or None: a contact search's travel is then measured beyond it (how far the force
        axes took the TCP past where the reference is), else from where the search began.
        """
        self.step += 1
        events: list[SafetyEvent] = []
        self._raised = set()
        try:
            reference = _finite(reference_pos, (3,))
            cmd = self._filter(policy_cmd, measured, now_s, events, reference)
            if reference is not None:
                self._previous_reference = (reference, float(now_s))
        except Exception as e:  # the control loop must keep running; the event makes the bug visible
            logger.exception("safety: internal error; holding the last safe command as impedance")
            self._emit(events, "internal_error", f"{type(e).__name__}: {e}", now_s)
            cmd = self._hold_degraded()
            self._raised.add("internal_error")
        for condition in sorted(self._active - self._raised):
            logger.info("safety: %s cleared", condition)
        self._active = self._raised
        self._last_safe = cmd
        return cmd, events

    def _hold_degraded(self) -> SafeCommand:
        self._mask[:] = False
        self._mask_count[:] = 0
        self._in_contact = False
        last = self._last_safe
        return SafeCommand(
            sigma_rel=last.sigma_rel.copy(),
            selection=np.zeros(6),
            wrench_des=np.zeros(6),
            stiffness_scale=self.config.degraded_stiffness_scale,
            hold_reference=True,
            reference_offset_base_m=last.reference_offset_base_m.copy(),
            mode="bad_sensor",
        )

    def _filter(
        self,
        policy_cmd: PolicyCommand | None,
        measured: Any,
        now_s: float,
        events: list,
        reference: np.ndarray | None,
    ) -> SafeCommand:
        c = self.config
        wrench = _finite(getattr(measured, "wrench_base", None), (6,))
        pos = _finite(getattr(measured, "tcp_pos", None), (3,))
        quat = _finite(getattr(measured, "tcp_quat", None), (4,))
        if quat is not None and not np.linalg.norm(quat) > 1e-6:
            quat = None
        try:
            now_s = float(now_s)
        except (TypeError, ValueError):
            now_s = float("nan")
        clock_ok = math.isfinite(now_s)
        if wrench is None or pos is None or quat is None or not clock_ok:
            bad = [n for n, v in (("wrench", wrench), ("pose", pos), ("quat", quat)) if v is None]
            detail = f"missing/NaN {'+'.join(bad) or 'clock'}; holding last command as impedance"
            self._emit(events, "bad_sensor", detail, now_s if clock_ok else float("nan"))
            self._warn("bad_sensor", detail)
            return self._hold_degraded()

        # --- π_F output -------------------------------------------------------------------------------
        mode = "nominal"
        sigma_raw = _finite(getattr(policy_cmd, "sigma_rel", None), (3, 3))
        prob = _finite(getattr(policy_cmd, "selection", None), (6,))
        w_hat = _finite(getattr(policy_cmd, "wrench_des", None), (6,))
        if prob is not None and (prob.min() < -1e-6 or prob.max() > 1 + 1e-6):
            prob = None  # logits or garbage, not probabilities
        if sigma_raw is None or prob is None or w_hat is None:
            bad = [
                n
                for n, v in (("sigma_rel", sigma_raw), ("selection", prob), ("wrench_des", w_hat))
                if v is None
            ]
            detail = f"unusable {'+'.join(bad)} (None, NaN/Inf, wrong shape or S outside [0, 1]); S = 0"
            self._emit(events, "bad_policy_output", detail, now_s)
            self._warn("bad_policy_output", detail)
            self._mask[:] = False  # degrade now, not after the debounce delay
            self._mask_count[:] = 0
            prob, w_hat, mode = np.zeros(6), np.zeros(6), "bad_policy"
            sigma = self._last_sigma
        else:
            sigma = self._check_frame(sigma_raw, events, now_s)
        self._last_sigma = sigma

        # --- stale context ----------------------------------------------------------------------------
        if self._last_context_s is None:
            self._last_context_s = float(now_s)  # the timeout counts from the first step
        age = now_s - self._last_context_s
        if age > c.stale_timeout_s:
            self._warn("stale_context", f"no new context for {age:.2f} s; holding compliantly")
            self._stale = True
            self._emit(events, "stale_context", f"no z/chunk for {age:.3f} s > {c.stale_timeout_s} s", now_s)
            prob, w_hat, mode = np.zeros(6), np.zeros(6), "stale"
            self._mask[:] = False
            self._mask_count[:] = 0
        elif self._stale:
            self._stale = False
            self._emit(events, "context_restored", f"context age {age:.3f} s", now_s)

        sel = self._debounce(prob, events, now_s)
        w = self._clamp(w_hat, events, now_s)
        sel, w = self._contact_gate(
            sel, w, float(np.linalg.norm(wrench[:3])), pos, quat, sigma, reference, events, now_s
        )
        w = self._rate_limit(np.where(sel > 0.5, w, 0.0), now_s)
        sel, w, offset, hold = self._watchdog(sel, w, wrench, quat, sigma, events, now_s)
        self._last_w, self._last_w_s = w.copy(), now_s
        if hold or self._tripped.any():
            mode = "watchdog" if mode == "nominal" else mode
        stiff = c.stale_stiffness_scale if mode == "stale" else 1.0
        if mode == "bad_policy":
            stiff = c.degraded_stiffness_scale
        # Without a usable π_F output (or context) the reference is held where it is: on axes that were
        # force-controlled it sits at the measured position, so impedance relaxes the contact instead of
        # returning the reference to a trajectory that may lie inside the surface.
        hold = hold or mode in ("stale", "bad_policy")
        return SafeCommand(sigma.copy(), sel, w, stiff, hold, offset, mode)

    def _check_frame(self, m: np.ndarray, events: list, now_s: float) -> np.ndarray:
        c = self.config
        err = float(np.abs(m.T @ m - np.eye(3)).max())
        if err <= c.frame_orthonormal_tol and np.linalg.det(m) > 0:
            return m
        if err <= c.frame_fallback_tol and np.linalg.det(m) > 0:
            self._emit(events, "frame_reorthonormalized", f"|ΣᵀΣ − I| = {err:.2e}", now_s)
            return project_to_so3(m)
        self._emit(
            events, "frame_fallback", f"Σ rejected (|ΣᵀΣ − I| = {err:.2e}, det {np.linalg.det(m):.2f})", now_s
        )
        self._warn("frame_fallback", "Σ is not a rotation; keeping the last good Σ")
        return self._last_sigma

    def _debounce(self, prob: np.ndarray, events: list, now_s: float) -> np.ndarray:
        c = self.config
        toward = np.where(self._mask, prob < c.mask_off_threshold, prob > c.mask_on_threshold)
        self._mask_count = np.where(toward, self._mask_count + 1, 0)
        need = np.where(self._mask, c.mask_off_steps, c.mask_on_steps)
        switch = self._mask_count >= need
        if switch.any():
            self._mask = self._mask ^ switch
            self._mask_count[switch] = 0
            self._emit(
                events,
                "mask_switched",
                f"axes {np.flatnonzero(switch).tolist()} → {self._mask.astype(int)}",
                now_s,
            )
        raw = prob > 0.5
        if (raw != self._mask).any():
            held = np.flatnonzero(raw != self._mask).tolist()
            self._emit(
                events,
                "mask_debounced",
                f"axes {held} held at {self._mask.astype(int)[held].tolist()}",
                now_s,
            )
        return self._mask.astype(np.float64)

    def _clamp(self, w_hat: np.ndarray, events: list, now_s: float) -> np.ndarray:
        c = self.config
        lim = np.asarray(c.max_wrench)
        w = np.clip(w_hat, -lim, lim)
        fn, tn = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
        if fn > c.max_force_norm_n:
            w[:3] *= c.max_force_norm_n / fn
        if tn > c.max_torque_norm_nm:
            w[3:] *= c.max_torque_norm_nm / tn
        if not np.allclose(w, w_hat, rtol=0.0, atol=1e-12):
            self._emit(
                events,
                "wrench_clamped",
                f"Ŵ {np.round(w_hat, 3).tolist()} → {np.round(w, 3).tolist()}",
                now_s,
            )
        return w

    def _rate_limit(self, w: np.ndarray, now_s: float) -> np.ndarray:
        """Ŵ (6,) with the growth of its force and torque norms limited since the last step's output."""
        c = self.config
        prev = self._last_w
        if prev is None:
            prev, dt = np.zeros(6), 0.0
        else:
            dt = min(max(now_s - self._last_w_s, 0.0), 0.1)
        out = w.copy()
        for sl, rate in ((slice(0, 3), c.max_force_rate_nps), (slice(3, 6), c.max_torque_rate_nmps)):
            n, allowed = float(np.linalg.norm(w[sl])), float(np.linalg.norm(prev[sl])) + rate * dt
            if n > allowed:
                out[sl] *= allowed / n
        return out

    def _contact_gate(
        self,
        sel: np.ndarray,
        w: np.ndarray,
        force_n: float,
        pos: np.ndarray,
        quat: np.ndarray,
        sigma: np.ndarray,
        reference: np.ndarray | None,
        events: list,
        now_s: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(S, Ŵ) after the contact gate: unchanged in contact, a bounded search before it (step 6);
        ``reference`` is this step's reference position (3,) or None."""
        c = self.config
        if force_n > c.contact_force_n:
            self._in_contact = True
            self._release_count = 0
        elif self._in_contact and force_n < c.contact_release_force_n:
            self._release_count += 1
            if self._release_count >= c.contact_release_steps:
                self._in_contact = False
                self._release_count = 0
        else:
            self._release_count = 0
        if not c.require_contact or self._in_contact or not sel.any():
            self._search_from, self._search_spent, self._searching = None, False, False
            return sel, w
        # Only a force axis that pushes (|Ŵ_i| ≥ the contact threshold) searches: the others — an x/y
        # axis meant to comply once in contact, every torque axis — hold position until contact rather
        # than float free in the air.
        search = np.zeros(6)
        search[:3] = sel[:3] * (np.abs(w[:3]) >= c.contact_force_n)
        axes = np.flatnonzero(search)
        held = np.flatnonzero(sel).tolist()
        if not axes.size:
            self._emit(events, "contact_gate", f"force axes {held} kept in position: no contact", now_s)
            return np.zeros(6), np.zeros(6)
        if self._search_from is None:
            self._search_from = pos.copy()
        # Travel along the searching axes (their directions in the base frame: R_tcp Σ): beyond the
        # reference in the direction each axis pushes, or (no reference given) from the start.
        along = (quat_to_mat(quat) @ sigma)[:, axes].T
        if reference is not None:
            ahead = along @ (pos - reference) * np.where(w[axes] < 0, -1.0, 1.0)
            travel_m = float(np.linalg.norm(np.maximum(ahead, 0.0)))
            # While the reference still leads towards the contact, the approach stays in position mode
            # (a capped search would only be slower); the search takes over where the reference stops.
            lag_m = float(max(-ahead.min(), 0.0))
            ref_speed = float("inf")
            if self._previous_reference is not None and now_s > self._previous_reference[1]:
                moved = along @ (reference - self._previous_reference[0])
                ref_speed = float(np.abs(moved).max()) / (now_s - self._previous_reference[1])
            if self._searching and (
                lag_m > c.search_stop_lag_m or ref_speed > 2 * c.search_reference_speed_mps
            ):
                self._searching = False  # the reference moves on again: the approach is its own again
            elif (
                not self._searching
                and lag_m <= c.search_start_lag_m
                and ref_speed <= c.search_reference_speed_mps
            ):
                self._searching = True
            if not self._searching and not self._search_spent:
                detail = (
                    f"force axes {held} kept in position: no contact (|f| = {force_n:.2f} N), the reference "
                    f"leads by {lag_m * 1e3:.1f} mm at {ref_speed * 1e3:.1f} mm/s"
                )
                self._emit(events, "contact_gate", detail, now_s)
                return np.zeros(6), np.zeros(6)
        else:
            travel_m = float(np.linalg.norm(along @ (pos - self._search_from)))
        if self._search_spent or travel_m >= c.search_travel_m:
            self._search_spent = True
            detail = (
                f"force axes {held} kept in position: no contact (|f| = {force_n:.2f} N) "
                f"after {travel_m * 1e3:.1f} mm of search (limit {c.search_travel_m * 1e3:.1f} mm)"
            )
            self._emit(events, "contact_gate", detail, now_s)
            return np.zeros(6), np.zeros(6)
        capped = w * search
        norm = float(np.linalg.norm(capped[:3]))
        if norm > c.search_force_n:
            capped *= c.search_force_n / norm
        detail = f"searching on axes {axes.tolist()} (of {held}), Ŵ {np.round(capped, 2).tolist()}"
        self._emit(events, "contact_gate", detail, now_s)
        return search, capped

    def _watchdog(
        self,
        sel: np.ndarray,
        w: np.ndarray,
        wrench: np.ndarray,
        quat: np.ndarray,
        sigma: np.ndarray,
        events: list,
        now_s: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """Scale / trip on the measured wrench; returns (selection, Ŵ, reference offset (3,), hold)."""
        c = self.config
        sel, w = sel.copy(), w.copy()
        measured = (float(np.linalg.norm(wrench[:3])), float(np.linalg.norm(wrench[3:])))
        soft = (c.watchdog_soft_force_n, c.watchdog_soft_torque_nm)
        hard = (c.watchdog_hard_force_n, c.watchdog_hard_torque_nm)
        for b, (name, block) in enumerate((("force", slice(0, 3)), ("torque", slice(3, 6)))):
            m = measured[b]
            if m > hard[b] and not self._tripped[b]:
                self._tripped[b] = True
                self._trip_release[b] = 0
                if not self._tripped[1 - b]:
                    # −Σz in the base frame, fixed at the trip so the retreat is a straight line.
                    self._retreat_dir = -(quat_to_mat(quat) @ sigma[:, 2])
                self._emit(
                    events,
                    "force_watchdog",
                    f"{name} {m:.2f} > hard limit {hard[b]}: {c.watchdog_action}",
                    now_s,
                )
                self._warn(
                    f"{name}_watchdog",
                    f"measured {name} {m:.2f} above hard limit {hard[b]} ({c.watchdog_action})",
                )
            if self._tripped[b]:
                self._trip_release[b] = self._trip_release[b] + 1 if m < soft[b] else 0
                if self._trip_release[b] >= c.watchdog_release_steps:
                    self._tripped[b] = False
                    self._emit(events, "force_watchdog", f"{name} back below {soft[b]}: released", now_s)
            if self._tripped[b]:
                self._raised.add(f"{name}_watchdog")
                sel[block] = 0.0
                w[block] = 0.0
            elif m > soft[b] and np.any(w[block] != 0):
                k = (hard[b] - m) / (hard[b] - soft[b])
                w[block] *= max(k, 0.0)
                self._emit(
                    events,
                    "force_watchdog",
                    f"{name} {m:.2f} > soft limit {soft[b]}: Ŵ scaled ×{k:.2f}",
                    now_s,
                )
        step = c.retreat_distance_m / c.retreat_ramp_steps
        retreating = c.watchdog_action == "retreat" and self._tripped.any()
        self._retreat_m = (
            min(self._retreat_m + step, c.retreat_distance_m)
            if retreating
            else max(self._retreat_m - step, 0.0)
        )
        hold = c.watchdog_action == "hold" and bool(self._tripped.any())
        return sel, w, self._retreat_dir * self._retreat_m, hold
