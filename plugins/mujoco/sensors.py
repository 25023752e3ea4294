"""Flange F/T processing: MuJoCo's raw force/torque sensor pair → the robot-on-environment wrench at the TCP.

What MuJoCo reports: ``ft_force`` / ``ft_torque`` on ``ft_site`` give the wrench that the parent (``link7``)
applies to the child subtree (sensor disc + tool + fingers), about the site origin, in the site frame
(a hanging tool of mass m reads ``+m g`` upwards).

What FP2 publishes (``wrench_base`` / ``wrench_tcp``): the wrench the **robot applies to the environment**
through the tool, about the **TCP point**, in N and N m, with the tool's weight removed (and optionally its
linear inertial force), low-pass filtered (first order, ``cutoff_hz``). A tool resting on nothing reads
≈ 0; pressing down on a table with 10 N reads ``f_z ≈ −10`` in the base frame (z up) and ``f_z ≈ +10`` in
a TCP frame whose z points out of the tool into the table.

Derivation (tool subtree with mass m, CoM c, sensor site s, TCP t, base-frame vectors, g = (0, 0, −9.81)):
``F_arm→tool + m g + F_env→tool = m a_c``  ⇒  ``F_robot→env = −F_env→tool = F_arm→tool + m g − m a_c``;
torques about s likewise with ``(c − s) × (m g − m a_c)``, then moved to t: ``T_t = T_s + (s − t) × F``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from fp2.control.law import compile_kernel
from fp2_plugins.mujoco.arm import ArmIndices


@dataclass(frozen=True)
class FTConfig:
    """F/T processing settings."""

    cutoff_hz: float = 30.0  # first-order low-pass; <= 0 disables filtering
    compensate_gravity: bool = True
    compensate_inertia: bool = True  # subtract m·a of the tool's CoM (linear part; rotational is negligible)

    def __post_init__(self) -> None:
        if not math.isfinite(self.cutoff_hz):
            raise ValueError(f"FTConfig.cutoff_hz={self.cutoff_hz}: expected a finite number")


def _ft_kernel(
    f_site: np.ndarray,
    t_site: np.ndarray,
    r_site: np.ndarray,
    p_site: np.ndarray,
    com: np.ndarray,
    proper_acc: np.ndarray,
    gravity: np.ndarray,
    mass_kg: float,
    gravity_on: bool,
    inertia_on: bool,
    p_tcp: np.ndarray,
    r_tcp: np.ndarray,
    alpha: float,
    raw_base: np.ndarray,
    filt_base: np.ndarray,
    filt_tcp: np.ndarray,
) -> None:
    """Writes the (6,) outputs. ``proper_acc`` (3,) is MuJoCo's ``a − g`` of the tool CoM (base frame)."""
    # The load the tool's own mass adds to the sensor: m g (weight) − m a (inertia).
    gx, gy, gz = 0.0, 0.0, 0.0
    if gravity_on:
        gx, gy, gz = mass_kg * gravity[0], mass_kg * gravity[1], mass_kg * gravity[2]
    if inertia_on:
        gx -= mass_kg * (proper_acc[0] + gravity[0])
        gy -= mass_kg * (proper_acc[1] + gravity[1])
        gz -= mass_kg * (proper_acc[2] + gravity[2])
    # Products as explicit loops (no BLAS: its kernels, and so the bits, differ between CPUs; see the law).
    f = np.zeros(3)
    t = np.zeros(3)
    for i in range(3):
        af, at = 0.0, 0.0
        for k in range(3):
            af += r_site[i, k] * f_site[k]
            at += r_site[i, k] * t_site[k]
        f[i], t[i] = af, at
    f[0] += gx
    f[1] += gy
    f[2] += gz
    cx, cy, cz = com[0] - p_site[0], com[1] - p_site[1], com[2] - p_site[2]
    t[0] += cy * gz - cz * gy
    t[1] += cz * gx - cx * gz
    t[2] += cx * gy - cy * gx
    dx, dy, dz = p_site[0] - p_tcp[0], p_site[1] - p_tcp[1], p_site[2] - p_tcp[2]
    t[0] += dy * f[2] - dz * f[1]
    t[1] += dz * f[0] - dx * f[2]
    t[2] += dx * f[1] - dy * f[0]
    raw_base[0:3] = f
    raw_base[3:6] = t
    filt_base += alpha * (raw_base - filt_base)
    for b in range(2):
        for i in range(3):
            acc = 0.0
            for k in range(3):
                acc += r_tcp[k, i] * filt_base[3 * b + k]
            filt_tcp[3 * b + i] = acc


_BODY = int(mujoco.mjtObj.mjOBJ_BODY)


class FTProcessor:
    """Turns the raw sensor into filtered robot-on-environment wrenches; call :meth:`update` after each step.

    Attributes (all (6,), force N then torque N m, about the TCP):
        wrench_base: filtered, base frame. wrench_tcp: filtered, TCP frame. raw_base: unfiltered, base frame.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, idx: ArmIndices, config: FTConfig) -> None:
        self.config = config
        self.model = model
        self.data = data
        self.idx = idx
        dt = float(model.opt.timestep)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.cutoff_hz * dt) if config.cutoff_hz > 0 else 1.0
        self.tool_mass_kg = float(model.body_subtreemass[idx.mount_body])
        self._gravity = np.asarray(model.opt.gravity, dtype=np.float64).copy()
        # Views into MjData (their memory is fixed for the data's lifetime).
        self._f = data.sensordata[idx.ft_force_adr : idx.ft_force_adr + 3]
        self._t = data.sensordata[idx.ft_torque_adr : idx.ft_torque_adr + 3]
        self._r_site = data.site_xmat[idx.ft_site].reshape(3, 3)
        self._p_site = data.site_xpos[idx.ft_site]
        self._com = data.subtree_com[idx.mount_body]
        self._p_tcp = data.site_xpos[idx.tcp_site]
        self._r_tcp = data.site_xmat[idx.tcp_site].reshape(3, 3)
        self._acc6 = np.zeros(6)
        self._acc_lin = self._acc6[3:6]
        self.raw_base = np.zeros(6)
        self.wrench_base = np.zeros(6)
        self.wrench_tcp = np.zeros(6)
        self._kernel = compile_kernel(_ft_kernel)

    def feature_info(self, frame: str = "tcp", rate_hz: float | None = None) -> dict[str, object]:
        """Metadata for a recorded wrench feature (datasets must state frame, units, sign, processing)."""
        if frame not in ("tcp", "base"):
            raise ValueError(f"frame={frame!r}: expected 'tcp' or 'base'")
        c = self.config
        return {
            "names": ["fx", "fy", "fz", "tx", "ty", "tz"],
            "units": ["N", "N", "N", "N m", "N m", "N m"],
            "frame": frame,
            "reference_point": "tcp",
            "convention": "robot_on_environment",
            "gravity_compensated": c.compensate_gravity,
            "inertia_compensated": c.compensate_inertia,
            "filter": f"first-order low-pass {c.cutoff_hz:g} Hz" if c.cutoff_hz > 0 else "none",
            "rate_hz": rate_hz if rate_hz is not None else 1.0 / float(self.model.opt.timestep),
        }

    def reset(self) -> None:
        """Re-seed the filter from the current raw reading, so an episode starts without a transient."""
        self.wrench_base[:] = 0.0
        self._process(alpha=1.0)

    def update(self) -> None:
        """Process the sensor values of the step just taken (force sensors are computed in ``mj_step2``)."""
        self._process(self.alpha)

    def _process(self, alpha: float) -> None:
        if self.config.compensate_inertia:
            # Linear acceleration of the tool's CoM (cacc is filled because the model has F/T sensors).
            mujoco.mj_objectAcceleration(self.model, self.data, _BODY, self.idx.mount_body, self._acc6, 0)
        self._kernel(
            self._f,
            self._t,
            self._r_site,
            self._p_site,
            self._com,
            self._acc_lin,
            self._gravity,
            self.tool_mass_kg,
            self.config.compensate_gravity,
            self.config.compensate_inertia,
            self._p_tcp,
            self._r_tcp,
            alpha,
            self.raw_base,
            self.wrench_base,
            self.wrench_tcp,
        )
