"""The 1 kHz hybrid force-position control law (robot-agnostic, NumPy; compiled with Numba when installed).

Frames and signs
----------------
* Base frame: the robot base; every pose, twist, Jacobian and measured wrench the law receives is in it.
* Interaction frame Σ: a rotation *relative to the TCP frame* (``sigma_rel``, (3, 3)); in the base frame
  ``R_Σ = R_tcp @ sigma_rel``. Selection ``S`` (6,) and desired wrench ``Ŵ`` (6,) are expressed in Σ:
  entries 0..2 are forces along Σ's x/y/z (N), 3..5 torques about them (N m), all about the TCP.
* Wrenches are **robot-on-environment**: ``Ŵ`` is what the robot should apply to the world, the measured
  wrench is what it applies (a tool pressing down on a table reads ``f_z < 0`` in a z-up base frame).
  Newton's third law makes the end-effector force command simply ``F = +Ŵ``.

Law (in Σ, per axis ``i``)
--------------------------
* position axis (``S_i = 0``): ``F_i = Kp_i e_i + Kd_i (v_ref,i − v_i)``; ``e`` = position error (m) and
  rotation-vector error (rad) from the current TCP pose to the reference.
* force axis (``S_i = 1``):
  ``F_i = Ŵ_i + Kf_i (Ŵ_i − W_i) + I_i − Df_i v_i − Ds_i·max(|v_i| − v_max,i, 0)·sign(v_i)``
  with ``I_i += Ki_i (Ŵ_i − W_i) dt`` clamped to ``±integral_limit_i`` and frozen while ``|v_i| > v_max,i``
  (searching for contact: nothing to regulate yet, so no wind-up); the integral decays (time constant
  ``integral_decay_s``) while the axis is in position mode. The last term only acts above the search
  speed and stops a force axis from running away when contact is lost.
* limits: ``Ŵ`` and ``F`` are clipped per axis and by force/torque norm (``max_*_norm``, and never above the
  measured limit ``L``); once the measured force (torque) norm exceeds ``L`` the command's norm is capped at
  ``L² / |W|``: in steady contact (W ≈ F) the measured norm settles at ``L``; an impact makes the arm yield.
* joint torques: ``τ = Jᵀ R F + (I − Jᵀ Λ J M⁻¹) τ₀ + bias`` with ``R = blockdiag(R_Σ, R_Σ)``,
  ``Λ = (J M⁻¹ Jᵀ + λI)⁻¹`` (damped), the posture torque ``τ₀ = Kn (q_posture − q) − Dn q̇`` projected into
  the dynamically consistent null space, and ``bias`` the Coriolis + gravity torques.

Gains are physical (N/m, N s/m, N m/rad, …), so with ``S = 0`` this is a Cartesian impedance whose static
deflection under an external force ``f`` is ``f / Kp``. ``Λ`` enters through the null-space projector, which
keeps posture torques from disturbing the TCP.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fp2.control.frames import quat_normalize

NUMBA_ENV = "FP2_NUMBA"
"""Set ``FP2_NUMBA=0`` to run the law's kernel as plain NumPy even when Numba is installed."""

Vec6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class HybridLawConfig:
    """Gains and limits of :class:`HybridForcePositionLaw`; 6-tuples are per axis of Σ (3 force, 3 torque)."""

    stiffness: Vec6 = (1000.0, 1000.0, 1000.0, 60.0, 60.0, 60.0)  # N/m, N m/rad
    damping: Vec6 = (90.0, 90.0, 90.0, 3.0, 3.0, 3.0)  # N s/m, N m s/rad
    force_p_gain: Vec6 = (0.2, 0.2, 0.2, 0.2, 0.2, 0.2)  # Kf, dimensionless
    force_i_gain: Vec6 = (8.0, 8.0, 8.0, 8.0, 8.0, 8.0)  # Ki, 1/s
    integral_limit: Vec6 = (20.0, 20.0, 20.0, 2.0, 2.0, 2.0)  # |I| bound, N and N m
    integral_decay_s: float = 0.05  # time constant of the integral's decay on position axes (0: reset)
    force_damping: Vec6 = (40.0, 40.0, 40.0, 1.0, 1.0, 1.0)  # Df, N s/m, N m s/rad
    max_search_velocity: Vec6 = (0.03, 0.03, 0.03, 0.3, 0.3, 0.3)  # m/s, rad/s on force axes
    search_damping: Vec6 = (1000.0, 1000.0, 1000.0, 5.0, 5.0, 5.0)  # extra damping above the search speed
    max_wrench: Vec6 = (60.0, 60.0, 60.0, 8.0, 8.0, 8.0)  # per-axis bound on Ŵ and on F, N and N m
    max_force_norm_n: float = 80.0
    max_torque_norm_nm: float = 10.0
    measured_force_limit_n: float = 80.0  # caps the commanded force; beyond it the command backs off
    measured_torque_limit_nm: float = 10.0
    posture_stiffness: float = 10.0  # Kn, N m/rad on every joint
    posture_damping: float = 1.0  # Dn, N m s/rad
    inertia_damping: float = 1e-3  # λ in Λ = (J M⁻¹ Jᵀ + λI)⁻¹, 1/kg

    def __post_init__(self) -> None:
        for name in (
            "stiffness",
            "damping",
            "force_p_gain",
            "force_i_gain",
            "integral_limit",
            "force_damping",
            "max_search_velocity",
            "search_damping",
            "max_wrench",
        ):
            v = getattr(self, name)
            if len(v) != 6 or any(not math.isfinite(x) or x < 0 for x in v):
                raise ValueError(f"HybridLawConfig.{name}={v}: expected 6 finite numbers >= 0")
        for name in (
            "max_force_norm_n",
            "max_torque_norm_nm",
            "measured_force_limit_n",
            "measured_torque_limit_nm",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"HybridLawConfig.{name}={getattr(self, name)}: expected > 0")
        if self.integral_decay_s < 0 or self.inertia_damping < 0:
            raise ValueError("HybridLawConfig: integral_decay_s and inertia_damping must be >= 0")


class ArmState:
    """What the law reads each tick; the robot fills these arrays in place (no allocation per tick).

    Attributes (n = number of joints):
        q, dq: (n,) joint positions (rad) and velocities (rad/s).
        tcp_pos: (3,) TCP position (m, base frame). tcp_quat: (4,) wxyz. tcp_rot: (3, 3), TCP → base.
        jac: (6, n) TCP Jacobian in the base frame, rows (linear; angular).
        jac_minv: (6, n) ``J M⁻¹`` (use :func:`jac_minv_from_mass` when the robot gives ``M``).
        bias: (n,) Coriolis + gravity torques (N m) the law adds.
        wrench_base: (6,) measured robot-on-environment wrench about the TCP, base frame (N, N m).
    """

    def __init__(self, n_joints: int) -> None:
        n = int(n_joints)
        if n < 6:
            raise ValueError(f"n_joints={n_joints}: a 6-D task needs at least 6 joints")
        self.n = n
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.tcp_pos = np.zeros(3)
        self.tcp_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.tcp_rot = np.eye(3)
        self.jac = np.zeros((6, n))
        self.jac_minv = np.zeros((6, n))
        self.bias = np.zeros(n)
        self.wrench_base = np.zeros(6)


def jac_minv_from_mass(jac: np.ndarray, mass_matrix: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``J M⁻¹`` (6, n) from the joint-space mass matrix (n, n) by a solve (M is symmetric)."""
    res = np.linalg.solve(mass_matrix, jac.T).T
    if out is not None:
        out[...] = res
        return out
    return res


class HybridCommand:
    """One hybrid force-position command; validated once when set, read by every tick until the next.

    Attributes:
        pos_ref: (3,) reference TCP position (m, base). quat_ref: (4,) reference orientation wxyz (unit).
        twist_ref: (6,) reference TCP twist (m/s; rad/s, base frame), feed-forward for the damping term.
        sigma_rel: (3, 3) interaction frame Σ relative to the TCP frame.
        selection: (6,) 1.0 = force/torque axis, 0.0 = position axis (in Σ).
        wrench_des: (6,) desired robot-on-environment wrench in Σ (N, N m).
    """

    __slots__ = ("pos_ref", "quat_ref", "selection", "sigma_rel", "twist_ref", "wrench_des")

    def __init__(
        self,
        pos_ref: np.ndarray,
        quat_ref: np.ndarray,
        *,
        twist_ref: np.ndarray | None = None,
        sigma_rel: np.ndarray | None = None,
        selection: np.ndarray | None = None,
        wrench_des: np.ndarray | None = None,
    ) -> None:
        self.pos_ref = _vec(pos_ref, 3, "pos_ref")
        self.quat_ref = quat_normalize(np.asarray(quat_ref, dtype=np.float64))
        self.twist_ref = np.zeros(6) if twist_ref is None else _vec(twist_ref, 6, "twist_ref")
        self.sigma_rel = np.eye(3) if sigma_rel is None else _rotation(sigma_rel, "sigma_rel")
        if selection is None:
            self.selection = np.zeros(6)
        else:
            s = _vec(selection, 6, "selection")
            self.selection = (s >= 0.5).astype(np.float64)
        self.wrench_des = np.zeros(6) if wrench_des is None else _vec(wrench_des, 6, "wrench_des")

    @classmethod
    def hold(cls, pos: np.ndarray, quat: np.ndarray) -> HybridCommand:
        """Pure impedance at a pose (S = 0, Ŵ = 0)."""
        return cls(pos, quat)


def _vec(x: np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=np.float64).reshape(-1) if np.ndim(x) <= 1 else np.asarray(x)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected ({n},) finite numbers, got shape {np.shape(x)} {np.asarray(x)}")
    return a


def _rotation(r: np.ndarray, name: str) -> np.ndarray:
    r = np.array(r, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got shape {r.shape}")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise ValueError(f"{name}: not a proper rotation (RᵀR ≠ I or det < 0): {r.tolist()}")
    return r


def _law_kernel(
    q: np.ndarray,
    dq: np.ndarray,
    tcp_pos: np.ndarray,
    tcp_quat: np.ndarray,
    tcp_rot: np.ndarray,
    jac: np.ndarray,
    jac_minv: np.ndarray,
    bias: np.ndarray,
    wrench_base: np.ndarray,
    pos_ref: np.ndarray,
    quat_ref: np.ndarray,
    twist_ref: np.ndarray,
    sigma_rel: np.ndarray,
    sel: np.ndarray,
    wrench_des: np.ndarray,
    gains: np.ndarray,
    scalars: np.ndarray,
    posture: np.ndarray,
    integral: np.ndarray,
    task_wrench_base: np.ndarray,
    tau: np.ndarray,
) -> None:
    """One tick. ``gains`` (9, 6) rows: Kp, Kd, Kf, Ki·dt, Df, v_max, Ds, integral_limit, max_wrench;
    ``scalars``: max |f|, max |t|, measured |f| limit, measured |t| limit, integral decay per tick, λ, Kn, Dn.
    Writes ``integral`` (6,), ``task_wrench_base`` (6,) and ``tau`` (n,) in place."""
    # Every product below is an explicit loop, not BLAS: OpenBLAS picks its kernels by CPU (measured: the
    # same expert episodes end differently under its Sandybridge and Haswell kernels), and a fixed summation
    # order makes the law give the same bits on every x86-64 machine, compiled (no fastmath) or not.
    n = q.shape[0]
    sb = np.zeros((3, 3))  # Σ → base: tcp_rot @ sigma_rel
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += tcp_rot[i, k] * sigma_rel[k, j]
            sb[i, j] = acc
    # Stack base-frame 3-vectors as rows and rotate them into Σ with one product: rows @ sb = (sbᵀ x)ᵀ.
    rows = np.empty((8, 3))
    rows[0] = pos_ref - tcp_pos
    # Rotation-vector error from q_cur to q_ref: log(q_ref ⊗ conj(q_cur)), shortest way.
    rw, rx, ry, rz = quat_ref[0], quat_ref[1], quat_ref[2], quat_ref[3]
    cw, cx, cy, cz = tcp_quat[0], tcp_quat[1], tcp_quat[2], tcp_quat[3]
    ew = rw * cw + rx * cx + ry * cy + rz * cz
    ex = -rw * cx + cw * rx - (ry * cz - rz * cy)
    ey = -rw * cy + cw * ry - (rz * cx - rx * cz)
    ez = -rw * cz + cw * rz - (rx * cy - ry * cx)
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    k = 2.0 * math.atan2(s, ew) / s if s > 1e-12 else 2.0
    rows[1, 0] = ex * k
    rows[1, 1] = ey * k
    rows[1, 2] = ez * k
    for i in range(6):  # measured twist J q̇
        acc = 0.0
        for j in range(n):
            acc += jac[i, j] * dq[j]
        rows[2 + i // 3, i % 3] = acc
    rows[4:6] = twist_ref.reshape(2, 3)
    rows[6:8] = wrench_base.reshape(2, 3)
    y = np.zeros(24)  # (rows @ sb) flattened
    for r in range(8):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += rows[r, k] * sb[k, c]
            y[3 * r + c] = acc
    e_s = y[0:6]
    v_s = y[6:12]
    vref_s = y[12:18]
    w_s = y[18:24]

    kp, kd, kf, ki_dt, df, vmax, ds, ilim, wmax = (
        gains[0],
        gains[1],
        gains[2],
        gains[3],
        gains[4],
        gains[5],
        gains[6],
        gains[7],
        gains[8],
    )
    w_des = np.minimum(np.maximum(wrench_des, -wmax), wmax)
    fn = math.sqrt(w_des[0] ** 2 + w_des[1] ** 2 + w_des[2] ** 2)
    tn = math.sqrt(w_des[3] ** 2 + w_des[4] ** 2 + w_des[5] ** 2)
    if fn > scalars[0] or tn > scalars[1]:
        w_des = w_des.copy()
        if fn > scalars[0]:
            w_des[0:3] *= scalars[0] / fn
        if tn > scalars[1]:
            w_des[3:6] *= scalars[1] / tn
    err = w_des - w_s
    on = sel > 0.5
    excess = np.maximum(np.abs(v_s) - vmax, 0.0) * np.sign(v_s)
    # Conditional integration: an axis moving at search speed has no contact to regulate yet (anti-windup).
    grow = np.where(excess == 0.0, ki_dt * err, 0.0)
    integral[:] = np.where(on, np.minimum(np.maximum(integral + grow, -ilim), ilim), integral * scalars[4])
    f_force = w_des + kf * err + integral - df * v_s - ds * excess
    f_pos = kp * e_s + kd * (vref_s - v_s)
    f = np.where(on, f_force, f_pos)
    f = np.minimum(np.maximum(f, -wmax), wmax)
    # Norm caps: the command limit, the measured limit, and — once the measured wrench exceeds its limit L —
    # L² / |W|, so that in steady contact (W ≈ F) the measured norm settles at L; impacts make the arm yield.
    fc = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
    tc = math.sqrt(f[3] ** 2 + f[4] ** 2 + f[5] ** 2)
    fm = math.sqrt(w_s[0] ** 2 + w_s[1] ** 2 + w_s[2] ** 2)
    tm = math.sqrt(w_s[3] ** 2 + w_s[4] ** 2 + w_s[5] ** 2)
    f_cap = min(scalars[0], scalars[2], scalars[2] * scalars[2] / fm if fm > scalars[2] else scalars[2])
    t_cap = min(scalars[1], scalars[3], scalars[3] * scalars[3] / tm if tm > scalars[3] else scalars[3])
    if fc > f_cap:
        f[0:3] *= f_cap / fc
    if tc > t_cap:
        f[3:6] *= t_cap / tc
    for b in range(2):  # back to the base frame: sb @ f
        for i in range(3):
            acc = 0.0
            for k in range(3):
                acc += sb[i, k] * f[3 * b + k]
            task_wrench_base[3 * b + i] = acc
    # Null-space posture torque, projected with the dynamically consistent projector.
    tau0 = scalars[6] * (posture - q) - scalars[7] * dq
    # h = Λ J M⁻¹ τ0 with Λ⁻¹ = J M⁻¹ Jᵀ + λ I (symmetric positive definite): a Cholesky solve.
    chol = np.zeros((6, 6))
    h = np.zeros(6)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += jac_minv[i, j] * tau0[j]
        h[i] = acc
        for j in range(i + 1):
            acc = scalars[5] if i == j else 0.0
            for k in range(n):
                acc += jac_minv[i, k] * jac[j, k]
            for k in range(j):
                acc -= chol[i, k] * chol[j, k]
            chol[i, j] = math.sqrt(acc) if i == j else acc / chol[j, j]
    for i in range(6):  # forward: L u = rhs
        acc = h[i]
        for k in range(i):
            acc -= chol[i, k] * h[k]
        h[i] = acc / chol[i, i]
    for i in range(5, -1, -1):  # backward: Lᵀ h = u
        acc = h[i]
        for k in range(i + 1, 6):
            acc -= chol[k, i] * h[k]
        h[i] = acc / chol[i, i]
    for j in range(n):  # τ = Jᵀ (F − h) + τ0 + bias
        acc = 0.0
        for i in range(6):
            acc += jac[i, j] * (task_wrench_base[i] - h[i])
        tau[j] = acc + tau0[j] + bias[j]


def using_numba() -> bool:
    """Whether per-tick kernels are compiled: Numba is installed and ``FP2_NUMBA`` is not ``0``."""
    disabled = os.environ.get(NUMBA_ENV, "1").strip().lower() in ("0", "false", "no")
    return not disabled and importlib.util.find_spec("numba") is not None


@functools.cache
def compile_kernel(kernel: Callable[..., None]) -> Callable[..., None]:
    """``kernel`` compiled with Numba (cached on disk) when :func:`using_numba`, else ``kernel`` itself.

    Kernels are written so that both run the same source (small NumPy expressions and scalar maths); Numba
    makes the law ~8x faster. It is imported here, on first use, so importing :mod:`fp2.control` stays cheap.
    """
    if not using_numba():
        return kernel
    import numba

    compiled: Any = numba.njit(cache=True, nogil=True)(kernel)
    return compiled


class HybridForcePositionLaw:
    """The per-tick law. ``compute(state, command)`` returns joint torques (n,); it keeps the force integral.

    Example::

        law = HybridForcePositionLaw(HybridLawConfig(), n_joints=7, dt_s=1e-3)
        law.set_posture(q_home)
        # push 10 N along the tool axis (Σ = TCP frame, whose z points out of the tool), rest impedance:
        cmd = HybridCommand(p, quat, selection=[0, 0, 1, 0, 0, 0], wrench_des=[0, 0, 10, 0, 0, 0])
        tau = law.compute(state, cmd)   # state: ArmState filled by the robot
    """

    def __init__(self, config: HybridLawConfig, n_joints: int, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s={dt_s}: expected > 0")
        self.config = config
        self.n = int(n_joints)
        self.dt_s = float(dt_s)
        c = config
        self._gains = np.zeros((9, 6))
        self._gains[0] = c.stiffness
        self._gains[1] = c.damping
        self._gains[2] = c.force_p_gain
        self._gains[3] = np.asarray(c.force_i_gain) * dt_s
        self._gains[4] = c.force_damping
        self._gains[5] = c.max_search_velocity
        self._gains[6] = c.search_damping
        self._gains[7] = c.integral_limit
        self._gains[8] = c.max_wrench
        decay = math.exp(-dt_s / c.integral_decay_s) if c.integral_decay_s > 0 else 0.0
        self._scalars = np.array(
            [
                c.max_force_norm_n,
                c.max_torque_norm_nm,
                c.measured_force_limit_n,
                c.measured_torque_limit_nm,
                decay,
                c.inertia_damping,
                c.posture_stiffness,
                c.posture_damping,
            ]
        )
        self.posture = np.zeros(self.n)
        self.integral = np.zeros(6)
        """(6,) force-integral term in Σ (N, N m), already multiplied by Ki."""
        self.task_wrench_base = np.zeros(6)
        """(6,) last commanded end-effector wrench in the base frame (N, N m), before mapping to joints."""
        self._tau = np.zeros(self.n)
        self._kernel = compile_kernel(_law_kernel)

    def set_posture(self, q_posture: np.ndarray) -> None:
        """Joint posture (n,) the null-space torque pulls towards."""
        self.posture[:] = _vec(q_posture, self.n, "q_posture")

    def reset(self) -> None:
        """Forget the force integral (call on episode reset)."""
        self.integral[:] = 0.0
        self.task_wrench_base[:] = 0.0

    def compute(self, state: ArmState, command: HybridCommand) -> np.ndarray:
        """Joint torques (n,) N m for this tick; the returned array is reused by the next call."""
        if state.n != self.n:
            raise ValueError(f"state has {state.n} joints; the law was built for {self.n}")
        self._kernel(
            state.q,
            state.dq,
            state.tcp_pos,
            state.tcp_quat,
            state.tcp_rot,
            state.jac,
            state.jac_minv,
            state.bias,
            state.wrench_base,
            command.pos_ref,
            command.quat_ref,
            command.twist_ref,
            command.sigma_rel,
            command.selection,
            command.wrench_des,
            self._gains,
            self._scalars,
            self.posture,
            self.integral,
            self.task_wrench_base,
            self._tau,
        )
        return self._tau
