"""Insert Peg's hole geometry (a chamfered bore built from boxes) and its scripted force-feedback expert.

:class:`HoleGeometry` is the bore in the block's frame (origin on the hole axis at the top face, z up): a
regular ``segments``-gon of apothem ``radius_m`` (the peg's radius + the radial clearance) from ``depth_m``
up to the chamfer, a conical chamfer of radial width ``chamfer_m`` at ``chamfer_angle_deg`` above the
horizontal, a flat top face around it and a floor. MuJoCo has no concave primitives, so each ring is
``segments`` boxes whose inner faces form the polygon (shared/notes/mujoco.md: a 10 mm peg enters a 32-box
hole at 0.05–0.2 mm clearance with stiff contacts); a square frame fills the block out to its edges.

The expert honours FP2's decomposition (:mod:`fp2_plugins.mujoco.regulation`): its reference motion is the
camera-only :class:`PegPlan` and everything that depends on the millimetres the cameras cannot see goes
through (Σ, S, Ŵ) from :class:`PegRegulator`, which reads only measurements, time and
:class:`PegVisibleWorld`.

:class:`PegPlan` (reference, from the visible world only): minimum-jerk to ``hover_m`` above the *nominal*
hole, a short settle, then straight down at ``descend_speed_mps`` to the nominal hole floor, and hold there;
the orientation keeps the peg axis vertical. Replayed with S = 0 in a world whose hole is a fraction of a
millimetre off it, the peg wedges on the chamfer, held off the axis by the stiff lateral impedance.

:class:`PegRegulator` (phases :data:`PHASES`): ``approach`` / ``descend`` in position mode (as the plan
moves) until the F/T reads touch-down; then Σ = TCP frame (z = peg axis into the hole), S = fx fy fz, and Ŵ
by the rim search of ``search``:

* ``"bounded"`` (the default): push for ``rim_wait_s``; on a flat rim the F/T torque averaged over the last
  ``rim_feel_s`` gives the direction away from the hole, and the peg slides the other way in force mode
  (Ŵ = ``slide_force_n`` towards it and ``slide_press_n`` down) for at most ``slide_travel_m`` of measured
  travel, then pushes and feels again (an unbounded latched slide slides past the hole).
* ``"linear"``: one linear law of the measured torque throughout the contact. The robot-on-environment
  torque about the TCP, τ = r × f with the support's centre r, gives r ∝ (τy, −τx); the lateral push is
  ``−torque_gain_n_per_nm · (τy, −τx)`` (optionally low-passed over ``torque_filter_s``, bounded by
  ``lateral_max_n``), the axial push ``press_n``: no phases, timers or latched directions.
* ``"reactive"``: a threshold on the centre of pressure r = (τy, −τx) / f_z: beyond ``slide_cop_m`` off the
  axis the peg is pressed lightly (``slide_press_n``) and pushed the other way (``slide_force_n``), else
  pushed along z with ``insert_force_n``.

``hold``: seated (deep and still), it keeps pushing (``hold_force_n``; ``press_n`` under the linear law).
With the default geometry the hidden offset lies inside the chamfer's capture, so the search runs only when
the reference itself is off by more than the capture (a learned RFM's error); with the earlier 1–2 mm offsets
beyond a 0.8 mm chamfer (``--set hole_offset_range_m=[0.001,0.002] --set chamfer_m=0.0008``) almost every
episode searched.

Why three laws (measured, docs/results.md, "Insert Peg's rim search and π_F"): all three insert (expert
SR over seeds 100–199: bounded 1.00, reactive 0.99, linear 0.96, with the earlier 1–2 mm offsets), and the
two memoryless ones were written so that π_F, which sees only the last 0.5 s of wrench and pose, would not
need the bounded search's timers and latched direction. They did not help it: with those offsets, oracle +
FP2 on insert_peg (25 worlds) reached up to 0.32 with the bounded law, 0.00–0.04 with the reactive one and
0.00–0.36 with the linear one (the upper figure trained on the expert's own labels). The bounded law stays
the default; the others are there to measure against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from fp2_plugins.mujoco.regulation import Measurement, Regulation

PHASES: tuple[str, ...] = ("approach", "descend", "insert", "search", "hold")
SEARCH_LAWS: tuple[str, ...] = ("bounded", "linear", "reactive")
DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])
"""TCP orientation with its z axis (the peg axis) pointing straight down, x along the base x."""
_FORCE_XYZ = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def _fmt(xs: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(x):.7g}" for x in xs)


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    return q


@dataclass(frozen=True)
class HoleGeometry:
    """The bore in the block frame (m): polygon apothem, depth, chamfer and ring sizes."""

    radius_m: float
    depth_m: float
    chamfer_m: float
    chamfer_angle_deg: float = 45.0
    segments: int = 24
    ring_wall_m: float = 0.005
    floor_m: float = 0.005
    block_half_size_m: float = 0.03

    def __post_init__(self) -> None:
        for name in ("radius_m", "depth_m", "chamfer_m", "ring_wall_m", "floor_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"HoleGeometry.{name}={getattr(self, name)}: expected > 0")
        if not 20.0 <= self.chamfer_angle_deg <= 70.0:
            raise ValueError(f"HoleGeometry.chamfer_angle_deg={self.chamfer_angle_deg}: expected 20..70")
        if self.segments < 12:
            raise ValueError(f"HoleGeometry.segments={self.segments}: expected >= 12 (a round bore)")
        if self.chamfer_depth_m >= self.depth_m:
            raise ValueError(
                f"HoleGeometry: the chamfer ({self.chamfer_depth_m:.4f} m) must be shallower than the hole"
            )
        if self.frame_inner_m <= self.mouth_radius_m or self.frame_inner_m >= self.block_half_size_m:
            raise ValueError(
                f"HoleGeometry: ring_wall_m={self.ring_wall_m} leaves no room for the block frame "
                f"(inner half-size {self.frame_inner_m:.4f} m must lie between the mouth radius "
                f"{self.mouth_radius_m:.4f} m and block_half_size_m={self.block_half_size_m})"
            )

    @property
    def chamfer_depth_m(self) -> float:
        return self.chamfer_m * math.tan(math.radians(self.chamfer_angle_deg))

    @property
    def mouth_radius_m(self) -> float:
        """Radius of the chamfer's top edge: a flat peg further off the axis than this rests on the rim."""
        return self.radius_m + self.chamfer_m

    @property
    def outer_radius_m(self) -> float:
        return self.radius_m + self.ring_wall_m

    @property
    def frame_inner_m(self) -> float:
        """Inner half-size of the square frame: its corners stay inside the ring's outer apothem."""
        return self.outer_radius_m / math.sqrt(2.0) - 2e-4

    @property
    def height_m(self) -> float:
        return self.depth_m + self.floor_m

    def geoms_xml(self, geom_attrs: str) -> str:
        """``<geom>`` elements of the block (its frame: z up, origin at the top of the hole axis)."""
        n, r, big_r = self.segments, self.radius_m, self.outer_radius_m
        hc, w = self.chamfer_depth_m, self.chamfer_m
        half_tan = math.tan(math.pi / n)
        out = []

        def box(
            size: tuple[float, ...] | list[float], pos: np.ndarray, rot: np.ndarray | None = None
        ) -> None:
            quat = "" if rot is None else f' quat="{_fmt(_quat(rot))}"'
            out.append(f'<geom type="box" size="{_fmt(size)}" pos="{_fmt(pos)}"{quat} {geom_attrs}/>')

        slope = np.array([w, hc]) / math.hypot(w, hc)  # along the chamfer face, (radial, z), outward-up
        into = np.array([slope[1], -slope[0]])  # face normal pointing into the material
        face_len = math.hypot(w, hc)
        thick = 0.5 * face_len
        for k in range(n):
            th = 2.0 * math.pi * k / n
            e_r = np.array([math.cos(th), math.sin(th), 0.0])
            e_t = np.array([-math.sin(th), math.cos(th), 0.0])
            rot = np.column_stack([e_r, e_t, [0.0, 0.0, 1.0]])
            tw = big_r * half_tan * 1.02  # tangential half-width: adjacent boxes overlap outside the bore
            wall_h = self.depth_m - hc
            box(((big_r - r) / 2, tw, wall_h / 2), e_r * (r + big_r) / 2 - [0, 0, hc + wall_h / 2], rot)
            # The rim box spans the full depth (overlapping the wall box): no thin slab carries the top face.
            half_d = self.depth_m / 2
            box(((big_r - r - w) / 2, tw, half_d), e_r * (r + w + big_r) / 2 - [0, 0, half_d], rot)
            mid = np.array([r + w / 2, -hc / 2]) + into * thick / 2
            x_ax = e_r * slope[0] + np.array([0, 0, slope[1]])
            z_ax = e_r * into[0] + np.array([0, 0, into[1]])
            rot_c = np.column_stack([x_ax, np.cross(z_ax, x_ax), z_ax])
            box((face_len / 2, (r + w) * half_tan * 1.05, thick / 2), e_r * mid[0] + [0, 0, mid[1]], rot_c)
        a, b, h = self.frame_inner_m, self.block_half_size_m, self.height_m
        for s in (1.0, -1.0):
            box((b, (b - a) / 2, h / 2), np.array([0, s * (a + b) / 2, -h / 2]))
            box(((b - a) / 2, a, h / 2), np.array([s * (a + b) / 2, 0, -h / 2]))
        box((a, a, self.floor_m / 2), np.array([0, 0, -self.depth_m - self.floor_m / 2]))
        return "".join(out)


@dataclass(frozen=True)
class PegExpertConfig:
    """Speeds, forces and thresholds of :class:`PegPlan` and :class:`PegRegulator` (SI units)."""

    approach_speed_mps: float = 0.07
    approach_min_s: float = 0.8
    hover_m: float = 0.008  # approach point above the nominal top face
    settle_s: float = 0.3  # the plan waits this long at the hover point
    descend_speed_mps: float = 0.015
    contact_force_n: float = 1.5  # F/T axial force that counts as touch-down
    insert_force_n: float = 12.0
    drop_m: float = 4e-4  # below the touch-down height: the peg has entered the chamfer
    rim_wait_s: float = 0.2  # pushing on a flat rim this long without dropping in → search
    rim_feel_s: float = 0.1  # the last part of the wait averages the F/T torque for the hole direction
    slide_force_n: float = 4.0  # lateral push towards the hole while sliding on the rim
    slide_press_n: float = 3.0  # axial push while sliding (light: the peg must slide, not stick)
    slide_travel_m: float = 0.0025  # a slide stops after this much measured lateral travel ...
    slide_max_s: float = 0.6  # ... or after this long
    min_torque_nm: float = 0.003  # weaker torques give no direction
    search: str = "bounded"  # "bounded": wait, feel, slide a bounded distance; "reactive": see PegRegulator
    slide_cop_m: float = 0.0015  # reactive: slide while the support's centre lies this far off the axis
    press_n: float = 4.0  # linear: the axial push, throughout the contact
    torque_gain_n_per_nm: float = 330.0  # linear: lateral push per N m of rim torque (away from the support)
    lateral_max_n: float = 5.0  # linear: bound on the lateral push
    torque_filter_s: float = 0.0  # linear: time constant of a first-order low-pass on the torque (0: none)
    hold_force_n: float = 8.0  # seated: keep pressing (x/y compliant)
    seat_speed_mps: float = 0.002  # seated: slower than this ...
    seat_s: float = 0.1  # ... for this long

    def __post_init__(self) -> None:
        if self.search not in SEARCH_LAWS:
            raise ValueError(f"PegExpertConfig.search={self.search!r}: expected one of {SEARCH_LAWS}")


@dataclass(frozen=True)
class PegVisibleWorld:
    """What the cameras show: the nominal hole (x, y) and top-face height, the hole depth (m), the start pose
    (7,) and the control period (s). None of the unobservable deviations."""

    hole_xy_m: tuple[float, float]
    top_z_m: float
    hole_depth_m: float
    start_pose: tuple[float, ...]
    dt_s: float


def _support_moment(m: Measurement) -> np.ndarray:
    """(τy, −τx) of the measured base-frame torque about the TCP: ∝ the support's centre (r = it / f_z)."""
    return np.array([float(m.wrench_base[4]), -float(m.wrench_base[3])])


def _min_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


class PegPlan:
    """The camera-only reference: ``pose(t_s)`` (7,) TCP pose at time ``t_s`` (see the module docstring)."""

    def __init__(self, config: PegExpertConfig, world: PegVisibleWorld) -> None:
        self.cfg = config
        self.start = np.asarray(world.start_pose, dtype=np.float64)[:3].copy()
        self.hover = np.array([*world.hole_xy_m, world.top_z_m + config.hover_m])
        dist = float(np.linalg.norm(self.hover - self.start))
        self.approach_s = max(config.approach_min_s, dist / config.approach_speed_mps)
        self.descend_start_s = self.approach_s + config.settle_s
        self.floor_z = world.top_z_m - world.hole_depth_m
        self.descend_s = (self.hover[2] - self.floor_z) / config.descend_speed_mps

    def position(self, t_s: float) -> np.ndarray:
        if t_s <= self.approach_s:
            return self.start + _min_jerk(t_s / self.approach_s) * (self.hover - self.start)
        down = min(max(t_s - self.descend_start_s, 0.0), self.descend_s) * self.cfg.descend_speed_mps
        return self.hover - np.array([0.0, 0.0, down])

    def pose(self, t_s: float) -> np.ndarray:
        return np.concatenate([self.position(t_s), DOWN_QUAT])


class PegRegulator:
    """Feedback-only (Σ, S, Ŵ) for Insert Peg: ``act(measurement, reference_pose)`` once per 50 Hz step.

    Built from :class:`PegVisibleWorld` alone; it reads measured pose, twist and wrench, never the hole's
    true position, height or friction."""

    def __init__(self, config: PegExpertConfig, world: PegVisibleWorld) -> None:
        self.cfg = config
        self.dt_s = float(world.dt_s)
        self.top_z = float(world.top_z_m)
        self.depth_m = float(world.hole_depth_m)
        self.descend_start_s = PegPlan(config, world).descend_start_s
        self.phase = 0
        self._t_s = 0.0  # time in the current phase
        self._z_touch = self.top_z
        self._entered = False
        self._slow_s = 0.0
        self._feel = np.zeros(2)  # summed support-centroid moments (τy, −τx) while pressing on the rim
        self._moment_lp = np.zeros(2)  # the linear law's low-passed (τy, −τx)
        self._slide_dir = np.zeros(2)
        self._slide_from = np.zeros(2)
        self._blind_slides = 0

    @property
    def phase_name(self) -> str:
        return PHASES[self.phase]

    def _enter(self, phase: int) -> None:
        self.phase = phase
        self._t_s = 0.0

    def act(self, m: Measurement, reference_pose: np.ndarray) -> Regulation:
        c = self.cfg
        self._t_s += self.dt_s
        pos = np.asarray(m.tcp_pose[:3], dtype=np.float64)
        fz = -float(m.wrench_base[2])  # robot-on-environment force pushing down (base z up)
        inside = pos[2] < self.top_z - 0.5 * self.depth_m  # slid in without a touch worth the name
        if self.phase in (0, 1):
            if self.phase == 0 and m.time_s >= self.descend_start_s:
                self._enter(1)
            # A peg that slides into the bore without a touch stays in position mode (it follows the plan
            # into the bore) until the floor or a wall pushes back: force mode into a void is a mode no
            # wrench or motion shows, so the demos' labels could not recover it.
            if fz > c.contact_force_n:
                self._z_touch = float(pos[2])
                self._entered = inside
                self._feel[:] = 0.0
                self._enter(2)
            else:
                return Regulation.position()
        if pos[2] < self._z_touch - c.drop_m:
            self._entered = True
        if c.search == "reactive":
            return self._react(m, fz, inside)
        if c.search == "linear":
            return self._linear(m, inside)
        if self.phase == 3:  # slide on the rim towards the hole, bounded by the measured travel
            travel = float(np.linalg.norm(pos[:2] - self._slide_from))
            if self._entered or travel >= c.slide_travel_m or self._t_s >= c.slide_max_s:
                self._z_touch = min(self._z_touch, float(pos[2]))
                self._feel[:] = 0.0
                self._enter(2)
            else:
                return self._push(c.slide_force_n * self._slide_dir, c.slide_press_n)
        if self.phase == 2:
            if not self._entered:
                if self._t_s > c.rim_wait_s - c.rim_feel_s:
                    self._feel += _support_moment(m)
                if self._t_s >= c.rim_wait_s:
                    return self._start_slide(m, pos)
            if self._still(m) and self._entered and inside:
                self._enter(4)
            else:
                return self._push(np.zeros(2), c.insert_force_n)
        return self._push(np.zeros(2), c.hold_force_n)

    def _still(self, m: Measurement) -> bool:
        """Count this step towards "seated": slower than ``seat_speed_mps`` along z for ``seat_s``."""
        slow = abs(float(m.tcp_twist[2])) < self.cfg.seat_speed_mps
        self._slow_s = self._slow_s + self.dt_s if slow else 0.0
        return self._slow_s >= self.cfg.seat_s

    def _linear(self, m: Measurement, inside: bool) -> Regulation:
        """Lateral push = −gain · (τy, −τx), bounded; axial push ``press_n``; a linear law of the torque."""
        c = self.cfg
        alpha = 1.0 if c.torque_filter_s <= 0 else min(1.0, self.dt_s / c.torque_filter_s)
        self._moment_lp = self._moment_lp + alpha * (_support_moment(m) - self._moment_lp)
        lateral = -c.torque_gain_n_per_nm * self._moment_lp
        norm = float(np.linalg.norm(lateral))
        if norm > c.lateral_max_n:
            lateral *= c.lateral_max_n / norm
        still = self._still(m)
        phase = 4 if (inside and still) or self.phase == 4 else (3 if norm > 1.0 else 2)
        if phase != self.phase:
            self._enter(phase)
        return self._push(lateral, c.press_n)

    def _react(self, m: Measurement, fz: float, inside: bool) -> Regulation:
        """The memoryless rim search: a function of this step's wrench (and of whether the peg is deep).

        The support's centre of pressure about the TCP is r = (τy, −τx) / f_z (see :meth:`_start_slide`);
        while the peg is pressed (f_z above touch-down) and r lies more than ``slide_cop_m`` off the peg
        axis — on the flat rim, or on one side of the chamfer — it is pushed the other way, towards the
        hole, with ``slide_force_n`` and pressed lightly (``slide_press_n``); otherwise it is pushed
        along the axis with ``insert_force_n``, x/y compliant. Crossing the hole flips r, so the push
        reverses by itself: no travel bound, no timer, nothing a learnt π_F must remember."""
        c = self.cfg
        if self.phase == 4:
            return self._push(np.zeros(2), c.hold_force_n)
        if self._still(m) and inside:
            self._enter(4)
            return self._push(np.zeros(2), c.hold_force_n)
        if not inside and fz > c.contact_force_n:
            cop = _support_moment(m) / fz
            dist = float(np.linalg.norm(cop))
            if dist > c.slide_cop_m:
                if self.phase != 3:
                    self._enter(3)
                return self._push(-c.slide_force_n * cop / dist, c.slide_press_n)
        if self.phase != 2:
            self._enter(2)
        return self._push(np.zeros(2), c.insert_force_n)

    def _push(self, lateral_base_n: np.ndarray, down_n: float) -> Regulation:
        """Σ = TCP frame, S = fx fy fz, Ŵ = ``down_n`` along the peg axis + a lateral base-frame (x, y) force.

        The peg is held vertical (:data:`DOWN_QUAT`: TCP x = base x, TCP y = −base y, TCP z = −base z)."""
        wrench = np.array([lateral_base_n[0], -lateral_base_n[1], down_n, 0.0, 0.0, 0.0])
        return Regulation(np.eye(3), _FORCE_XYZ.copy(), wrench)

    def _start_slide(self, m: Measurement, pos: np.ndarray) -> Regulation:
        """The peg sits on the flat rim: slide towards the hole; the averaged F/T torque points away from it.

        The rim pushes up on the peg's face where it overlaps the rim. The robot-on-environment torque about
        the TCP is τ = r × f with f = (0, 0, −F) at the support's centroid r, so r ∝ (τy, −τx): the hole lies
        the other way. Without a readable torque the slide goes round the touch-down point."""
        c = self.cfg
        n = float(np.linalg.norm(self._feel))
        steps = max(1, round(c.rim_feel_s / self.dt_s))
        if n / steps >= c.min_torque_nm:
            self._slide_dir = -self._feel / n
        else:
            a = 0.5 * math.pi * self._blind_slides
            self._blind_slides += 1
            self._slide_dir = np.array([math.cos(a), math.sin(a)])
        self._slide_from = pos[:2].copy()
        self._enter(3)
        return self._push(c.slide_force_n * self._slide_dir, c.slide_press_n)
