"""Expert episodes, reference replay, the regulation bound and ``sim-check``.

``sim-check`` measures FP2's decomposition per world (see :mod:`fp2_plugins.mujoco.regulation`): the expert,
its camera-only reference replayed with S = 0 in a world whose unobservable part is re-drawn (the task needs
force when this fails), and the same reference with a fresh feedback-only regulator there (the regulation
bound: what an RFM with the right motion plus π_F can at best reach).

Episode success (SR tasks): ``is_success()`` held for :data:`SUCCESS_HOLD_STEPS` consecutive 50 Hz steps at
some point, or true at the last step. An episode ends after success has been held for
:data:`STOP_AFTER_HOLD_STEPS` steps, or at ``episode_steps``. The task's ``score()`` at the end is its SR
(1/0) or CR (completion fraction) value.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fp2.control.frames import mat_to_rot6d, quat_to_mat, rot6d_to_mat
from fp2_plugins.mujoco.command import COMMAND_SLICES, pack_command

SUCCESS_HOLD_STEPS = 10
STOP_AFTER_HOLD_STEPS = 25


@dataclass
class SuccessTracker:
    """Counts consecutive successful steps; ``success`` latches once the hold is reached."""

    hold_steps: int = SUCCESS_HOLD_STEPS
    run: int = 0
    success: bool = False

    def update(self, is_success: bool) -> None:
        self.run = self.run + 1 if is_success else 0
        if self.run >= self.hold_steps:
            self.success = True

    def finish(self, is_success_now: bool) -> bool:
        self.success = self.success or is_success_now
        return self.success

    @property
    def done(self) -> bool:
        return self.run >= STOP_AFTER_HOLD_STEPS


@dataclass(frozen=True)
class StepRecord:
    """One 50 Hz step as a dataset frame sees it: the observation before the action, the pose after."""

    observation: dict[str, Any]
    twist_tcp: np.ndarray  # (6,) TCP twist in the TCP frame, m/s and rad/s
    command: np.ndarray  # (26,) the expert's command (ground truth Σ, S, Ŵ)
    phase: int
    reached_pose: np.ndarray  # (7,) TCP pose reached at the end of the step (the dataset's "action")
    gripper: float  # gripper command in [0, 1]


@dataclass(frozen=True)
class ExpertEpisode:
    seed: int
    perturb_seed: int | None
    success: bool
    score: float
    steps: int
    reached_poses: np.ndarray  # (T, 7)
    reference_poses: np.ndarray  # (T, 7) the commanded reference pose of each step
    gripper: np.ndarray  # (T,)
    forces_tcp: np.ndarray  # (T, 3) measured robot-on-environment force, TCP frame, N
    failure_category: str | None
    records: list[StepRecord] = field(default_factory=list, repr=False)


@dataclass(frozen=True)
class ReplayEpisode:
    seed: int
    perturb_seed: int | None
    success: bool
    score: float
    failure_category: str | None
    reached_contact_phase: bool


def twist_in_tcp_frame(twist_base: np.ndarray, tcp_quat: np.ndarray) -> np.ndarray:
    """(6,) base-frame twist [v, ω] → components in the TCP frame."""
    r = quat_to_mat(np.asarray(tcp_quat, dtype=np.float64))
    return np.concatenate([r.T @ twist_base[:3], r.T @ twist_base[3:]])


def run_expert(
    env: Any,
    seed: int,
    perturb_seed: int | None = None,
    *,
    keep_records: bool = False,
    on_step: Callable[[StepRecord], None] | None = None,
) -> ExpertEpisode:
    """Run the task expert for one episode in the world of ``seed`` (re-drawn by ``perturb_seed``)."""
    options = None if perturb_seed is None else {"perturb_seed": perturb_seed}
    obs, info = env.reset(seed=seed, options=options)
    tracker = SuccessTracker()
    poses, refs, grippers, forces, records = [], [], [], [], []
    steps = 0
    while True:
        twist = twist_in_tcp_frame(np.asarray(info["tcp_twist"]), np.asarray(info["tcp_pose"])[3:])
        command = np.asarray(env.expert_action(), dtype=np.float32)
        phase = int(env.expert_phase())
        next_obs, _, terminated, truncated, info = env.step(command)
        steps += 1
        reached = np.asarray(info["tcp_pose"], dtype=np.float64)
        gripper = float(command[COMMAND_SLICES["gripper"]][0])
        poses.append(reached)
        refs.append(np.asarray(command[COMMAND_SLICES["pose"]], dtype=np.float64))
        grippers.append(gripper)
        forces.append(np.asarray(obs["wrench"][:3], dtype=np.float64))
        if keep_records or on_step is not None:
            rec = StepRecord(obs, twist, command, phase, reached, gripper)
            if keep_records:
                records.append(rec)
            if on_step is not None:
                on_step(rec)
        obs = next_obs
        tracker.update(bool(info["is_success"]))
        if terminated or truncated or tracker.done:
            break
    success = tracker.finish(bool(info["is_success"]))
    return ExpertEpisode(
        seed=seed,
        perturb_seed=perturb_seed,
        success=success,
        score=float(env.score()),
        steps=steps,
        reached_poses=np.asarray(poses),
        reference_poses=np.asarray(refs),
        gripper=np.asarray(grippers),
        forces_tcp=np.asarray(forces),
        failure_category=None if success else env.failure_category(),
        records=records,
    )


def _outcome(env: Any, seed: int, perturb_seed: int | None, success: bool) -> ReplayEpisode:
    """The scored end of a replay-style rollout in ``env``'s current state."""
    return ReplayEpisode(
        seed=seed,
        perturb_seed=perturb_seed,
        success=success,
        score=float(env.score()),
        failure_category=None if success else env.failure_category(),
        reached_contact_phase=bool(env.reached_contact_phase()),
    )


def replay_poses(
    env: Any, seed: int, perturb_seed: int | None, poses: np.ndarray, gripper: np.ndarray
) -> ReplayEpisode:
    """Re-execute a recorded TCP pose trajectory with S = 0 (pure impedance) in the world of ``seed``."""
    options = None if perturb_seed is None else {"perturb_seed": perturb_seed}
    env.reset(seed=seed, options=options)
    tracker = SuccessTracker()
    info: dict[str, Any] = {"is_success": False}
    for t in range(len(poses)):
        _, _, terminated, truncated, info = env.step(pack_command(poses[t], gripper=float(gripper[t])))
        tracker.update(bool(info["is_success"]))
        if terminated or truncated:
            break
    # Hold the last pose for the success hold window, as a teleoperator would pause at the end.
    for _ in range(SUCCESS_HOLD_STEPS):
        if tracker.success:
            break
        _, _, terminated, truncated, info = env.step(pack_command(poses[-1], gripper=float(gripper[-1])))
        tracker.update(bool(info["is_success"]))
        if terminated:
            break
    return _outcome(env, seed, perturb_seed, tracker.finish(bool(info["is_success"])))


def run_regulation_bound(
    env: Any, seed: int, perturb_seed: int | None, reference: np.ndarray, gripper: np.ndarray
) -> ReplayEpisode:
    """Execute a recorded camera-only ``reference`` (T, 7) with (Σ, S, Ŵ) from a fresh feedback-only regulator
    (``env.make_regulator()``) in the world of ``seed`` re-drawn by ``perturb_seed``; past the reference's end
    its last pose is held (still regulated) until the episode ends or success has been held."""
    from fp2_plugins.mujoco.regulation import RegulatedTask, measure

    if not isinstance(env, RegulatedTask):
        raise TypeError(
            f"{type(env).__name__}: no visible_world()/make_regulator(); cannot measure the bound"
        )
    options = None if perturb_seed is None else {"perturb_seed": perturb_seed}
    env.reset(seed=seed, options=options)
    regulator = env.make_regulator()
    tracker = SuccessTracker()
    info: dict[str, Any] = {"is_success": False}
    t = 0
    while True:
        k = min(t, len(reference) - 1)
        ref = reference[k]
        command = regulator.act(measure(env), ref).pack(ref, gripper=float(gripper[k]))
        _, _, terminated, truncated, info = env.step(command)
        t += 1
        tracker.update(bool(info["is_success"]))
        if terminated or truncated or tracker.done:
            break
    return _outcome(env, seed, perturb_seed, tracker.finish(bool(info["is_success"])))


def sim_check(
    task: str,
    trials: int,
    seed: int,
    *,
    overrides: Sequence[str] = (),
    variant: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Expert, camera-only reference replay (S = 0) and the regulation bound, in re-drawn worlds.

    For trial i (seed s = seed + i): the expert runs in the world of s and its commanded reference poses
    are recorded; in the world of s re-drawn by perturb seed s, (1) the expert runs again, (2) the recorded
    reference is replayed with S = 0 and (3) it is executed with a fresh feedback-only regulator
    (:func:`run_regulation_bound`; only for tasks that implement :class:`~.regulation.RegulatedTask`).
    """
    from fp2_plugins.mujoco.regulation import RegulatedTask
    from fp2_plugins.mujoco.tasks import make_task_env

    if trials < 1:
        raise ValueError(f"--trials: expected >= 1, got {trials}")
    env = make_task_env(task, overrides, variant, render_images=False)
    regulated = isinstance(env, RegulatedTask)
    rows: dict[str, list[Any]] = {k: [] for k in ("expert", "replay", "bound")}
    try:
        for i in range(trials):
            s = seed + i
            demo = run_expert(env, s)
            rows["replay"].append(replay_poses(env, s, s, demo.reference_poses, demo.gripper))
            rows["expert"].append(run_expert(env, s, s))
            if regulated:
                rows["bound"].append(run_regulation_bound(env, s, s, demo.reference_poses, demo.gripper))
            if progress is not None:
                progress(i)
    finally:
        env.close()
    out: dict[str, Any] = {"task": task, "trials": trials, "seed": seed, "variant": variant}
    names = {"expert": "expert", "replay": "replay", "bound": "regulation_bound"}
    for key, name in names.items():
        episodes = rows[key]
        if not episodes:
            out[f"{name}_success_rate"] = None
            continue
        failures = [e.failure_category for e in episodes if e.failure_category is not None]
        out[f"{name}_success_rate"] = float(np.mean([e.success for e in episodes]))
        out[f"{name}_mean_score"] = float(np.mean([e.score for e in episodes]))
        out[f"{name}_failure_categories"] = {k: failures.count(k) for k in sorted(set(failures))}
    return out


def expert_label_features(command: np.ndarray, phase: int) -> dict[str, np.ndarray]:
    """The expert's ground-truth (Σ 6-D, S, Ŵ, phase) from its (26,) command, as dataset features."""
    c = np.asarray(command, dtype=np.float64)
    sigma6 = mat_to_rot6d(rot6d_to_mat(c[COMMAND_SLICES["sigma"]]))
    return {
        "expert.frame": sigma6.astype(np.float32),
        "expert.mask": (c[COMMAND_SLICES["selection"]] >= 0.5).astype(np.float32),
        "expert.wrench": c[COMMAND_SLICES["wrench"]].astype(np.float32),
        "expert.phase": np.array([phase], dtype=np.float32),
    }
