"""``RuntimeCore``: one 50 Hz step of the multi-rate runtime, shared by the sim-time and real-time loops.

Per step k (time t_k on the robot's clock) the core

1. reads the robot's sample (fault injection may corrupt it) and appends it to the 50 Hz histories
   (a missing or non-finite field repeats its last valid value there; the safety layer still sees the
   raw sample and degrades);
2. adopts the chunk + context of a finished RFM call (the loop decides when one is finished):
   alignment + re-timing by :class:`ReferenceGenerator`, ``SafetyLayer.notify_context``;
3. runs π_F on the cached context and fresh histories (not in ``foundation_only`` mode);
4. filters (Σ, S, Ŵ) through the :class:`SafetyLayer`, which never raises;
5. computes the reference due at t_{k+1} and sends ``(reference, Σ, S, Ŵ)`` to the robot;
6. logs the step.

No stage may crash the episode: RFM and π_F errors are caught, logged as runtime events and handled
(old chunk kept / S = 0 via the safety layer).
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from fp2.config import ConfigError
from fp2.control.quat import quat_normalize
from fp2.control.safety import PolicyCommand, SafeCommand, SafetyLayer, SensorReading
from fp2.robots.interface import Robot, RobotCommand, RobotState
from fp2.runtime.config import RuntimeConfig
from fp2.runtime.episode_log import EpisodeLogBuilder
from fp2.runtime.faults import FaultConfig, FaultInjector
from fp2.runtime.policy_stack import ContextResult, PolicyStack
from fp2.runtime.reference import ForceAxisRelease, ReferenceGenerator, apply_safe_command

_NAN3 = np.full((3, 3), np.nan)
_NAN6 = np.full(6, np.nan)
_NAN7 = np.full(7, np.nan)


@dataclass
class RFMRequest:
    """One RFM + ψ call: the observation (batch), the poses measured up to it, and its log record."""

    call: int
    obs_step: int
    obs_time_s: float
    batch: dict[str, Any]
    recent_poses: np.ndarray
    record: dict[str, Any]
    extra_latency_s: float = 0.0


class RuntimeCore:
    """State of one episode; the loops in :mod:`fp2.runtime.sim_loop` / :mod:`~fp2.runtime.realtime_loop`
    drive it."""

    def __init__(
        self, robot: Robot, stack: PolicyStack, config: RuntimeConfig, faults: FaultConfig | None = None
    ) -> None:
        stack.check_mode(config.mode, config.history_steps)
        if abs(float(robot.period_s) - config.policy_period_s) > 1e-9:
            raise ConfigError(
                f"robot period {robot.period_s} s != RuntimeConfig policy period {config.policy_period_s} s"
            )
        ticks = int(getattr(robot, "law_ticks_per_period", 0))
        if ticks and ticks != config.ticks_per_step:
            raise ConfigError(
                f"robot runs {ticks} law ticks per period; RuntimeConfig control_hz / policy_hz = "
                f"{config.ticks_per_step}"
            )
        self._privileged = bool(getattr(stack.backend, "privileged", False))
        if self._privileged and not callable(getattr(robot, "privileged_observation", None)):
            raise ConfigError(
                f"backend {stack.name!r} is privileged (sim diagnostics only) and needs a robot with "
                f"privileged_observation(); {type(robot).__name__} has none"
            )
        if config.mode == "regulator" and not callable(getattr(robot, "regulator_command", None)):
            raise ConfigError(
                f"mode 'regulator' needs a robot with regulator_command() (a sim task's feedback-only "
                f"regulator, fp2_plugins.mujoco.regulated_robot); {type(robot).__name__} has none"
            )
        self.robot = robot
        self.stack = stack
        self.config = config
        self.faults = FaultInjector(faults)
        self.safety = SafetyLayer(config.safety)
        self.reference = ReferenceGenerator(config)
        self.release = ForceAxisRelease(config.policy_period_s, config.release_speed_mps)
        self.log = EpisodeLogBuilder()
        self.uses_policy = config.mode != "foundation_only"
        self.context: ContextResult | None = None
        self.chunk_call = -1
        self.num_calls = 0
        self.policy_calls = 0
        self.steps = 0

    # ------------------------------------------------------------------ episode start
    def start(self, seed: int | None) -> RobotState:
        state = self.robot.reset(seed)
        if not state.is_complete():
            raise RuntimeError("RuntimeCore.start: the robot's first sample is incomplete; cannot start")
        self.safety.reset()
        h, k = self.config.history_steps, self.config.alignment_history_steps
        self._wrench_hist: deque[np.ndarray] = deque([state.wrench_tcp.copy()] * h, maxlen=h)
        self._proprio_hist: deque[np.ndarray] = deque([state.proprio.copy()] * h, maxlen=h)
        self._pose_hist: deque[np.ndarray] = deque([state.tcp_pose.copy()] * k, maxlen=k)
        self._last_good = state
        self.reference.reset(state.tcp_pose, state.gripper)
        self.release.reset()
        self._stiffness = 1.0
        self._last_reference_pos: np.ndarray | None = np.asarray(state.tcp_pose[:3], dtype=np.float64).copy()
        return state

    # ------------------------------------------------------------------ 1. measurements
    def observe(self, step: int) -> tuple[RobotState, str]:
        """The (possibly fault-injected) sample of ``step`` and what was wrong with it ('' if nothing)."""
        raw = self.robot.read_state()
        state, injected = self.faults.corrupt_state(step, raw)
        fault = injected or ("" if state.is_complete() else "incomplete")
        last = self._last_good
        pose = state.tcp_pose if _finite(state.tcp_pose) else last.tcp_pose
        wrench = state.wrench_tcp if _finite(state.wrench_tcp) else last.wrench_tcp
        gripper = state.gripper if np.isfinite(state.gripper) else last.gripper
        self._wrench_hist.append(np.asarray(wrench, dtype=np.float64).copy())
        self._proprio_hist.append(np.concatenate([pose, [gripper]]))
        self._pose_hist.append(np.asarray(pose, dtype=np.float64).copy())
        if state.is_complete():
            self._last_good = state
        return state, fault

    # ------------------------------------------------------------------ 2. RFM calls
    def make_request(
        self, step: int, state: RobotState, images: dict[str, Any] | None = None
    ) -> RFMRequest | None:
        """An RFM request on this step's observation, or None (sample incomplete: skipped, logged).

        ``images`` already read for this observation (real-time mode reads them over the preceding
        periods); the cameras missing from it are read now."""
        if not state.is_complete():
            self.log.event(step, state.time_s, "runtime", "rfm_skipped", "observation incomplete")
            return None
        images = dict(images or {})
        missing = [cam for cam in self.stack.cameras if cam not in images]
        try:
            if missing:
                images.update(self.robot.read_images(missing))
            batch = self.stack.make_batch(state, images)
            if self._privileged:
                batch.update(self.robot.privileged_observation(float(state.time_s)))  # type: ignore[attr-defined]
        except Exception as e:  # no observation this slot: the old chunk keeps running
            self.log.event(step, state.time_s, "runtime", "rfm_skipped", f"{type(e).__name__}: {e}")
            return None
        call = self.num_calls
        self.num_calls += 1
        record = self.log.new_call(call, step, float(state.time_s))
        return RFMRequest(
            call=call,
            obs_step=step,
            obs_time_s=float(state.time_s),
            batch=batch,
            recent_poses=np.stack(self._pose_hist),
            record=record,
            extra_latency_s=self.faults.rfm_extra_latency_s(call),
        )

    def run_request(self, request: RFMRequest) -> ContextResult:
        """The RFM + ψ computation of a request (raises on failure; the loops catch)."""
        self.faults.check_rfm(request.call)
        need = self.uses_policy and self.stack.force_policy is not None
        return self.stack.infer_context(request.batch, need_context=need)

    def finish_request(
        self,
        step: int,
        now_s: float,
        request: RFMRequest,
        result: ContextResult | BaseException,
        latency_s: float,
    ) -> dict[str, float]:
        """Adopt a finished call at ``step`` (or log its failure); returns stage timings for the step row."""
        rec = request.record
        if isinstance(result, BaseException):
            rec.update(status="failed", error=f"{type(result).__name__}: {result}")
            self.log.event(step, now_s, "runtime", "rfm_error", rec["error"])
            return {}
        rec.update(rfm_ms=result.rfm_ms, psi_ms=result.psi_ms, latency_s=latency_s, adopted_step=step)
        try:
            adoption = self.reference.adopt(
                result.chunk,
                result.chunk_period_s,
                request.recent_poses,
                latency_s,
                chunk_start_s=result.chunk_start_s,
            )
        except Exception as e:  # a malformed chunk must not end the episode: keep the old reference
            rec.update(status="failed", error=f"{type(e).__name__}: {e}")
            self.log.event(step, now_s, "runtime", "chunk_rejected", rec["error"])
            return {"rfm_ms": result.rfm_ms, "psi_ms": result.psi_ms}
        rec.update(
            status="adopted",
            align_ms=adoption.align_ms,
            spline_ms=adoption.spline_ms,
            start_index=adoption.start_index,
            matched_index=adoption.matched_index,
            exhausted=adoption.exhausted,
            align_cost=adoption.align_cost,
        )
        self.context = result
        self.chunk_call = request.call
        self.safety.notify_context(now_s)
        return {
            "rfm_ms": result.rfm_ms,
            "psi_ms": result.psi_ms,
            "reference_ms": adoption.align_ms + adoption.spline_ms,
        }

    # ------------------------------------------------------------------ 3.–6. the 50 Hz step
    def control_step(self, step: int, state: RobotState, fault: str, timing: dict[str, float]) -> None:
        """π_F → safety → reference → robot → log, for the sample of ``step``."""
        t_start = time.perf_counter()
        now_s = float(state.time_s) if np.isfinite(state.time_s) else step * self.config.policy_period_s
        policy_cmd, regen, status, pi_ms = self._policy(step, now_s)

        t0 = time.perf_counter()
        pose = state.tcp_pose
        measured = SensorReading(
            wrench_base=state.wrench_base,
            tcp_pos=None if pose is None else pose[:3],
            tcp_quat=None if pose is None else pose[3:],
        )
        # The reference the law tracked last step: a contact search's travel is measured past it.
        safe, events = self.safety.filter(policy_cmd, measured, now_s, reference_pos=self._last_reference_pos)
        safety_ms = (time.perf_counter() - t0) * 1e3
        for ev in events:
            self.log.event(step, now_s, "safety", ev.kind, ev.detail)

        t0 = time.perf_counter()
        ref = self.reference.next(hold=safe.hold_reference)
        traj_pose = ref.pose
        self._last_reference_pos = np.asarray(traj_pose[:3], dtype=np.float64).copy()
        if regen is not None and not safe.hold_reference:
            traj_pose = np.concatenate([regen[0, :3], quat_normalize(regen[0, 3:7])])
            self.reference.override(traj_pose)
        measured_pose = pose if _finite(pose) else self._last_good.tcp_pose
        rise = self.config.stiffness_recovery_per_s * self.config.policy_period_s
        self._stiffness = min(float(safe.stiffness_scale), self._stiffness + rise)
        safe = dataclasses.replace(safe, stiffness_scale=self._stiffness)
        sent_pose = apply_safe_command(
            self.release.apply(traj_pose, safe, measured_pose), safe, measured_pose
        )
        gripper = self._last_good.gripper if ref.gripper is None else float(ref.gripper)
        reference_ms = timing.get("reference_ms", 0.0) + (time.perf_counter() - t0) * 1e3

        command = RobotCommand(
            pose_ref=sent_pose,
            gripper=gripper,
            sigma_rel=safe.sigma_rel,
            selection=safe.selection,
            wrench_des=safe.wrench_des,
        )
        t0 = time.perf_counter()
        self.robot.send(command)
        t_end = time.perf_counter()
        self.steps += 1
        stages = {
            "pi_ms": pi_ms,
            "safety_ms": safety_ms,
            "reference_ms": reference_ms,
            "robot_ms": (t_end - t0) * 1e3,
            "step_ms": (t_end - t_start) * 1e3 + timing.get("pre_ms", 0.0),
        }
        self._log_step(step, state, fault, policy_cmd, status, safe, traj_pose, command, {**timing, **stages})

    def _policy(self, step: int, now_s: float) -> tuple[PolicyCommand | None, np.ndarray | None, str, float]:
        """(command for the safety layer, regen chunk, status, π_F wall ms)."""
        if not self.uses_policy:
            return PolicyCommand(np.eye(3), np.zeros(6), np.zeros(6)), None, "off", float("nan")
        if self.config.mode == "regulator":  # sim diagnostics: the task's regulator in place of π_F
            t0 = time.perf_counter()
            try:
                cmd = self.robot.regulator_command()  # type: ignore[attr-defined]
            except Exception as e:  # like π_F: never crash the loop, the safety layer degrades to S = 0
                self.log.event(step, now_s, "runtime", "policy_error", f"{type(e).__name__}: {e}")
                return None, None, "error", (time.perf_counter() - t0) * 1e3
            return cmd, None, "ok", (time.perf_counter() - t0) * 1e3
        if self.context is None:
            return PolicyCommand(np.eye(3), np.zeros(6), np.zeros(6)), None, "no_context", float("nan")
        t0 = time.perf_counter()
        self.policy_calls += 1
        try:
            self.faults.check_policy(step)
            wrist = None
            if self.stack.wants_wrist_image:
                wrist = self.robot.read_images(("wrist",))["wrist"]
            out = self.stack.predict(
                self.context, np.stack(self._wrench_hist), np.stack(self._proprio_hist), wrist
            )
        except Exception as e:  # π_F failing must not crash the loop: the safety layer degrades to S = 0
            self.log.event(step, now_s, "runtime", "policy_error", f"{type(e).__name__}: {e}")
            return None, None, "error", (time.perf_counter() - t0) * 1e3
        cmd = out.command
        sc = self.config.safety
        over = self.faults.overdrive(step, cmd.wrench_des, sc.max_force_norm_n, sc.max_torque_norm_nm)
        if over is not None:
            cmd = PolicyCommand(cmd.sigma_rel, cmd.selection, over)
            self.log.event(
                step, now_s, "runtime", "fault_wrench_overdrive", f"Ŵ → {np.round(over, 2).tolist()}"
            )
        regen = out.regen if self.config.mode == "regen" else None
        if regen is not None and not np.all(np.isfinite(regen[0, :7])):
            self.log.event(
                step, now_s, "runtime", "regen_rejected", "a_F has NaN/Inf; using the RFM reference"
            )
            regen = None
        return cmd, regen, "ok", (time.perf_counter() - t0) * 1e3

    def _log_step(
        self,
        step: int,
        state: RobotState,
        fault: str,
        policy_cmd: PolicyCommand | None,
        status: str,
        safe: SafeCommand,
        traj_pose: np.ndarray,
        command: RobotCommand,
        timing: dict[str, float],
    ) -> None:
        def arr(x: Any, nan: np.ndarray) -> np.ndarray:
            a = None if x is None else np.asarray(x, dtype=np.float64)
            return nan if a is None or a.shape != nan.shape else a

        given = status == "ok" and policy_cmd is not None
        row: dict[str, Any] = {
            "step": step,
            "time_s": float(state.time_s),
            "sample_fault": fault,
            "measured_pose": arr(state.tcp_pose, _NAN7),
            "measured_gripper": float(state.gripper),
            "measured_wrench_tcp": arr(state.wrench_tcp, _NAN6),
            "measured_wrench_base": arr(state.wrench_base, _NAN6),
            "trajectory_pose": traj_pose,
            "reference_pose": command.pose_ref,
            "gripper_command": command.gripper,
            "policy_sigma": arr(policy_cmd.sigma_rel, _NAN3) if given else _NAN3,
            "policy_selection": arr(policy_cmd.selection, _NAN6) if given else _NAN6,
            "policy_wrench": arr(policy_cmd.wrench_des, _NAN6) if given else _NAN6,
            "policy_status": status,
            "safe_sigma": safe.sigma_rel,
            "safe_selection": safe.selection,
            "safe_wrench": safe.wrench_des,
            "stiffness_scale": float(safe.stiffness_scale),
            "hold_reference": bool(safe.hold_reference),
            "reference_offset": np.asarray(safe.reference_offset_base_m, dtype=np.float64),
            "safety_mode": safe.mode,
            "chunk_call": self.chunk_call,
            "rfm_call_issued": int(timing.get("call_issued", -1)),
            "rfm_ms": timing.get("rfm_ms", float("nan")),
            "psi_ms": timing.get("psi_ms", float("nan")),
            "period_error_ms": timing.get("period_error_ms", float("nan")),
            "lateness_ms": timing.get("lateness_ms", float("nan")),
        }
        for name in ("pi_ms", "safety_ms", "reference_ms", "robot_ms", "step_ms"):
            row[name] = float(timing[name])
        self.log.add_step(row)

    # ------------------------------------------------------------------ end
    def meta(
        self, *, clock: str, seed: int | None, latency_s: float | None, instruction: str
    ) -> dict[str, Any]:
        from fp2.config import config_to_dict

        summary = self.robot.summary()
        return {
            "mode": self.config.mode,
            "clock": clock,
            "seed": seed,
            "backend": self.stack.name,
            "instruction": instruction,
            "rfm_latency_s": latency_s,
            "config": config_to_dict(self.config),
            "faults": config_to_dict(self.faults.config),
            "counts": {
                "steps": self.steps,
                "rfm_calls": self.num_calls,
                "policy_calls": self.policy_calls,
                "law_ticks": self.steps * int(getattr(self.robot, "law_ticks_per_period", 0)),
            },
            "safety_event_counts": dict(self.safety.event_counts),
            "robot": summary,
        }


def _finite(x: np.ndarray | None) -> bool:
    return x is not None and bool(np.all(np.isfinite(x)))


__all__ = ["RFMRequest", "RuntimeCore"]
