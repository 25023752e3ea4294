"""Flip Box geometry, its scripted expert (a force-feedback teleoperator) and the per-episode outcome record.

Geometry (world frame, z up; the flip turns the box about +y). The box lies flat with its far (+x) face
against a low fixed stop and pivots about the stop's near top edge ``P`` (height ``c`` above the table). Its
pose is the tilt ``θ`` (0 flat, 90° standing on its former far face); a material point ``r`` (relative to
``P`` at θ = 0) sits at ``P + R_y(θ) r``. The tool pushes the near (−x) face at height ``h`` above the box's
bottom along that face's inward normal ``n(θ) = R_y(θ) x̂`` (from +x to −z as the box turns); the lever about
``P`` is ``h − c`` and the quasi-static push that balances gravity is
``m g ((L/2) cos θ − (H/2 − c) sin θ) / (h − c)``, which vanishes at the tipping angle
``θ* = atan((L/2) / (H/2 − c))``; beyond it the box falls onto its side by itself.

The expert honours FP2's decomposition (:mod:`fp2_plugins.mujoco.regulation`): its reference motion is
:class:`FlipPlan`, a function of :class:`FlipVisibleWorld` (nominal box, stop and pivot, mass class, start
pose) and time only; everything that depends on the millimetres and grams the cameras cannot see goes
through (Σ, S, Ŵ) from :class:`FlipRegulator`, which reads only measurements, time and the visible world.

:class:`FlipPlan` (reference): minimum-jerk to a stand-off before the nominal contact point and a wait; the
touch along the push direction to ``touch_overshoot_m`` past the nominal face and a short wait; then the
nominal contact point's arc round the *nominal* pivot at a planned, time-indexed tilt θ_plan(t) (rate up to
``rate_target_radps``, slowing to ``ease_rate_frac`` of it towards the tipping angle), ``lead_m`` up the
face, the tool turning by ``tool_turn_fraction`` of θ_plan; past the release angle, back off along the
normal. The reference does not read the box's tilt: the regulation-bound rollout replays it recorded in
another world, so the regulator makes every world's box follow the same θ_plan(t) instead.

:class:`FlipRegulator` (phases :data:`PHASES`):

* ``approach`` — position mode.
* ``touch`` — position mode until the measured force along the push direction exceeds ``touch_force_n``.
* ``push`` — hybrid: Σ z = the contact normal at the box's tilt *estimated from the measured tip* round
  the nominal pivot (it turns with the box, from +x to nearly −z), S = {fz}, Ŵ_z = the quasi-static force
  × ``force_margin`` plus a correction that tracks θ_plan(t) (``tilt_gain_n_per_rad``, ``rate_gain_n_s``),
  and never less than the measured tangential pull / ``friction_safe`` (the tangential axis is in position
  mode on the planned arc: where the box lags or leads, the arm pulls the tip along the face, and the tip
  must stick, not slide off over the edge). Between the touch and the planned push it holds the face with
  ``hold_fraction`` of the quasi-static force (firm, but too weak to turn the box), and in position mode
  whenever the tip has bounced off the face (the reference, past the face, brings it back).
* ``ease`` — from just before the nominal tipping angle: a light normal force ``ease_force_n``, so that
  the box is carried over its tipping angle without being thrown.
* ``retract`` — position mode as the plan backs off along the normal; the box falls the last few degrees
  onto its side by itself and stands (it rocks back flat, or over onto its top, only if it lands fast or is
  pushed on).

Alternatives (issue 11): the old expert anchored the reference on the measured TCP and its tilt rate
— not a camera-only reference; with the tangential axis a force axis the issue measured 0/20.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fp2.control.frames import axis_angle_to_quat, mat_to_quat, quat_mul, quat_to_mat
from fp2_plugins.mujoco.regulation import Measurement, Regulation

PHASES: tuple[str, ...] = ("approach", "touch", "push", "ease", "retract")
G = 9.81
_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z pointing down, x along the world x
_FZ = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # force along the contact normal only


def rot_y(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def tilt_of(rot_box: np.ndarray) -> float:
    """Tilt θ (rad) of the box about +y from its rotation (3, 3): the angle of its top normal towards +x."""
    z = rot_box[:, 2]
    return math.atan2(float(z[0]), float(z[2]))


def tool_quat(pitch_rad: float) -> np.ndarray:
    """TCP orientation (wxyz) whose z axis points along +x tilted ``pitch_rad`` below the horizontal."""
    return quat_mul(axis_angle_to_quat(np.array([0.0, 1.0, 0.0]), pitch_rad - math.pi / 2), _DOWN)


@dataclass(frozen=True)
class FlipGeometry:
    """Box + stop geometry (m, kg): ``pivot`` (3,) is the stop's near top edge at the box's centre line."""

    pivot: np.ndarray
    length_m: float  # along x (the flip direction), lying flat
    width_m: float  # along y
    height_m: float  # lying flat
    stop_height_m: float
    mass_kg: float
    contact_height_m: float  # where the tool pushes the near face, above the box's bottom

    @property
    def lever_m(self) -> float:
        return self.contact_height_m - self.stop_height_m

    @property
    def tipping_rad(self) -> float:
        return math.atan2(self.length_m / 2, self.height_m / 2 - self.stop_height_m)

    def contact_point(self, theta: float) -> np.ndarray:
        """(3,) world point of the near face at the contact height, box tilted by ``theta``."""
        return self.pivot + rot_y(theta) @ np.array([-self.length_m, 0.0, self.lever_m])

    def push_normal(self, theta: float) -> np.ndarray:
        """(3,) unit inward normal of the near face (the direction the tool pushes)."""
        return rot_y(theta)[:, 0].copy()

    def face_tangent(self, theta: float) -> np.ndarray:
        """(3,) unit tangent of the near face pointing towards the box's top face."""
        return rot_y(theta)[:, 2].copy()

    def quasi_static_force_n(self, theta: float) -> float:
        """Normal push (N) at the contact point that balances gravity about the pivot at ``theta``."""
        half_height = self.height_m / 2 - self.stop_height_m
        arm = (self.length_m / 2) * math.cos(theta) - half_height * math.sin(theta)
        return max(self.mass_kg * G * arm / self.lever_m, 0.0)


@dataclass(frozen=True)
class FlipExpertConfig:
    """Speeds, times, forces and gains of :class:`FlipPlan` and :class:`FlipRegulator` (SI units)."""

    tool_pitch_deg: float = 40.0  # tool axis below the horizontal, pointing at the box (+x)
    # The tool turns with the box by this fraction of its tilt: a ball that does not turn rolls down the
    # turning face by r·θ (19 mm over the flip for a 12 mm tip); turning fully is beyond the wrist's range.
    tool_turn_fraction: float = 0.6
    contact_below_top_m: float = 0.005  # contact point on the near face, below its top edge
    standoff_m: float = 0.008  # pre-contact distance along the push direction
    approach_speed_mps: float = 0.08  # mean speed of the minimum-jerk approach ...
    approach_min_s: float = 0.6  # ... which lasts at least this long
    settle_s: float = 0.3  # the plan waits at the stand-off this long
    touch_speed_mps: float = 0.025
    touch_force_n: float = 1.0
    touch_overshoot_m: float = 0.006  # the touch goes this far past the nominal face (gap + deviations)
    touch_hold_s: float = 0.15  # and waits there before the planned push starts
    force_margin: float = 1.3  # × the quasi-static force (nominal mass; the true one is ±20 %)
    force_min_n: float = 2.0
    hold_fraction: float = 0.6  # × the quasi-static force at 0°: between the touch and the planned push
    force_max_n: float = 25.0
    lead_m: float = 0.006  # tangential reference ahead of the planned arc, up the face
    rate_target_radps: float = 1.0  # planned tilt rate while pushing ...
    rate_ramp_s: float = 0.4  # ... ramped in over this long ...
    ease_rate_frac: float = 0.6  # ... and this fraction of it near and past the ease angle
    tilt_gain_n_per_rad: float = 150.0  # N per rad of (planned − estimated) tilt
    rate_gain_n_s: float = 20.0  # N per rad/s of (planned − estimated) tilt rate
    track_force_max_n: float = 8.0  # bound on the tracking correction
    friction_safe: float = 0.35  # the normal force is at least |measured tangential force| / this
    ease_before_tipping_deg: float = 3.0  # ``ease`` from this far before the nominal tipping angle ...
    # ... with this light normal force, without tracking: heavier pushes here tilt the mean force of the
    # whole push towards the late normal (labels average it), lighter ones read as free space.
    ease_force_n: float = 1.5
    release_after_tipping_deg: float = 5.0  # ... until the plan is this far past it (and release_min_deg);
    release_min_deg: float = 84.0  # then let go: it falls onto its side by itself
    retract_m: float = 0.04
    retract_speed_mps: float = 0.06


@dataclass(frozen=True)
class FlipVisibleWorld:
    """What the cameras show: the nominal pivot (3,) m, box size (m), stop height (m), mass class (kg), the
    planned contact height (m), the tool tip's radius (m), the start pose (7,) and the control period (s).
    None of the unobservable deviations."""

    pivot_m: tuple[float, float, float]
    length_m: float
    width_m: float
    height_m: float
    stop_height_m: float
    mass_kg: float
    contact_height_m: float
    tip_radius_m: float
    start_pose: tuple[float, ...]
    dt_s: float

    def geometry(self) -> FlipGeometry:
        return FlipGeometry(
            pivot=np.asarray(self.pivot_m, dtype=np.float64),
            length_m=self.length_m,
            width_m=self.width_m,
            height_m=self.height_m,
            stop_height_m=self.stop_height_m,
            mass_kg=self.mass_kg,
            contact_height_m=self.contact_height_m,
        )


def _min_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def rolled(config: FlipExpertConfig, g: FlipGeometry, tip_radius_m: float, theta: float) -> FlipGeometry:
    """``g`` with the contact point where the tip has rolled to at tilt ``theta``: the face turns by θ, the
    tool by ``tool_turn_fraction`` of it, so a tip that sticks rolls down the face by r·(1 − fraction)·θ."""
    down = tip_radius_m * (1.0 - config.tool_turn_fraction) * max(theta, 0.0)
    return replace(g, contact_height_m=g.contact_height_m - down)


def tcp_on_arc(config: FlipExpertConfig, g: FlipGeometry, tip_radius_m: float, theta: float) -> np.ndarray:
    """TCP position (3,) that puts the spherical tip on the (rolled) contact point of ``g``, box tilted by
    ``theta``, the tool turned by ``tool_turn_fraction`` of it."""
    turn = rot_y(config.tool_turn_fraction * theta)
    axis = turn @ quat_to_mat(tool_quat(math.radians(config.tool_pitch_deg)))[:, 2]
    point = rolled(config, g, tip_radius_m, theta).contact_point(theta)
    return point - tip_radius_m * g.push_normal(theta) + tip_radius_m * axis


def pre_contact(config: FlipExpertConfig, g: FlipGeometry, tip_radius_m: float) -> np.ndarray:
    """The stand-off TCP position (3,) before the touch: ``standoff_m`` short of the face, box flat."""
    return tcp_on_arc(config, g, tip_radius_m, 0.0) - config.standoff_m * g.push_normal(0.0)


class FlipPlan:
    """The camera-only reference: ``pose(t_s)`` (7,) TCP pose and ``tilt(t_s)`` (planned tilt rad, rate
    rad/s) at time ``t_s``, from :class:`FlipVisibleWorld` alone (see the module docstring).

    Phase boundaries (s since the episode start): ``touch_start_s``, ``push_start_s``, ``release_s``."""

    def __init__(self, config: FlipExpertConfig, world: FlipVisibleWorld) -> None:
        c = self.config = config
        self.geometry = g = world.geometry()
        self.dt_s = float(world.dt_s)
        self.tip_radius_m = float(world.tip_radius_m)
        self._rot0 = quat_to_mat(tool_quat(math.radians(c.tool_pitch_deg)))
        self.ease_from = g.tipping_rad - math.radians(c.ease_before_tipping_deg)
        # Let go only well past the tipping angle: the box's far face can slip a few mm down the stop's edge,
        # which raises the pivot on the box and the angle at which it tips.
        self.release_at = max(
            g.tipping_rad + math.radians(c.release_after_tipping_deg), math.radians(c.release_min_deg)
        )
        self._start = np.asarray(world.start_pose, dtype=np.float64)
        self.pre_contact = pre_contact(c, g, self.tip_radius_m)
        dist = float(np.linalg.norm(self.pre_contact - self._start[:3]))
        self._approach_s = max(c.approach_min_s, dist / c.approach_speed_mps)
        self.touch_start_s = self._approach_s + c.settle_s
        self._touch_m = c.standoff_m + c.touch_overshoot_m
        self.push_start_s = self.touch_start_s + self._touch_m / c.touch_speed_mps + c.touch_hold_s
        self._tilts = self._tilt_profile()
        self.release_s = self.push_start_s + (len(self._tilts) - 1) * self.dt_s
        theta = self.release_at
        self._release_pos = self._arc_reference(theta)
        self._release_quat = self.tool_quat(theta)
        self._retract_dir = -g.push_normal(theta)

    def _tilt_profile(self) -> np.ndarray:
        """Planned tilt (rad) per control step from the push start until the release angle: up to
        ``rate_target_radps`` (ramped in over ``rate_ramp_s``), slowing towards the ease angle, and
        ``ease_rate_frac`` of it from there."""
        c = self.config
        out, theta, k = [0.0], 0.0, 0
        while theta < self.release_at:
            k += 1
            ramp = min(k * self.dt_s / c.rate_ramp_s, 1.0)
            slow = min(1.0, max(c.ease_rate_frac, (self.ease_from - theta) / math.radians(15.0)))
            theta += self.dt_s * c.rate_target_radps * ramp * slow
            out.append(min(theta, self.release_at))
        return np.asarray(out)

    def tilt(self, t_s: float) -> tuple[float, float]:
        """(planned tilt rad, planned tilt rate rad/s) at ``t_s``: 0 before the push, the release angle
        after."""
        k = (t_s - self.push_start_s) / self.dt_s
        if k <= 0:
            return 0.0, 0.0
        i = min(int(k), len(self._tilts) - 2)
        frac = min(k - i, 1.0)
        rate = (self._tilts[i + 1] - self._tilts[i]) / self.dt_s
        return float(self._tilts[i] + frac * (self._tilts[i + 1] - self._tilts[i])), float(rate)

    def tool_quat(self, theta: float) -> np.ndarray:
        """The tool turns with the box by ``tool_turn_fraction`` of its tilt."""
        return mat_to_quat(rot_y(self.config.tool_turn_fraction * theta) @ self._rot0)

    def tcp_on_arc(self, theta: float) -> np.ndarray:
        return tcp_on_arc(self.config, self.geometry, self.tip_radius_m, theta)

    def _arc_reference(self, theta: float) -> np.ndarray:
        """The push reference: on the nominal arc, ``lead_m`` up the face (overcomes the arm's drag and holds
        the contact near its planned height against the ball's rolling)."""
        return self.tcp_on_arc(theta) + self.config.lead_m * self.geometry.face_tangent(theta)

    def pose(self, t_s: float) -> np.ndarray:
        c = self.config
        if t_s < self.touch_start_s:  # approach, then wait at the stand-off
            tau = _min_jerk(t_s / self._approach_s)
            pos = self._start[:3] + tau * (self.pre_contact - self._start[:3])
            return np.concatenate([pos, self.tool_quat(0.0)])
        if t_s < self.push_start_s:  # touch: along the push direction, a little past the nominal face
            travel = min(c.touch_speed_mps * (t_s - self.touch_start_s), self._touch_m)
            pos = self.pre_contact + travel * self.geometry.push_normal(0.0)
            return np.concatenate([pos, self.tool_quat(0.0)])
        if t_s < self.release_s:  # round the nominal pivot at the planned tilt
            theta, _ = self.tilt(t_s)
            return np.concatenate([self._arc_reference(theta), self.tool_quat(theta)])
        back = min(c.retract_speed_mps * (t_s - self.release_s), c.retract_m)
        return np.concatenate([self._release_pos + back * self._retract_dir, self._release_quat])


class FlipRegulator:
    """Feedback-only (Σ, S, Ŵ) for Flip Box: ``act(measurement, reference_pose)`` once per 50 Hz step.

    Built from :class:`FlipVisibleWorld` alone. It feels the touch from the F/T, and estimates the box's
    tilt from the measured tip position round the nominal pivot (the tip rides on the near face); it never
    reads the box's true pose, mass, size or friction."""

    def __init__(self, config: FlipExpertConfig, world: FlipVisibleWorld) -> None:
        self.config = config
        self.plan = FlipPlan(config, world)
        g = self.plan.geometry
        self._pivot_xz = np.array([g.pivot[0], g.pivot[2]])
        self.phase = 0
        self.tilt_est = 0.0

    @property
    def phase_name(self) -> str:
        return PHASES[self.phase]

    def _estimate(self, m: Measurement) -> tuple[float, float]:
        """(tilt rad, tilt rate rad/s) of the box from the measured tip round the nominal pivot."""
        g, r = self.plan.geometry, self.plan.tip_radius_m
        theta = min(max(self.tilt_est, 0.0), math.pi / 2)
        tip = np.asarray(m.tcp_pose[:3]) - r * m.tcp_rotation[:, 2] + r * g.push_normal(theta)
        rho = np.array([tip[0], tip[2]]) - self._pivot_xz
        v = np.asarray(m.tcp_twist[:3])
        rate = -float(rho[0] * v[2] - rho[1] * v[0]) / float(rho @ rho)
        # The contact point's angle round the pivot with the box flat, at the height the tip has rolled to.
        lever = rolled(self.config, g, r, theta).lever_m
        self.tilt_est = math.atan2(lever, -g.length_m) - math.atan2(rho[1], rho[0])
        return self.tilt_est, rate

    def act(self, m: Measurement, reference_pose: np.ndarray) -> Regulation:
        c, plan, t = self.config, self.plan, m.time_s
        if self.phase == 0 and t >= plan.touch_start_s:
            self.phase = 1
        if self.phase == 1:
            if float(np.asarray(m.wrench_base[:3]) @ plan.geometry.push_normal(0.0)) > c.touch_force_n:
                self.phase = 2
            else:
                return Regulation.position()
        if self.phase in (2, 3) and t >= plan.release_s:
            self.phase = 4  # back off (position mode): the box falls the last degrees onto its side itself
        if self.phase in (0, 4):
            return Regulation.position()
        tilt, rate = self._estimate(m)
        if self.phase == 2 and tilt >= plan.ease_from:
            self.phase = 3
        elif self.phase == 3 and tilt < plan.ease_from - math.radians(c.ease_before_tipping_deg):
            self.phase = 2  # it fell back: push again
        theta = min(max(tilt, 0.0), math.pi / 2)
        g = plan.geometry
        n, tan = g.push_normal(theta), g.face_tangent(theta)
        # The tangential axis is in position mode on the time-indexed arc: where the box lags or leads the
        # plan, the arm pulls the tip along the face; the normal force keeps that pull inside the friction
        # cone so that the tip sticks and turns the box rather than sliding off it.
        grip = abs(float(np.asarray(m.wrench_base[:3]) @ tan)) / c.friction_safe
        if t < plan.push_start_s:  # touched before the planned push: hold the face, below a turning push
            if float(np.asarray(m.wrench_base[:3]) @ n) < c.touch_force_n:
                return Regulation.position()  # bounced off: the reference, past the face, brings it back
            force = max(c.hold_fraction * g.quasi_static_force_n(0.0), c.force_min_n)
        else:
            tilt_plan, rate_plan = plan.tilt(t)
            track = c.tilt_gain_n_per_rad * (tilt_plan - tilt) + c.rate_gain_n_s * (rate_plan - rate)
            track = min(max(track, -c.track_force_max_n), c.track_force_max_n)
            if self.phase == 2:  # push: the quasi-static force turns the box, tracking the planned tilt
                quasi_static = rolled(c, g, plan.tip_radius_m, theta).quasi_static_force_n(theta)
                force = max(c.force_margin * quasi_static + track, grip)
                force = min(max(force, c.force_min_n), c.force_max_n)
            else:  # ease: over the tipping angle with a light touch, so the box is not thrown onto its side
                force = c.ease_force_n
        sigma_base = np.stack([tan, np.cross(n, tan), n], axis=1)
        return Regulation(
            m.tcp_rotation.T @ sigma_base, _FZ.copy(), np.array([0.0, 0.0, force, 0.0, 0.0, 0.0])
        )


@dataclass
class FlipOutcome:
    """What failure analysis needs, tracked every step: contact history, peak force and tilt, progress."""

    reached: bool = False
    touched: bool = False
    max_tilt: float = 0.0  # rad
    max_force_n: float = 0.0  # filtered F/T force norm
    push_steps: int = 0  # steps after first touch, before the box passed its tipping angle
    contact_steps: int = 0  # ... of them in contact
    toggles: int = 0
    lost_before_tipping: bool = False
    _gap: int = 0
    _in_contact: bool = False

    def update(
        self, tilt: float, *, contact: bool, force_n: float, tipping_rad: float, lost_steps: int
    ) -> None:
        self.touched |= contact
        self.reached |= contact
        self.max_tilt = max(self.max_tilt, tilt)
        self.max_force_n = max(self.max_force_n, force_n)
        self.toggles += int(contact != self._in_contact)
        self._in_contact = contact
        self._gap = 0 if contact else self._gap + 1
        if self.touched and self.max_tilt < tipping_rad:
            self.push_steps += 1
            self.contact_steps += int(contact)
            self.lost_before_tipping |= self._gap >= lost_steps

    @property
    def contact_fraction(self) -> float:
        return self.contact_steps / max(self.push_steps, 1)
