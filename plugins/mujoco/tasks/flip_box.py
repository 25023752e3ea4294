"""Flip Box (SR task): pivot a box lying flat against a low stop up onto its side with a round-tipped pusher.

Scene: a table; a low fixed stop (a strip ``stop_height_m`` high) across the flip direction; a box lying flat
with its far (+x) face against the stop. The pusher (:func:`~fp2_plugins.mujoco.arm.pusher_tool`) presses the
box's near face just below its top edge; the box pivots about the stop's near top edge and, past its tipping
angle, falls onto its former far face, where it stands on the stop plate (rotated 90°) — a narrow stance that
rocks back flat, or over onto its top, if it lands fast or is pushed on. The contact point climbs an arc round
the pivot and the push direction turns from +x to −z as the box rotates (the paper's "contact point and force
direction vary during flipping"). Geometry and expert: :mod:`.flip_box_expert`.

Contacts are explicit pairs with per-reset friction: tool tip–box, box–stop (the pivot) and box–table (a
rubbery mat). The tip–box pair gets a stiff ``solreffriction``: here the tip must stick while it turns the box
(the soft value the notes use for wiping lets it creep down the face under the sustained tangential load). The
stop is kept low (2 mm): with a taller one the box's far face slides down its edge while the bottom edge
slides back on the table, and the box ends wedged against the stop short of upright.

Randomisation: nominal (visible) box length / width / height, mass class and the stop's position from
``rng``; then, from :meth:`unobservable_rng`, ±``position_dev_m`` of the stop position and box y, a box–stop
gap up to ``gap_max_m``, ±``size_dev_m`` of each box dimension, ±``stop_height_dev_m`` of the pivot height,
±``friction_dev_frac`` of each pair's friction and ±``mass_dev_frac`` of the mass.

Why force control: the push that turns the box (up to ~15 N) exists only as the hybrid law's force axis,
and the mm of pivot, gap and size the cameras cannot see would be newtons on that axis in position mode. The
expert's camera-only reference (:class:`~.flip_box_expert.FlipPlan`) lies on the nominal face; replayed with
S = 0 it presses only by the impedance lag: the box turns a few degrees, falls behind the reference, and the
tip slides off the face ("lost_contact"), or a box that sits a mm further away is never pressed at all.
:class:`~.flip_box_expert.FlipRegulator` pushes along the contact normal in force mode so that the box
follows the planned tilt.

Success: tilt within ``upright_deg``, tilt rate below ``stable_rate_radps``, and the tool off the box.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import mujoco
import numpy as np

from fp2_plugins.mujoco.arm import SceneConfig, pusher_tool, sliding_contact_xml, table_xml
from fp2_plugins.mujoco.sim_robot import SimArmConfig
from fp2_plugins.mujoco.task_catalog import TASKS
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig
from fp2_plugins.mujoco.tasks.flip_box_expert import (
    PHASES,
    FlipExpertConfig,
    FlipGeometry,
    FlipOutcome,
    FlipPlan,
    FlipRegulator,
    FlipVisibleWorld,
    pre_contact,
    tilt_of,
    tool_quat,
)

INSTRUCTION = TASKS["flip_box"].instruction
DESCRIPTION = (
    "pivot a box about an edge against a stop until it stands (contact point and force direction vary)"
)
RGBA = tuple[float, float, float, float]
__all__ = ["DESCRIPTION", "INSTRUCTION", "PHASES", "VARIANTS", "FlipBoxConfig", "FlipBoxEnv", "make_env"]


@dataclass(frozen=True)
class FlipBoxConfig:
    """Every physical, randomisation, success and expert parameter of Flip Box (SI units)."""

    episode_steps: int = 300  # 50 Hz (6 s); the expert is done (success held 0.5 s) after 4-5.3 s
    table_top_z_m: float = 0.30
    # Nominal (visible) randomisation.
    stop_x_range_m: tuple[float, float] = (0.62, 0.66)  # the stop's near face (the pivot line)
    box_y_range_m: tuple[float, float] = (-0.08, 0.08)
    box_length_range_m: tuple[float, float] = (0.10, 0.12)  # along x, the flip direction
    box_width_range_m: tuple[float, float] = (0.08, 0.11)
    box_height_range_m: tuple[float, float] = (0.035, 0.045)
    box_mass_range_kg: tuple[float, float] = (0.25, 0.40)
    start_offset_m: tuple[float, float, float] = (0.005, 0.01, 0.005)  # ± spread of the start TCP position
    start_lift_m: float = 0.03  # start TCP above the pre-contact pose
    stop_height_m: float = 0.002
    stop_depth_m: float = 0.08
    stop_width_m: float = 0.30
    # Contact physics (nominal friction of each pair; solref (timeconst s, dampratio)).
    tool_box_friction: float = 0.6
    tool_box_solreffriction: tuple[float, float] = (0.005, 1.0)
    box_stop_friction: float = 0.9
    box_table_friction: float = 0.8  # a rubbery mat: the box's far bottom edge must not slide back
    box_solref: tuple[float, float] = (0.005, 1.0)
    # Unobservable deviations (uniform ± unless noted).
    position_dev_m: float = 0.0015
    gap_max_m: float = 0.002  # box–stop gap, uniform in [0, gap_max_m]
    size_dev_m: float = 0.001
    stop_height_dev_m: float = 0.001
    friction_dev_frac: float = 0.3
    mass_dev_frac: float = 0.2
    # Success and failure analysis.
    upright_deg: tuple[float, float] = (85.0, 95.0)
    stable_rate_radps: float = 0.3
    success_requires_release: bool = True  # the box must stand by itself (tool off it)
    thrown_deg: float = 100.0  # the box rocked past this: it was thrown over (excess force)
    topple_deg: float = 120.0  # beyond this the box went over: the episode ends
    contact_force_n: float = 0.3  # tip–box normal force that counts as contact
    lost_contact_steps: int = 5  # contact absent this long before the box passed its tipping angle: lost
    chatter_toggles: int = 30  # contact made/broken this often: unstable contact
    excess_force_n: float = 40.0  # filtered F/T force norm beyond this: excess force
    reach_m: float = 0.02  # reached_contact_phase: TCP this close to the pre-contact pose (or touching)
    # Appearance.
    box_rgba: RGBA = (0.72, 0.52, 0.3, 1.0)
    box_texture: Literal["none", "checker"] = "none"
    texture_rgba2: RGBA = (0.2, 0.2, 0.25, 1.0)
    stop_rgba: RGBA = (0.25, 0.25, 0.3, 1.0)
    table_rgba: RGBA = (0.6, 0.6, 0.55, 1.0)
    global_camera_pos_m: tuple[float, float, float] = (1.1, 0.45, 0.7)
    global_camera_target_m: tuple[float, float, float] = (0.58, 0.0, 0.34)
    # Tool: rod + spherical tip.
    tip_radius_m: float = 0.012
    rod_length_m: float = 0.12
    tool_mass_kg: float = 0.25
    expert: FlipExpertConfig = field(default_factory=FlipExpertConfig)
    arm: SimArmConfig = field(default_factory=SimArmConfig)

    def __post_init__(self) -> None:
        for name in ("box_length_range_m", "box_width_range_m", "box_height_range_m", "box_mass_range_kg"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"FlipBoxConfig.{name}={getattr(self, name)}: expected 0 < low <= high")
        lowest = self.box_height_range_m[0] - self.size_dev_m
        if not 0 < self.stop_height_m + self.stop_height_dev_m < lowest / 2:
            raise ValueError(
                f"FlipBoxConfig.stop_height_m={self.stop_height_m}: expected 0 < height < half the lowest "
                f"box ({lowest / 2:.4f} m), else the box cannot stand on its side"
            )
        if self.stop_depth_m < self.box_height_range_m[1] + 0.01:
            raise ValueError(
                f"FlipBoxConfig.stop_depth_m={self.stop_depth_m}: expected >= the highest box + 1 cm "
                "(the box stands on the stop when flipped)"
            )
        for c in (self.box_rgba, self.texture_rgba2, self.stop_rgba, self.table_rgba):
            if len(c) != 4:
                raise ValueError(f"FlipBoxConfig: colour {c}: expected 4 numbers (rgba)")


VARIANTS: dict[str, tuple[str, ...]] = {
    "color": ("box_rgba=[0.15,0.35,0.8,1.0]",),
    "texture": ("box_texture=checker", "box_rgba=[0.9,0.9,0.85,1.0]", "texture_rgba2=[0.8,0.15,0.15,1.0]"),
    "stiffness": ("box_solref=[0.03,0.6]",),  # a soft foam box: the tip sinks in a few mm
    "geometry": (
        "box_length_range_m=[0.13,0.14]",
        "box_width_range_m=[0.06,0.07]",
        "box_height_range_m=[0.05,0.055]",
    ),
    "friction": ("tool_box_friction=0.4", "box_stop_friction=0.65", "box_table_friction=0.55"),
}


def _fmt(xs: Sequence[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in xs)


class FlipBoxEnv(TaskEnv):
    """Flip Box; see the module docstring. ``task_state()`` holds the box pose, tilt, contact and progress."""

    def __init__(
        self,
        task_config: FlipBoxConfig | None = None,
        env_config: TaskEnvConfig | None = None,
        *,
        render_mode: str | None = None,
    ) -> None:
        self.task_config = task_config or FlipBoxConfig()
        tc = self.task_config
        base = env_config or TaskEnvConfig()
        super().__init__(replace(base, arm=tc.arm), render_mode=render_mode)
        m = self.model
        self._box_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "box")
        self._box_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "box")
        self._stop_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "stop")
        self._tip_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tool_tip")
        self._pairs = {
            name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_PAIR, name)
            for name in ("tool_box", "box_stop", "box_table")
        }
        self._nominal_friction = {
            "tool_box": tc.tool_box_friction,
            "box_stop": tc.box_stop_friction,
            "box_table": tc.box_table_friction,
        }
        self.geometry: FlipGeometry | None = None
        self._world: FlipVisibleWorld | None = None
        self._plan: FlipPlan | None = None
        self.expert: FlipRegulator | None = None
        self.true_state: dict[str, Any] = {}  # the world as drawn, deviations included
        self._force_buf = np.zeros(6)
        self._true_tipping_rad = math.pi / 2
        self._reset_tracking()

    # ------------------------------------------------------------------ scene
    def scene(self) -> SceneSpec:
        tc = self.task_config
        tool = pusher_tool(radius_m=tc.tip_radius_m, length_m=tc.rod_length_m, mass_kg=tc.tool_mass_kg)
        asset = ""
        if tc.box_texture == "checker":
            asset = (
                f'<texture name="box_tex" type="cube" builtin="checker" rgb1="{_fmt(tc.box_rgba[:3])}" '
                f'rgb2="{_fmt(tc.texture_rgba2[:3])}" width="64" height="64"/>'
                '<material name="box_mat" texture="box_tex" texrepeat="1 1"/>'
            )
            look = 'material="box_mat"'
        else:
            look = f'rgba="{_fmt(tc.box_rgba)}"'
        top = tc.table_top_z_m
        # Placeholder sizes and poses: reset_task sets the real ones in the model.
        world = (
            table_xml(top, rgba=tc.table_rgba)
            + f'<body name="stop" pos="0.6 0 {top + tc.stop_height_m / 2:.6g}">'
            f'<geom name="stop" type="box" size="{tc.stop_depth_m / 2:.6g} {tc.stop_width_m / 2:.6g} '
            f'{tc.stop_height_m / 2:.6g}" rgba="{_fmt(tc.stop_rgba)}"/></body>'
            f'<body name="box" pos="0.5 0 {top + 0.02:.6g}"><freejoint/>'
            f'<geom name="box" type="box" size="0.05 0.05 0.02" mass="0.3" {look} '
            f'solref="{_fmt(tc.box_solref)}"/></body>'
        )
        solref = f'solref="{_fmt(tc.box_solref)}"'
        contact = (
            sliding_contact_xml(
                "tool_tip",
                "box",
                body1="tool_mount",
                body2="box",
                friction=tc.tool_box_friction,
                solreffriction=_fmt(tc.tool_box_solreffriction),
            ).replace("<pair ", f'<pair name="tool_box" {solref} ')
            + '<exclude body1="box" body2="stop"/><exclude body1="box" body2="table"/>'
            + f'<pair name="box_stop" geom1="box" geom2="stop" condim="3" {solref} '
            f'friction="{tc.box_stop_friction:.6g} {tc.box_stop_friction:.6g}"/>'
            + f'<pair name="box_table" geom1="box" geom2="table" condim="3" {solref} '
            f'friction="{tc.box_table_friction:.6g} {tc.box_table_friction:.6g}"/>'
        )
        camera = SceneConfig(
            global_camera_pos_m=tc.global_camera_pos_m, global_camera_target_m=tc.global_camera_target_m
        )
        return SceneSpec(tool=tool, worldbody=world, asset=asset, contact=contact, scene=camera)

    # ------------------------------------------------------------------ reset
    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        tc = self.task_config
        # Nominal world (what the cameras see).
        stop_x = rng.uniform(*tc.stop_x_range_m)
        box_y = rng.uniform(*tc.box_y_range_m)
        length, width, height = (
            rng.uniform(*tc.box_length_range_m),
            rng.uniform(*tc.box_width_range_m),
            rng.uniform(*tc.box_height_range_m),
        )
        mass = rng.uniform(*tc.box_mass_range_kg)
        start_jitter = rng.uniform(-1.0, 1.0, 3) * np.asarray(tc.start_offset_m)
        top = tc.table_top_z_m
        contact_h = height - tc.expert.contact_below_top_m
        self.geometry = FlipGeometry(
            pivot=np.array([stop_x, box_y, top + tc.stop_height_m]),
            length_m=length,
            width_m=width,
            height_m=height,
            stop_height_m=tc.stop_height_m,
            mass_kg=mass,
            contact_height_m=contact_h,
        )
        # Unobservable deviations.
        u = self.unobservable_rng(rng)
        dev = u.uniform(-1.0, 1.0, 8)
        true_stop_x = stop_x + tc.position_dev_m * dev[0]
        true_y = box_y + tc.position_dev_m * dev[1]
        gap = u.uniform(0.0, tc.gap_max_m)
        true_size = np.array([length, width, height]) + tc.size_dev_m * dev[2:5]
        true_stop_h = tc.stop_height_m + tc.stop_height_dev_m * dev[5]
        true_mass = mass * (1.0 + tc.mass_dev_frac * dev[6])
        self._true_tipping_rad = math.atan2(true_size[0] / 2, true_size[2] / 2 - true_stop_h)
        frictions = {
            k: v * (1.0 + tc.friction_dev_frac * u.uniform(-1.0, 1.0))
            for k, v in self._nominal_friction.items()
        }
        self._apply_world(true_stop_x, true_y, true_size, true_stop_h, true_mass, frictions, gap)
        self.true_state = {
            "stop_x_m": true_stop_x,
            "box_y_m": true_y,
            "gap_m": gap,
            "size_m": true_size,
            "stop_height_m": true_stop_h,
            "mass_kg": true_mass,
            "friction": frictions,
        }
        g = self.geometry
        world = FlipVisibleWorld(
            pivot_m=(float(g.pivot[0]), float(g.pivot[1]), float(g.pivot[2])),
            length_m=float(length),
            width_m=float(width),
            height_m=float(height),
            stop_height_m=float(tc.stop_height_m),
            mass_kg=float(mass),
            contact_height_m=float(contact_h),
            tip_radius_m=float(tc.tip_radius_m),
            start_pose=(),
            dt_s=self.period_s,
        )
        before = pre_contact(tc.expert, self.geometry, tc.tip_radius_m)
        start = before + np.array([-0.01, 0.0, tc.start_lift_m]) + start_jitter
        pose = np.concatenate([start, tool_quat(math.radians(tc.expert.tool_pitch_deg))])
        self._world = replace(world, start_pose=tuple(float(x) for x in pose))
        self._plan = FlipPlan(tc.expert, self._world)
        self.expert = self.make_regulator()
        self._reset_tracking()
        return pose

    def _apply_world(
        self,
        stop_x: float,
        box_y: float,
        size: np.ndarray,
        stop_h: float,
        mass: float,
        frictions: dict[str, float],
        gap: float,
    ) -> None:
        m, tc = self.model, self.task_config
        top = tc.table_top_z_m
        half = size / 2
        m.geom_size[self._box_geom] = half
        m.geom_rbound[self._box_geom] = float(np.linalg.norm(half))
        m.geom_aabb[self._box_geom] = np.concatenate([np.zeros(3), half])
        m.body_mass[self._box_body] = mass
        m.body_inertia[self._box_body] = (
            mass
            / 3.0
            * np.array(
                [half[1] ** 2 + half[2] ** 2, half[0] ** 2 + half[2] ** 2, half[0] ** 2 + half[1] ** 2]
            )
        )
        stop_half = np.array([tc.stop_depth_m / 2, tc.stop_width_m / 2, stop_h / 2])
        stop_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "stop")
        m.geom_size[stop_geom] = stop_half
        m.geom_rbound[stop_geom] = float(np.linalg.norm(stop_half))
        m.geom_aabb[stop_geom] = np.concatenate([np.zeros(3), stop_half])
        m.body_pos[self._stop_body] = [stop_x + stop_half[0], box_y, top + stop_half[2]]
        mujoco.mj_setConst(m, self.data)  # constants that depend on the box's mass and size
        for name, mu in frictions.items():
            m.pair_friction[self._pairs[name], :2] = mu
        self.set_body_pose("box", np.array([stop_x - gap - half[0], box_y, top + half[2]]))
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------ state
    def _reset_tracking(self) -> None:
        self.outcome = FlipOutcome()

    def tip_box_force_n(self) -> float:
        """Normal force (N) between the tool tip and the box, summed over their contacts."""
        d, total = self.data, 0.0
        for i in range(d.ncon):
            con = d.contact[i]
            if {con.geom1, con.geom2} == {self._tip_geom, self._box_geom}:
                mujoco.mj_contactForce(self.model, d, i, self._force_buf)
                total += float(self._force_buf[0])
        return total

    def box_tilt(self) -> tuple[float, float]:
        """(tilt rad, tilt rate rad/s) of the box about +y."""
        rot = self.data.xmat[self._box_body].reshape(3, 3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self._box_body, vel, 0)
        return tilt_of(rot), float(vel[1])

    def _track(self) -> None:
        tc = self.task_config
        tilt, _ = self.box_tilt()
        self.outcome.update(
            tilt,
            contact=self.tip_box_force_n() > tc.contact_force_n,
            force_n=float(np.linalg.norm(self.arm.wrench_tcp()[:3])),
            tipping_rad=self._true_tipping_rad,
            lost_steps=tc.lost_contact_steps,
        )
        if not self.outcome.reached:
            dist = float(np.linalg.norm(self.arm.tcp_pose()[:3] - self._require_reset()[0].pre_contact))
            self.outcome.reached = dist < tc.reach_m

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        self._track()
        info["task_state"] = self.task_state()
        return obs, reward, terminated, truncated, info

    def is_success(self) -> bool:
        tc = self.task_config
        tilt, rate = self.box_tilt()
        lo, hi = tc.upright_deg
        upright = lo <= math.degrees(tilt) <= hi and abs(rate) < tc.stable_rate_radps
        released = not tc.success_requires_release or self.tip_box_force_n() <= tc.contact_force_n
        return bool(upright and released)

    def is_failure(self) -> bool:
        tilt, _ = self.box_tilt()
        low = self.data.xpos[self._box_body][2] < self.task_config.table_top_z_m - 0.05
        return bool(math.degrees(tilt) > self.task_config.topple_deg or low)

    def task_state(self) -> dict[str, Any]:
        tilt, rate = self.box_tilt()
        return {
            "box_pose": self.body_pose("box"),
            "tilt_deg": math.degrees(tilt),
            "tilt_rate_radps": rate,
            "max_tilt_deg": math.degrees(self.outcome.max_tilt),
            "tip_force_n": self.tip_box_force_n(),
            "max_force_n": self.outcome.max_force_n,
            "contact_fraction": self.outcome.contact_fraction,
            "progress": min(max(tilt / math.radians(90.0), 0.0), 1.0),
            "phase": PHASES[self.expert_phase()],
        }

    # ------------------------------------------------------------------ expert and evaluation
    def _require_reset(self) -> tuple[FlipPlan, FlipRegulator]:
        if self._plan is None or self.expert is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before asking for the expert")
        return self._plan, self.expert

    def visible_world(self) -> FlipVisibleWorld:
        """The camera-visible part of this world (nominal box, stop and pivot, mass class, start pose)."""
        if self._world is None:
            raise RuntimeError(f"{type(self).__name__}.visible_world: call reset() first")
        return self._world

    def make_regulator(self) -> FlipRegulator:
        """A fresh feedback-only regulator built from :meth:`visible_world` alone."""
        return FlipRegulator(self.task_config.expert, self.visible_world())

    def expert_action(self) -> np.ndarray:
        """The expert's (26,) command: the camera-only plan's pose + the regulator's (Σ, S, Ŵ); one
        regulator update per env step."""
        plan, regulator = self._require_reset()
        return self.planned_expert_command(plan, regulator)

    def expert_phase(self) -> int:
        return 0 if self.expert is None else self.expert.phase

    def reached_contact_phase(self) -> bool:
        return self.outcome.reached

    def failure_category(self) -> str | None:
        if self.is_success():
            return None
        tc, o = self.task_config, self.outcome
        tilt = math.degrees(self.box_tilt()[0])
        if not o.reached:
            return "position_error"
        if math.degrees(o.max_tilt) > tc.thrown_deg or o.max_force_n > tc.excess_force_n:
            return "excess_force_jam"
        if tc.upright_deg[0] <= tilt <= tc.upright_deg[1] or o.toggles >= tc.chatter_toggles:
            return "unstable_contact"  # standing but rocking, or still pressed; or a chattering contact
        if o.lost_before_tipping or not o.touched:
            return "lost_contact"
        return "insufficient_force"


def make_env(
    config_overrides: Sequence[str] = (),
    variant: str | None = None,
    *,
    render_images: bool = True,
    image_size: int = 96,
    episode_steps: int | None = None,
    render_mode: str | None = None,
) -> FlipBoxEnv:
    """Build Flip Box with a held-out ``variant`` (see :data:`VARIANTS`) and ``k=v`` config overrides."""
    from fp2_plugins.mujoco.tasks import configure_task

    cfg = configure_task(
        FlipBoxConfig(), VARIANTS, variant, config_overrides, episode_steps=episode_steps, task="flip_box"
    )
    env_cfg = TaskEnvConfig(
        episode_steps=cfg.episode_steps,
        render_images=render_images,
        image_height=image_size,
        image_width=image_size,
        settle_steps=2,
    )
    return FlipBoxEnv(cfg, env_cfg, render_mode=render_mode)
