"""``SimArm``: the simulated torque-controlled arm running FP2's hybrid law at 1 kHz in MuJoCo.

One tick = ``mj_step1`` (kinematics, mass-matrix factor and bias forces at the current state) → the law
reads J, J M⁻¹, bias and the filtered wrench → ``ctrl`` ← torques → ``mj_step2`` (constraint solve,
integration, F/T sensors) → F/T processing. ``step_control(command, n_substeps=20)`` is one 50 Hz period.

Frames: the base frame is the MuJoCo world frame (the arm's base sits at the origin, z up). TCP pose is
``(x, y, z, qw, qx, qy, qz)``; twists are ``(v (m/s), ω (rad/s))`` in the base frame; wrenches follow
:mod:`fp2_plugins.mujoco.sensors` (robot-on-environment, about the TCP).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from fp2.control.fixed_order import matmul, matvec, solve_spd
from fp2.control.frames import mat_to_quat, quat_error
from fp2.control.law import ArmState, HybridCommand, HybridForcePositionLaw, HybridLawConfig
from fp2_plugins.mujoco.arm import (
    N_ARM_JOINTS,
    PANDA_HOME_Q,
    PANDA_JOINT_LIMITS_RAD,
    ToolSpec,
    arm_indices,
    build_model,
    pad_tool,
)
from fp2_plugins.mujoco.sensors import FTConfig, FTProcessor

CONTROL_SUBSTEPS_50HZ = 20
"""Law ticks per 50 Hz control period at the 1 ms timestep."""


@dataclass(frozen=True)
class SimArmConfig:
    """The arm's controller, F/T processing, start posture, camera resolution and reference interpolation."""

    law: HybridLawConfig = field(default_factory=HybridLawConfig)
    ft: FTConfig = field(default_factory=FTConfig)
    home_q: tuple[float, ...] = PANDA_HOME_Q
    camera_height: int = 96
    camera_width: int = 96
    max_ref_speed_mps: float = 1.0  # cap on the interpolated reference's feed-forward speed
    max_ref_rate_radps: float = 3.0


class IKError(RuntimeError):
    """Inverse kinematics did not reach the requested TCP pose."""


class SimArm:
    """The MuJoCo arm + tool as an FP2 robot: ``reset`` → ``step_control`` → read pose/twist/wrench/images.

    Build it from a compiled model (tasks: ``build_model(tool, worldbody=...)``) or from a tool alone.
    """

    def __init__(
        self,
        model: mujoco.MjModel | None = None,
        *,
        tool: ToolSpec | None = None,
        config: SimArmConfig | None = None,
    ) -> None:
        self.config = config or SimArmConfig()
        self.model = model if model is not None else build_model(tool or pad_tool())
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self.idx = arm_indices(m)
        if len(self.config.home_q) != N_ARM_JOINTS:
            raise ValueError(
                f"SimArmConfig.home_q has {len(self.config.home_q)} values; expected {N_ARM_JOINTS}"
            )
        self.dt_s = float(m.opt.timestep)
        self.law = HybridForcePositionLaw(self.config.law, N_ARM_JOINTS, self.dt_s)
        self.ft = FTProcessor(m, d, self.idx, self.config.ft)
        self.state = ArmState(N_ARM_JOINTS)
        self._renderer = None
        n, nv = N_ARM_JOINTS, m.nv
        # Fixed views into MjData and scratch buffers, so a tick allocates nothing on the Python side.
        self._qpos = d.qpos[:n]
        self._qvel = d.qvel[:n]
        self._ctrl = d.ctrl[:n]
        self._bias = d.qfrc_bias[:n]
        self._tcp_xpos = d.site_xpos[self.idx.tcp_site]
        self._tcp_xmat = d.site_xmat[self.idx.tcp_site]
        self._jac_full = np.zeros((6, nv))
        self._jacp = self._jac_full[0:3]
        self._jacr = self._jac_full[3:6]
        self._jminv_full = np.zeros((6, nv))
        self._full_width = nv == n
        if self._full_width:  # the law can read the MuJoCo buffers directly
            self.state.jac = self._jac_full
            self.state.jac_minv = self._jminv_full
        self.state.q = self._qpos
        self.state.dq = self._qvel
        self.state.bias = self._bias
        self.state.tcp_pos = self._tcp_xpos
        self.state.tcp_rot = self._tcp_xmat.reshape(3, 3)
        self.state.wrench_base = self.ft.wrench_base
        self._command = HybridCommand.hold(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        self._finger_ctrl = list(self.idx.finger_ctrl)
        self._max_opening = (
            float(m.actuator_ctrlrange[self.idx.finger_ctrl[0], 1]) if self.idx.finger_ctrl else 0.0
        )
        self.reset()

    # ------------------------------------------------------------------ reset and IK
    def reset(self, q0: np.ndarray | None = None, *, gripper: float = 1.0) -> None:
        """Arm at rest at ``q0`` (default ``home_q``), law integral and F/T filter cleared, hold this pose."""
        m, d = self.model, self.data
        q = np.asarray(self.config.home_q if q0 is None else q0, dtype=np.float64)
        if q.shape != (N_ARM_JOINTS,):
            raise ValueError(f"q0: expected ({N_ARM_JOINTS},) joint angles, got shape {q.shape}")
        self._qpos[:] = q
        self._qvel[:] = 0.0
        if self.idx.finger_qpos_adr:
            d.qpos[list(self.idx.finger_qpos_adr)] = gripper * self._max_opening
        self.set_gripper(gripper)
        mujoco.mj_forward(m, d)
        self._ctrl[:] = self._bias  # start in static equilibrium, so the first F/T reading is not free fall
        mujoco.mj_forward(m, d)
        self.law.reset()
        self.law.set_posture(q)
        self.ft.reset()
        pose = self.tcp_pose()
        self._command = HybridCommand.hold(pose[:3], pose[3:])

    def solve_ik(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        q_init: np.ndarray | None = None,
        *,
        tol_m: float = 1e-4,
        tol_rad: float = 1e-3,
        max_iters: int = 200,
    ) -> np.ndarray:
        """Joint angles (7,) that put the TCP at ``pos`` (3,) / ``quat`` (4,) wxyz, by damped least squares
        with a pull towards ``home_q`` in the null space. Raises :class:`IKError` if it does not converge."""
        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.data.qpos
        target_p = np.asarray(pos, dtype=np.float64)
        target_q = np.asarray(quat, dtype=np.float64)
        q = np.array(self.config.home_q if q_init is None else q_init, dtype=np.float64)
        lo, hi = np.array(PANDA_JOINT_LIMITS_RAD).T
        home = np.asarray(self.config.home_q)
        jac = np.zeros((6, m.nv))
        err = np.zeros(6)
        for _ in range(max_iters):
            d.qpos[:N_ARM_JOINTS] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = target_p - d.site_xpos[self.idx.tcp_site]
            err[3:] = quat_error(target_q, mat_to_quat(d.site_xmat[self.idx.tcp_site].reshape(3, 3)))
            if np.linalg.norm(err[:3]) < tol_m and np.linalg.norm(err[3:]) < tol_rad:
                return q
            mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self.idx.tcp_site)
            j = np.ascontiguousarray(jac[:, :N_ARM_JOINTS])
            jt = np.ascontiguousarray(j.T)
            jjt = matmul(j, jt) + 1e-4 * np.eye(6)  # fixed-order products: the same bits on every CPU
            dq = matvec(jt, solve_spd(jjt, err))
            null = np.eye(N_ARM_JOINTS) - matmul(jt, solve_spd(jjt, j))
            dq += matvec(null, 0.1 * (home - q))
            q = np.clip(q + np.clip(dq, -0.2, 0.2), lo, hi)
        raise IKError(
            f"IK did not reach pos={target_p.tolist()} quat={target_q.tolist()}: residual "
            f"{np.linalg.norm(err[:3]) * 1e3:.2f} mm, {np.degrees(np.linalg.norm(err[3:])):.2f} deg"
        )

    def reset_to_tcp_pose(self, pos: np.ndarray, quat: np.ndarray, *, gripper: float = 1.0) -> np.ndarray:
        """``reset`` at the IK solution for a TCP pose (posture = that solution); returns the joint angles."""
        q = self.solve_ik(pos, quat)
        self.reset(q, gripper=gripper)
        return q

    # ------------------------------------------------------------------ control
    def set_gripper(self, opening: float) -> None:
        """Gripper command in [0, 1] (1 = open); ignored for tools without a gripper."""
        if not self._finger_ctrl:
            return
        if not 0.0 <= opening <= 1.0:
            opening = min(max(float(opening), 0.0), 1.0)
        self.data.ctrl[self._finger_ctrl] = opening * self._max_opening

    def gripper_opening(self) -> float:
        """Measured finger opening in [0, 1] (1 = open); 1.0 for tools without a gripper."""
        if not self.idx.finger_qpos_adr:
            return 1.0
        return float(np.mean(self.data.qpos[list(self.idx.finger_qpos_adr)]) / self._max_opening)

    def tick(self, command: HybridCommand) -> None:
        """One 1 kHz control tick: law → torques → physics step → F/T update."""
        m, d, st = self.model, self.data, self.state
        mujoco.mj_step1(m, d)
        mujoco.mju_mat2Quat(st.tcp_quat, self._tcp_xmat)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.idx.tcp_site)
        mujoco.mj_solveM(m, d, self._jminv_full, self._jac_full)
        if not self._full_width:
            st.jac[:] = self._jac_full[:, :N_ARM_JOINTS]
            st.jac_minv[:] = self._jminv_full[:, :N_ARM_JOINTS]
        self._ctrl[:] = self.law.compute(st, command)
        mujoco.mj_step2(m, d)
        self.ft.update()

    def step_control(
        self, command: HybridCommand, n_substeps: int = CONTROL_SUBSTEPS_50HZ, *, interpolate: bool = True
    ) -> None:
        """Run the law for ``n_substeps`` ticks (20 = one 50 Hz period) towards ``command``.

        With ``interpolate`` the reference pose ramps linearly (position) / by normalised lerp (orientation)
        from the previous period's reference to ``command``'s over the period, and the ramp's rate (capped
        at ``max_ref_speed_mps`` / ``max_ref_rate_radps``) replaces ``command.twist_ref`` as velocity
        feed-forward, as a real robot's interpolator would. Without it every tick gets ``command`` as given.
        """
        if n_substeps < 1:
            raise ValueError(f"n_substeps={n_substeps}: expected >= 1")
        prev = self._command
        self._command = command
        if not interpolate:
            for _ in range(n_substeps):
                self.tick(command)
            return
        period = n_substeps * self.dt_s
        p0, p1 = prev.pos_ref, command.pos_ref
        q0 = prev.quat_ref if float(prev.quat_ref @ command.quat_ref) >= 0 else -prev.quat_ref
        q1 = command.quat_ref
        twist = np.concatenate([(p1 - p0) / period, quat_error(q1, q0) / period])
        vmax = self.config.max_ref_speed_mps / max(float(np.linalg.norm(twist[:3])), 1e-12)
        wmax = self.config.max_ref_rate_radps / max(float(np.linalg.norm(twist[3:])), 1e-12)
        twist[:3] *= min(1.0, vmax)
        twist[3:] *= min(1.0, wmax)
        tick_cmd = HybridCommand(
            p0,
            q1,
            twist_ref=twist,
            sigma_rel=command.sigma_rel,
            selection=command.selection,
            wrench_des=command.wrench_des,
        )
        # All ticks' references at once; each tick then only re-points the command at a row.
        a = np.arange(1, n_substeps + 1, dtype=np.float64)[:, None] / n_substeps
        positions = p0 + a * (p1 - p0)
        quats = q0 + a * (q1 - q0)
        quats /= np.linalg.norm(quats, axis=1, keepdims=True)
        for k in range(n_substeps):
            tick_cmd.pos_ref = positions[k]
            tick_cmd.quat_ref = quats[k]
            self.tick(tick_cmd)

    @property
    def command(self) -> HybridCommand:
        """The command executed last (after ``reset``: hold the reset pose)."""
        return self._command

    # ------------------------------------------------------------------ readouts
    def tcp_pose(self) -> np.ndarray:
        """(7,) TCP position (m) and orientation wxyz, base frame."""
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self._tcp_xmat)
        if quat[0] < 0:
            quat = -quat
        return np.concatenate([self._tcp_xpos, quat])

    def tcp_twist(self) -> np.ndarray:
        """(6,) TCP linear (m/s) and angular (rad/s) velocity, base frame, at the current state."""
        jac = np.zeros((6, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jac[:3], jac[3:], self.idx.tcp_site)
        return matvec(jac, self.data.qvel)

    def wrench_tcp(self) -> np.ndarray:
        """(6,) filtered robot-on-environment wrench about the TCP, TCP frame (N, N m)."""
        return self.ft.wrench_tcp.copy()

    def wrench_base(self) -> np.ndarray:
        """(6,) filtered robot-on-environment wrench about the TCP, base frame (N, N m)."""
        return self.ft.wrench_base.copy()

    def joint_positions(self) -> np.ndarray:
        return self._qpos.copy()

    def tcp_rotation(self) -> np.ndarray:
        """(3, 3) TCP → base rotation."""
        return self._tcp_xmat.reshape(3, 3).copy()

    # ------------------------------------------------------------------ cameras
    def render(self, camera: str) -> np.ndarray:
        """``(H, W, 3) uint8`` image from ``"global"``, ``"wrist"`` or a camera the task added."""
        if self._renderer is None:
            from fp2_plugins.mujoco.cameras import CameraRenderer

            self._renderer = CameraRenderer(
                self.model, height=self.config.camera_height, width=self.config.camera_width
            )
        return self._renderer.render(self.data, camera)

    def close(self) -> None:
        """Release the GL context (if a camera was rendered)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
