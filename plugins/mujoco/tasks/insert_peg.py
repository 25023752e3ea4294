"""Insert Peg: push a rigidly held round peg into a tight, slightly chamfered hole in a block on the table.

Physics. The tool is a 10 mm steel-like peg (TCP at its flat tip, TCP z = the peg axis, out of the tool).
The hole (:class:`~.insert_peg_expert.HoleGeometry`) has ``clearance_m`` radial clearance (0.15 mm), a 45°
chamfer only ``chamfer_m`` wide and a floor at ``hole_depth_m``. Peg and block use stiff contacts (solref
0.005 s, solimp 0.95/0.99/0.5 mm: 0.05–0.07 mm penetration, well below the clearance) on the scene's 1 ms,
elliptic-cone, impratio-10 settings (shared/notes/mujoco.md), and libccd instead of MuJoCo's native convex
collision (which glues a flat peg face resting on the rim edges with inverted normals). Friction is the peg's
coefficient (MuJoCo takes the larger of the two geoms', and the block's is tiny).

Why force control. The hole's unobservable offset (0.3–0.8 mm in a random direction) is below what the
cameras resolve but inside the chamfer's capture (clearance + chamfer ≈ 1.65 mm), so a compliant peg pressed
down on the chamfer is centred by it. The camera-only reference (straight down onto the *nominal* hole)
replayed with pure impedance (S = 0) lands on the chamfer and is held off the axis by the stiff lateral
impedance: it wedges and stalls ("insufficient_force") or presses ever harder as the reference sinks to the
hole floor ("excess_force_jam"). What the cameras cannot see goes through (Σ, S, Ŵ): at touch-down the
regulator switches to force mode along the hole axis with x/y compliant (0 N) and pushes, so the chamfer
centres the peg. Should the peg still land on the flat rim (a reference more than ≈ 1.65 mm off, e.g. a
learned RFM's error), the regulator slides it towards the hole in force mode, in the direction the averaged
F/T torque gives, for a bounded distance (see :mod:`.insert_peg_expert`, which also has two memoryless
alternatives). The reference motion never depends on the hidden offset.

Why this offset range (measured, docs/results.md "Insert Peg in the chamfer's capture"): with the earlier
1–2 mm offsets beyond a 0.8 mm chamfer, success needed the rim search in almost every episode, a
force-dependent decision (wait, read the torque, slide, feel again) that π_F did not learn from 40 demos
(oracle + FP2 ≤ 0.32). An offset the chamfer captures makes the force part what hybrid control is for — one
compliant mode switched on at contact — while pure position control still fails (S = 0 replay ≤ 0.15).

Randomisation. Nominal (visible, from ``rng``): hole position on the table, start pose. Unobservable
(``unobservable_rng``): a ``hole_offset_range_m`` hole offset in a random direction, ±``top_height_jitter_m``
of block height and ±``friction_jitter`` of the friction coefficient.

Success: the peg tip at least ``success_depth_frac`` of the hole depth below the top face, inside the bore
and its axis within ``max_tilt_deg`` of the hole axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from fp2_plugins.mujoco.arm import ToolGeom, ToolSpec, table_xml
from fp2_plugins.mujoco.sim_robot import SimArmConfig
from fp2_plugins.mujoco.task_catalog import TASKS
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig
from fp2_plugins.mujoco.tasks.insert_peg_expert import (
    DOWN_QUAT,
    PHASES,
    HoleGeometry,
    PegExpertConfig,
    PegPlan,
    PegRegulator,
    PegVisibleWorld,
)

__all__ = [
    "DESCRIPTION",
    "INSTRUCTION",
    "PHASES",
    "VARIANTS",
    "InsertPegConfig",
    "InsertPegEnv",
    "make_env",
]

INSTRUCTION = TASKS["insert_peg"].instruction
DESCRIPTION = (
    "Insert a rigidly held 10 mm round peg into a hole with 0.15 mm radial clearance and a 1.5 mm chamfer in "
    "a block whose exact position (0.3-0.8 mm), height and friction the cameras cannot see; pose replay "
    "wedges on the chamfer."
)
Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class InsertPegConfig:
    """Every physical, randomisation, expert and success parameter of the task (SI units)."""

    episode_steps: int = 300  # 50 Hz periods (6 s)
    # Nominal hole placement (the top face's centre, base frame) and start pose above it.
    table_top_z_m: float = 0.30
    hole_x_range_m: tuple[float, float] = (0.45, 0.58)
    hole_y_range_m: tuple[float, float] = (-0.12, 0.12)
    start_lateral_m: float = 0.03  # start this far off the hole in x and y (uniform ±)
    start_height_range_m: tuple[float, float] = (0.04, 0.06)  # above the top face
    # Geometry.
    peg_radius_m: float = 0.005
    peg_length_m: float = 0.045
    peg_mass_kg: float = 0.08
    holder_mass_kg: float = 0.12
    clearance_m: float = 1.5e-4  # radial
    chamfer_m: float = 1.5e-3  # radial width of the chamfer: captures every hidden offset
    chamfer_angle_deg: float = 45.0
    hole_depth_m: float = 0.02
    hole_floor_m: float = 0.005
    ring_segments: int = 24
    ring_wall_m: float = 0.005
    block_half_size_m: float = 0.03
    # Contact.
    friction: float = 0.5  # peg–block Coulomb coefficient (nominal)
    contact_solref: tuple[float, float] = (0.005, 1.0)
    contact_solimp: tuple[float, float, float] = (0.95, 0.99, 0.0005)
    # Unobservable deviations (drawn from unobservable_rng).
    hole_offset_range_m: tuple[float, float] = (0.0003, 0.0008)  # magnitude; direction uniform
    top_height_jitter_m: float = 0.001
    friction_jitter: float = 0.3  # relative, uniform ±
    # Looks.
    block_rgba: Rgba = (0.55, 0.57, 0.6, 1.0)
    peg_rgba: Rgba = (0.8, 0.6, 0.2, 1.0)
    table_rgba: Rgba = (0.6, 0.45, 0.3, 1.0)
    block_texture: bool = False  # checker texture on the block (the "texture" variant)
    texture_rgb2: tuple[float, float, float] = (0.15, 0.2, 0.45)
    # Success and failure analysis.
    success_depth_frac: float = 0.8
    max_tilt_deg: float = 2.0
    position_tolerance_m: float = 0.005  # lateral miss beyond this is a gross position error
    jam_force_n: float = 15.0  # pressing harder than this without getting in is a jam
    expert: PegExpertConfig = field(default_factory=PegExpertConfig)
    arm: SimArmConfig = field(default_factory=SimArmConfig)

    def __post_init__(self) -> None:
        for name in (
            "peg_radius_m",
            "peg_length_m",
            "clearance_m",
            "friction",
            "peg_mass_kg",
            "holder_mass_kg",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"InsertPegConfig.{name}={getattr(self, name)}: expected > 0")
        if self.peg_length_m < self.hole_depth_m + 0.01:
            raise ValueError(
                f"InsertPegConfig.peg_length_m={self.peg_length_m}: expected >= hole_depth_m + 10 mm, so the "
                "holder never touches the block"
            )
        lo, hi = self.hole_offset_range_m
        if not 0 <= lo <= hi:
            raise ValueError(
                f"InsertPegConfig.hole_offset_range_m={self.hole_offset_range_m}: expected 0 <= lo <= hi"
            )
        if not 0 < self.success_depth_frac <= 1:
            raise ValueError(
                f"InsertPegConfig.success_depth_frac={self.success_depth_frac}: expected in (0, 1]"
            )
        if not 0 <= self.friction_jitter < 1:
            raise ValueError(f"InsertPegConfig.friction_jitter={self.friction_jitter}: expected in [0, 1)")
        if self.episode_steps < 1:
            raise ValueError(f"InsertPegConfig.episode_steps={self.episode_steps}: expected >= 1")
        self.hole  # noqa: B018 - validates the geometry

    @property
    def hole(self) -> HoleGeometry:
        return HoleGeometry(
            radius_m=self.peg_radius_m + self.clearance_m,
            depth_m=self.hole_depth_m,
            chamfer_m=self.chamfer_m,
            chamfer_angle_deg=self.chamfer_angle_deg,
            segments=self.ring_segments,
            ring_wall_m=self.ring_wall_m,
            floor_m=self.hole_floor_m,
            block_half_size_m=self.block_half_size_m,
        )

    @property
    def block_height_m(self) -> float:
        return self.hole_depth_m + self.hole_floor_m


VARIANTS: dict[str, tuple[str, ...]] = {
    "color": ("block_rgba=[0.15,0.35,0.75,1]", "peg_rgba=[0.75,0.75,0.78,1]", "table_rgba=[0.35,0.4,0.35,1]"),
    "texture": ("block_texture=true", "texture_rgb2=[0.6,0.15,0.1]"),
    "stiffness": ("contact_solref=[0.01,1.0]", "contact_solimp=[0.9,0.97,0.001]"),
    "geometry": ("peg_radius_m=0.004", "hole_depth_m=0.016", "clearance_m=0.0001", "peg_length_m=0.04"),
    "friction": ("friction=0.7",),
}


def _fmt(xs: Sequence[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in xs)


class InsertPegEnv(TaskEnv):
    """The Insert Peg task (see the module docstring); ``task_state`` exposes the true hole and peg state."""

    def __init__(
        self,
        config: InsertPegConfig | None = None,
        *,
        render_images: bool = True,
        image_size: int = 96,
        render_mode: str | None = None,
    ) -> None:
        self.task_config = config or InsertPegConfig()
        c = self.task_config
        super().__init__(
            TaskEnvConfig(
                episode_steps=c.episode_steps,
                render_images=render_images,
                image_height=image_size,
                image_width=image_size,
                arm=c.arm,
            ),
            render_mode=render_mode,
        )
        m = self.model
        # MuJoCo's native convex collision gives the flat peg face resting on the rim's edges contacts with
        # inverted normals that glue the peg to the rim; libccd's MPR does not (measured: the same expert
        # episodes that stalled there insert).
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_NATIVECCD
        self._block_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hole_block")
        self._peg_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tool_tip")
        self._block_geoms = np.flatnonzero(m.geom_bodyid == self._block_body)
        self._hole = c.hole
        self._hole_xy = np.zeros(2)  # true
        self._hole_xy_nominal = np.zeros(2)
        self._top_z = self._top_z_nominal = c.table_top_z_m + c.block_height_m
        self._friction = c.friction
        self._world: PegVisibleWorld | None = None
        self._plan: PegPlan | None = None
        self._expert: PegRegulator | None = None
        self._reset_tracking()

    # ------------------------------------------------------------------ scene and reset
    def scene(self) -> SceneSpec:
        c = self.task_config
        sol = f'solref="{_fmt(c.contact_solref)}" solimp="{_fmt(c.contact_solimp)}"'
        holder = ToolGeom("cylinder", (0.015, 0.025), c.holder_mass_kg, pos=(0, 0, 0.025), name="tool_holder")
        peg = ToolGeom(
            "cylinder",
            (c.peg_radius_m, c.peg_length_m / 2),
            c.peg_mass_kg,
            pos=(0, 0, 0.05 + c.peg_length_m / 2),
            rgba=c.peg_rgba,
            friction=(c.friction, 0.005, 0.0001),
            name="tool_tip",
            extra_attrs=sol,
        )
        tool = ToolSpec("peg", (holder, peg), tcp_pos_m=(0, 0, 0.05 + c.peg_length_m))
        texture = ""
        material = f'<material name="hole_block" rgba="{_fmt(c.block_rgba)}"/>'
        if c.block_texture:
            texture = (
                f'<texture name="hole_block" type="cube" builtin="checker" rgb1="{_fmt(c.block_rgba[:3])}" '
                f'rgb2="{_fmt(c.texture_rgb2)}" width="64" height="64"/>'
            )
            material = '<material name="hole_block" texture="hole_block" texrepeat="4 4"/>'
        # The block's friction is tiny so that the peg's (randomised) coefficient is the contact's.
        attrs = f'material="hole_block" friction="0.01 0.005 0.0001" {sol}'
        top = self._top_z_default()
        block = f'<body name="hole_block" pos="0.5 0 {top:.6g}">{c.hole.geoms_xml(attrs)}</body>'
        world = table_xml(c.table_top_z_m, rgba=c.table_rgba) + block
        return SceneSpec(tool=tool, worldbody=world, asset=texture + material)

    def _top_z_default(self) -> float:
        c = self.task_config
        return c.table_top_z_m + c.block_height_m

    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        c = self.task_config
        # Nominal world (what the cameras see) first ...
        self._hole_xy_nominal = np.array([rng.uniform(*c.hole_x_range_m), rng.uniform(*c.hole_y_range_m)])
        self._top_z_nominal = self._top_z_default()
        start = np.array(
            [
                *(self._hole_xy_nominal + rng.uniform(-c.start_lateral_m, c.start_lateral_m, 2)),
                self._top_z_nominal + rng.uniform(*c.start_height_range_m),
            ]
        )
        # ... then what they cannot resolve.
        urng = self.unobservable_rng(rng)
        offset = urng.uniform(*c.hole_offset_range_m)
        angle = urng.uniform(-math.pi, math.pi)
        self._hole_xy = self._hole_xy_nominal + offset * np.array([math.cos(angle), math.sin(angle)])
        self._top_z = self._top_z_nominal + urng.uniform(-c.top_height_jitter_m, c.top_height_jitter_m)
        self._friction = c.friction * (1.0 + urng.uniform(-c.friction_jitter, c.friction_jitter))
        m = self.model
        # The block rests on the table: a different height is a different (unseen) shim under it.
        m.body_pos[self._block_body] = (*self._hole_xy, self._top_z)
        m.geom_friction[self._peg_geom, 0] = self._friction
        pose = np.concatenate([start, DOWN_QUAT])
        self._world = PegVisibleWorld(
            hole_xy_m=(float(self._hole_xy_nominal[0]), float(self._hole_xy_nominal[1])),
            top_z_m=float(self._top_z_nominal),
            hole_depth_m=float(c.hole_depth_m),
            start_pose=tuple(float(x) for x in pose),
            dt_s=self.config.control_substeps * float(m.opt.timestep),
        )
        self._plan = PegPlan(c.expert, self._world)
        self._expert = self.make_regulator()
        self._reset_tracking()
        return pose

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        self._track()
        info["task_state"] = self.task_state()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        self._track()
        info["task_state"] = self.task_state()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ state, success, failure analysis
    def _peg_state(self) -> tuple[float, float, float]:
        """(depth below the true top face, lateral offset from the hole axis, tilt in degrees) of the tip."""
        tip = self.data.site_xpos[self.arm.idx.tcp_site]
        axis_z = float(self.data.site_xmat[self.arm.idx.tcp_site][8])  # TCP z's world z component
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, -axis_z))))
        return self._top_z - float(tip[2]), float(np.linalg.norm(tip[:2] - self._hole_xy)), tilt

    def _contact_force_n(self) -> float:
        """Total normal force between the peg and the block (N), from MuJoCo's contacts."""
        d, total = self.data, 0.0
        force = np.zeros(6)
        peg, block = self._peg_geom, self._block_body
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            other = g2 if g1 == peg else g1 if g2 == peg else -1
            if other >= 0 and self.model.geom_bodyid[other] == block:
                mujoco.mj_contactForce(self.model, d, i, force)
                total += float(force[0])
        return total

    def _reset_tracking(self) -> None:
        self._max_depth = -math.inf
        self._max_force = 0.0
        self._at_hole = False
        self._contact_steps = 0
        self._touched = False
        self._lost_steps = 0
        self._contact_changes = 0
        self._in_contact = False
        self._force_n = 0.0

    def _track(self) -> None:
        depth, lateral, _ = self._peg_state()
        self._force_n = self._contact_force_n()
        contact = self._force_n > 0.2
        self._contact_changes += int(contact != self._in_contact and self._touched)
        self._in_contact = contact
        self._touched = self._touched or contact
        self._contact_steps += int(contact)
        self._lost_steps = 0 if contact or not self._touched else self._lost_steps + 1
        self._max_depth = max(self._max_depth, depth)
        self._max_force = max(self._max_force, self._force_n)
        if lateral <= self.task_config.position_tolerance_m and depth > -0.003:
            self._at_hole = True

    def is_success(self) -> bool:
        c = self.task_config
        depth, lateral, tilt = self._peg_state()
        inside = lateral <= self._hole.radius_m - c.peg_radius_m + 2e-4
        return bool(depth >= c.success_depth_frac * c.hole_depth_m and inside and tilt <= c.max_tilt_deg)

    def reached_contact_phase(self) -> bool:
        """The peg got to the hole's entrance: within ``position_tolerance_m`` of its axis, at the top."""
        return self._at_hole

    def failure_category(self) -> str | None:
        if self.is_success():
            return None
        c = self.task_config
        depth, _, tilt = self._peg_state()
        if self._unstable:
            return "unstable_contact"
        if not self._at_hole:
            return "position_error"
        if self._touched and self._lost_steps >= 10 and depth < self._hole.chamfer_depth_m:
            return "lost_contact"  # was at the hole, now lifted off it
        if self._contact_changes > 20:
            return "unstable_contact"
        if tilt > c.max_tilt_deg or self._max_force >= c.jam_force_n:
            return "excess_force_jam"
        return "insufficient_force"

    def task_state(self) -> dict[str, Any]:
        depth, lateral, tilt = self._peg_state()
        return {
            "hole_xy_m": self._hole_xy.copy(),
            "hole_xy_nominal_m": self._hole_xy_nominal.copy(),
            "top_z_m": self._top_z,
            "friction": self._friction,
            "depth_m": depth,
            "depth_frac": depth / self.task_config.hole_depth_m,
            "lateral_offset_m": lateral,
            "tilt_deg": tilt,
            "contact_force_n": self._force_n,
            "max_contact_force_n": self._max_force,
            "in_contact": self._in_contact,
            "phase": self.expert_phase(),
        }

    # ------------------------------------------------------------------ expert
    def visible_world(self) -> PegVisibleWorld:
        """The camera-visible part of this world (nominal hole and height, start pose)."""
        if self._world is None:
            raise RuntimeError("InsertPegEnv.visible_world: call reset() first")
        return self._world

    def make_regulator(self) -> PegRegulator:
        """A fresh feedback-only regulator built from :meth:`visible_world` alone."""
        return PegRegulator(self.task_config.expert, self.visible_world())

    def expert_action(self) -> np.ndarray:
        """The expert's (26,) command: the camera-only plan's pose + the regulator's (Σ, S, Ŵ); one
        regulator update per env step."""
        if self._expert is None or self._plan is None:
            raise RuntimeError("InsertPegEnv.expert_action: call reset() first")
        return self.planned_expert_command(self._plan, self._expert)

    def expert_phase(self) -> int:
        return 0 if self._expert is None else self._expert.phase


def make_env(
    config_overrides: Sequence[str] = (),
    variant: str | None = None,
    *,
    render_images: bool = True,
    image_size: int = 96,
    episode_steps: int | None = None,
    render_mode: str | None = None,
) -> InsertPegEnv:
    """The task with a held-out ``variant`` (see :data:`VARIANTS`) and then ``k=v`` config overrides."""
    from fp2_plugins.mujoco.tasks import configure_task

    cfg = configure_task(
        InsertPegConfig(), VARIANTS, variant, config_overrides, episode_steps=episode_steps, task="insert_peg"
    )
    return InsertPegEnv(cfg, render_images=render_images, image_size=image_size, render_mode=render_mode)
