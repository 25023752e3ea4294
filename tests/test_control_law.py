"""The hybrid force-position law: sign and frame conventions on a synthetic arm, then closed-loop behaviour
on the MuJoCo arm over a table (force tracking, sliding, pure impedance, limits)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fp2.control import law as law_mod
from fp2.control.frames import axis_angle_to_quat, quat_mul, quat_to_mat
from fp2.control.law import ArmState, HybridCommand, HybridForcePositionLaw, HybridLawConfig
from fp2_plugins.mujoco.arm import build_model, pusher_tool, sliding_contact_xml, table_xml
from fp2_plugins.mujoco.sim_robot import SimArm, SimArmConfig

TABLE_Z = 0.30
DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z pointing down (180° about x)
PRESS_Z = np.array([0, 0, 1.0, 0, 0, 0])  # force mode along the TCP z axis, i.e. into the table


# ----------------------------------------------------------------------------- synthetic state (no physics)
def _identity_state(n: int = 7) -> ArmState:
    """TCP at the origin, J = [I | 0], M = I: joint torques equal the task wrench on the first 6 joints."""
    st = ArmState(n)
    st.jac[:, :6] = np.eye(6)
    st.jac_minv[:] = st.jac
    return st


def _law(**overrides: object) -> HybridForcePositionLaw:
    cfg = replace(
        HybridLawConfig(), posture_stiffness=0.0, posture_damping=0.0, inertia_damping=0.0, **overrides
    )
    return HybridForcePositionLaw(cfg, n_joints=7, dt_s=1e-3)


def test_force_axis_commands_plus_desired_wrench() -> None:
    """Ŵ is robot-on-environment, so the end-effector force command is +Ŵ (feedback terms vanish at W = Ŵ)."""
    st = _identity_state()
    st.wrench_base[:] = [0, 0, 5.0, 0, 0, 0]
    law = _law()
    cmd = HybridCommand(np.zeros(3), [1, 0, 0, 0], selection=PRESS_Z, wrench_des=[0, 0, 5.0, 0, 0, 0])
    tau = law.compute(st, cmd)
    np.testing.assert_allclose(law.task_wrench_base, [0, 0, 5.0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tau[:6], law.task_wrench_base, atol=1e-12)


def test_interaction_frame_is_relative_to_tcp_and_rotates_back() -> None:
    """Σ = TCP ⋅ Rx(90°): a force along Σ z is a force along base −y when the TCP frame is the base frame,
    and along base +x after the TCP turns −90° about y... i.e. always R_tcp Σ e_z."""
    st = _identity_state()
    sigma = quat_to_mat(axis_angle_to_quat([1, 0, 0], math.pi / 2))
    cmd = HybridCommand(
        np.zeros(3), [1, 0, 0, 0], sigma_rel=sigma, selection=PRESS_Z, wrench_des=[0, 0, 4.0, 0, 0, 0]
    )
    law = _law(force_p_gain=(0.0,) * 6, force_i_gain=(0.0,) * 6)
    law.compute(st, cmd)
    np.testing.assert_allclose(law.task_wrench_base[:3], [0, -4.0, 0], atol=1e-12)
    q_tcp = axis_angle_to_quat([0, 0, 1], math.pi / 2)
    st.tcp_quat[:] = q_tcp
    st.tcp_rot[:] = quat_to_mat(q_tcp)
    cmd.quat_ref = q_tcp
    law.compute(st, cmd)
    np.testing.assert_allclose(law.task_wrench_base[:3], st.tcp_rot @ sigma @ [0, 0, 4.0], atol=1e-12)


def test_position_axes_are_impedance_and_integral_is_clamped_and_decays() -> None:
    st = _identity_state()
    law = _law(integral_limit=(1.0,) * 6, integral_decay_s=0.01)
    ref = HybridCommand([0.01, 0.0, 0.0], [1, 0, 0, 0], selection=PRESS_Z, wrench_des=[0, 0, 10.0, 0, 0, 0])
    for _ in range(2000):  # W stays 0: the integral winds up to its clamp
        law.compute(st, ref)
    assert law.integral[2] == pytest.approx(1.0)
    assert law.task_wrench_base[0] == pytest.approx(HybridLawConfig().stiffness[0] * 0.01)
    released = HybridCommand([0.01, 0.0, 0.0], [1, 0, 0, 0])
    for _ in range(100):  # 10 decay time constants in position mode
        law.compute(st, released)
    assert abs(law.integral[2]) < 1e-4


def test_search_velocity_bound_adds_damping() -> None:
    st = _identity_state()
    law = _law(force_p_gain=(0.0,) * 6, force_i_gain=(0.0,) * 6, force_damping=(0.0,) * 6)
    cmd = HybridCommand(np.zeros(3), [1, 0, 0, 0], selection=PRESS_Z, wrench_des=[0, 0, 5.0, 0, 0, 0])
    v_max = HybridLawConfig().max_search_velocity[2]
    st.dq[2] = 0.8 * v_max  # below the bound: no extra damping
    law.compute(st, cmd)
    assert law.task_wrench_base[2] == pytest.approx(5.0)
    st.dq[2] = v_max + 0.004  # 4 mm/s above the bound
    law.compute(st, cmd)
    assert law.task_wrench_base[2] == pytest.approx(5.0 - HybridLawConfig().search_damping[2] * 0.004)


def test_bad_inputs_are_named() -> None:
    with pytest.raises(ValueError, match="sigma_rel"):
        HybridCommand(np.zeros(3), [1, 0, 0, 0], sigma_rel=np.ones((3, 3)))
    with pytest.raises(ValueError, match="wrench_des"):
        HybridCommand(np.zeros(3), [1, 0, 0, 0], wrench_des=np.zeros(5))
    with pytest.raises(ValueError, match="stiffness"):
        HybridLawConfig(stiffness=(1.0,) * 5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="joints"):
        HybridForcePositionLaw(HybridLawConfig(), n_joints=7, dt_s=1e-3).compute(
            ArmState(6), HybridCommand.hold(np.zeros(3), [1, 0, 0, 0])
        )


@pytest.mark.skipif(not law_mod.using_numba(), reason="Numba not installed or FP2_NUMBA=0: one kernel only")
def test_compiled_kernel_matches_numpy_kernel() -> None:
    rng = np.random.default_rng(0)
    st = ArmState(7)
    st.q[:] = rng.normal(size=7)
    st.dq[:] = rng.normal(size=7)
    st.tcp_pos[:] = rng.normal(size=3)
    q = rng.normal(size=4)
    st.tcp_quat[:] = q / np.linalg.norm(q)
    st.tcp_rot[:] = quat_to_mat(st.tcp_quat)
    st.jac[:] = rng.normal(size=(6, 7))
    a = rng.normal(size=(7, 7))
    st.jac_minv[:] = np.linalg.solve(a @ a.T + 7 * np.eye(7), st.jac.T).T
    st.bias[:] = rng.normal(size=7)
    st.wrench_base[:] = rng.normal(size=6) * 5
    sigma = quat_to_mat(axis_angle_to_quat([1, 2, 3], 0.7))
    cmd = HybridCommand(
        rng.normal(size=3),
        rng.normal(size=4),
        sigma_rel=sigma,
        selection=[1, 0, 1, 0, 1, 0],
        wrench_des=rng.normal(size=6) * 3,
        twist_ref=rng.normal(size=6),
    )
    results = []
    for kernel in (law_mod.compile_kernel(law_mod._law_kernel), law_mod._law_kernel):
        law = HybridForcePositionLaw(HybridLawConfig(), 7, 1e-3)
        law.set_posture(np.zeros(7))
        for _ in range(3):
            kernel(
                st.q,
                st.dq,
                st.tcp_pos,
                st.tcp_quat,
                st.tcp_rot,
                st.jac,
                st.jac_minv,
                st.bias,
                st.wrench_base,
                cmd.pos_ref,
                cmd.quat_ref,
                cmd.twist_ref,
                cmd.sigma_rel,
                cmd.selection,
                cmd.wrench_des,
                law._gains,
                law._scalars,
                law.posture,
                law.integral,
                law.task_wrench_base,
                law._tau,
            )
        results.append(law._tau.copy())
    np.testing.assert_allclose(results[0], results[1], rtol=1e-9, atol=1e-9)


# ----------------------------------------------------------------------------- closed loop on the MuJoCo arm
def _table_arm(law: HybridLawConfig | None = None) -> SimArm:
    contact = sliding_contact_xml(
        "tool_tip", "table", body1="tool_mount", body2="table", solreffriction="0.2 1"
    )
    model = build_model(pusher_tool(), worldbody=table_xml(TABLE_Z), contact=contact)
    arm = SimArm(model, config=SimArmConfig(law=law or HybridLawConfig()))
    arm.reset_to_tcp_pose(np.array([0.45, 0.0, TABLE_Z + 0.01]), DOWN)
    return arm


def _press(arm: SimArm, force_n: float, x: float, seconds: float) -> np.ndarray:
    """Approach in position mode, then force mode along TCP z; returns the TCP-frame f_z per 50 Hz period."""
    cmd = HybridCommand(
        np.array([x, 0.0, TABLE_Z]), DOWN, selection=PRESS_Z, wrench_des=[0, 0, force_n, 0, 0, 0]
    )
    out = []
    for _ in range(int(seconds / 0.02)):
        arm.step_control(cmd)
        out.append(arm.wrench_tcp()[2])
    return np.array(out)


def test_tracks_10n_push_without_oscillation() -> None:
    arm = _table_arm()
    fz = _press(arm, 10.0, 0.45, 1.5)
    last = fz[-25:]  # last 0.5 s
    assert abs(last.mean() - 10.0) < 0.5, last
    assert last.std() < 0.1, last
    base = arm.wrench_base()
    assert base[2] == pytest.approx(-last[-1], abs=0.05)  # TCP z is base −z: the robot pushes down


def test_tracks_10n_while_sliding_with_friction() -> None:
    arm = _table_arm()
    _press(arm, 10.0, 0.45, 0.6)
    speed = 0.05
    fz, fx = [], []
    for k in range(75):  # 1.5 s at 5 cm/s
        x = 0.45 + speed * 0.02 * (k + 1)
        arm.step_control(
            HybridCommand(
                np.array([x, 0.0, TABLE_Z]), DOWN, selection=PRESS_Z, wrench_des=[0, 0, 10.0, 0, 0, 0]
            )
        )
        fz.append(arm.wrench_tcp()[2])
        fx.append(arm.wrench_base()[0])
    last = np.array(fz[-25:])
    assert abs(last.mean() - 10.0) < 0.5, last
    assert last.std() < 0.3, last
    assert np.mean(fx[-25:]) > 2.0  # friction: the robot drags the table along +x
    assert arm.tcp_pose()[0] > 0.45 + 0.8 * speed * 1.5


def test_zero_selection_is_cartesian_impedance() -> None:
    """S = 0: static deflection under an external force at the tool equals f / K."""
    law = HybridLawConfig()
    arm = SimArm(build_model(pusher_tool()), config=SimArmConfig(law=law))
    pose = arm.tcp_pose()
    hold = HybridCommand(pose[:3], pose[3:])
    f_ext = np.array([8.0, -5.0, 6.0])
    arm.data.xfrc_applied[arm.idx.mount_body, :3] = f_ext
    arm.step_control(hold, 1500)
    deflection = arm.tcp_pose()[:3] - pose[:3]
    np.testing.assert_allclose(deflection, f_ext / np.array(law.stiffness[:3]), rtol=0.03, atol=2e-4)


def test_free_space_reference_tracking_converges() -> None:
    arm = SimArm(build_model(pusher_tool()))
    pose = arm.tcp_pose()
    target = pose[:3] + np.array([0.05, -0.04, 0.03])
    quat = quat_mul(axis_angle_to_quat([0, 0, 1], 0.3), DOWN)  # turned 0.3 rad about the vertical
    cmd = HybridCommand(target, quat)
    arm.step_control(cmd)  # the reference ramps there within one 50 Hz period...
    arm.step_control(cmd, 1500)  # ...and is held
    assert np.linalg.norm(arm.tcp_pose()[:3] - target) < 1e-3
    assert abs(float(arm.tcp_pose()[3:] @ quat)) > math.cos(0.01 / 2)


def test_commanded_wrench_limit_clamps() -> None:
    """Ŵ = 10x the per-axis limit, after contact is made: the measured force stays within the limit + 10 %."""
    cfg = replace(HybridLawConfig(), max_wrench=(60.0, 60.0, 15.0, 8.0, 8.0, 8.0))
    arm = _table_arm(cfg)
    _press(arm, 5.0, 0.45, 0.6)
    fz = _press(arm, 150.0, 0.45, 1.0)
    assert fz.max() < 15.0 * 1.1, fz
    assert fz[-10:].mean() == pytest.approx(15.0, abs=0.5)


def test_measured_force_limit_backs_off_position_mode() -> None:
    """The reference sinks 5 cm into the table at 2 cm/s (≈ 50 N at 1000 N/m): the measured limit holds."""
    cfg = replace(HybridLawConfig(), measured_force_limit_n=20.0)
    arm = _table_arm(cfg)
    fz = []
    for k in range(150):
        z = max(TABLE_Z + 0.01 - 0.02 * 0.02 * (k + 1), TABLE_Z - 0.05)
        arm.step_control(HybridCommand(np.array([0.45, 0.0, z]), DOWN))
        fz.append(arm.wrench_tcp()[2])
    assert max(fz) < 20.0 * 1.1, fz
    assert fz[-1] == pytest.approx(20.0, abs=1.0)


def test_fixed_order_products_match_numpy() -> None:
    """The BLAS-free products the sim uses (same bits on every CPU) agree with numpy's to rounding."""
    from fp2.control.fixed_order import matmul, matvec, solve_spd

    rng = np.random.default_rng(3)
    a, b, x = rng.normal(size=(6, 7)), rng.normal(size=(7, 5)), rng.normal(size=7)
    np.testing.assert_allclose(matmul(a, b), a @ b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(matvec(a, x), a @ x, rtol=0, atol=1e-12)
    spd = a @ a.T + 0.1 * np.eye(6)
    rhs = rng.normal(size=(6, 3))
    np.testing.assert_allclose(solve_spd(spd, rhs), np.linalg.solve(spd, rhs), rtol=0, atol=1e-9)
    np.testing.assert_allclose(solve_spd(spd, rhs[:, 0]), np.linalg.solve(spd, rhs[:, 0]), rtol=0, atol=1e-9)
