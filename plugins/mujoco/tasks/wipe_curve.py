"""Wipe Curve (CR task): wipe the marked regions of a curved surface while keeping the force in a band.

Scene: a table with a horizontal cylinder section on it (radius 0.22–0.32 m, its top 5–7 cm above the
table, axis yawed ±0.2 rad) carrying ``n_regions`` dirty patches along the wiping path across its top. Each
patch is drawn as ``region_bins`` thin strips that turn ``clean_rgba`` as the pad wipes them, so images show
progress. The tool is a rod with a round sponge pad (a sphere: one clean contact point on the curve); its
contact with the surface is an explicit pair with a soft ``solreffriction`` (no stick-slip chatter).

Wiping physics: at every 50 Hz step the true pad–surface normal force is read from MuJoCo's contacts; a strip
(bin) is wiped when the contact point passes over it with the normal force inside ``force_band_n`` (the
arc between two consecutive valid samples counts as passed). A region is wiped once ``region_coverage`` of its
bins are. ``score()`` = CR = wiped regions / regions; ``is_success()`` = CR ≥ ``success_completion``.

Randomisation: nominal (visible) radius, bump height, position and yaw from ``rng``; then, from
:meth:`unobservable_rng`, ±``height_dev_m`` of surface height, ±``radius_dev_frac`` of radius, ±1.5 mm of
position and ±``friction_dev_frac`` of friction.

Why force control. The expert's reference (:class:`~.wipe_curve_expert.WipePlan`) is camera-only: the nominal
arc at the nominal height, a function of the visible world and time. Replaying it with S = 0 presses with
``K·Δh`` (1000 N/m × the few unseen mm, below the band's 5 N) or loses contact. The regulator
(:class:`~.wipe_curve_expert.WipeRegulator`) makes the normal a force axis from touch-down on, so the unseen
height never becomes force.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from fp2.control.frames import mat_to_quat
from fp2_plugins.mujoco.arm import ToolGeom, ToolSpec, sliding_contact_xml, table_xml
from fp2_plugins.mujoco.task_catalog import TASKS
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig
from fp2_plugins.mujoco.tasks.wipe_curve_expert import (
    PHASES,
    ArcSurface,
    WipeExpertConfig,
    WipePlan,
    WipeRegulator,
    WipeVisibleWorld,
    rot_z,
)

INSTRUCTION = TASKS["wipe_curve"].instruction
DESCRIPTION = "wipe marked regions of a curved surface while keeping the contact force in a band (CR)"
RGBA = tuple[float, float, float, float]
_DOWN_AT_YAW0 = np.diag([1.0, -1.0, -1.0])  # TCP pointing down, x along the world x
_STRIP_LIFT_M = 0.0006  # strip centre above the surface (visual only)
_STRIP_HALF_THICKNESS_M = 0.0004


@dataclass(frozen=True)
class WipeCurveConfig:
    """Every physical, randomisation, success and expert parameter of Wipe Curve (SI units)."""

    episode_steps: int = 400  # 50 Hz (8 s)
    table_top_z_m: float = 0.25
    # Nominal (visible) randomisation.
    radius_range_m: tuple[float, float] = (0.22, 0.32)
    bump_height_range_m: tuple[float, float] = (0.05, 0.07)  # surface top above the table
    center_x_range_m: tuple[float, float] = (0.45, 0.55)
    center_y_range_m: tuple[float, float] = (-0.05, 0.05)
    # Axis yaw about z: ~90 deg puts the axis along the base x, so the wipe runs sideways (along +y), where
    # the arm's reach does not change with the tool's tilt.
    yaw_range_rad: tuple[float, float] = (1.37, 1.77)
    surface_half_length_m: float = 0.08  # along the cylinder axis
    start_offset_m: tuple[float, float, float] = (0.02, 0.03, 0.02)  # ± spread of the start TCP position
    start_height_m: float = 0.1  # start TCP height above the path start
    # Marked regions along the path (arc length, centred on the top).
    n_regions: int = 6
    region_length_m: float = 0.03
    region_gap_m: float = 0.012
    region_width_m: float = 0.04
    region_bins: int = 6
    region_coverage: float = 0.8  # fraction of a region's bins that makes it wiped
    # Contact physics.
    friction: float = 0.5
    solreffriction: str = "0.5 1"
    contact_solref: tuple[float, float] = (0.02, 1.0)  # pad–surface normal contact (timeconst s, dampratio)
    # Unobservable deviations (uniform ±).
    height_dev_m: float = 0.004
    radius_dev_frac: float = 0.03
    position_dev_m: float = 0.0015
    friction_dev_frac: float = 0.3
    # Success and failure analysis.
    force_band_n: tuple[float, float] = (5.0, 15.0)
    contact_min_n: float = 0.5
    success_completion: float = 0.99
    near_surface_m: float = 0.02  # a TCP this close over the path counts towards the contact statistics
    reach_m: float = 0.01  # reached_contact_phase: TCP this close to the (nominal or true) path
    # Appearance.
    surface_rgba: RGBA = (0.82, 0.82, 0.78, 1.0)
    surface_texture: Literal["none", "checker"] = "none"
    texture_rgba2: RGBA = (0.35, 0.35, 0.4, 1.0)
    dirt_rgba: RGBA = (0.45, 0.28, 0.1, 1.0)
    clean_rgba: RGBA = (0.2, 0.75, 0.35, 1.0)
    table_rgba: RGBA = (0.6, 0.45, 0.3, 1.0)
    # Tool: rod + round pad.
    pad_radius_m: float = 0.02
    rod_length_m: float = 0.1
    tool_mass_kg: float = 0.3
    expert: WipeExpertConfig = field(default_factory=WipeExpertConfig)

    def __post_init__(self) -> None:
        for name in ("radius_range_m", "bump_height_range_m", "force_band_n"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"WipeCurveConfig.{name}={getattr(self, name)}: expected 0 < low <= high")
        if self.n_regions < 1 or self.region_bins < 1:
            raise ValueError(
                f"WipeCurveConfig: n_regions={self.n_regions}, region_bins={self.region_bins}: expected >= 1"
            )
        half_path = self.path_length_m / 2 + self.expert.path_margin_m
        if half_path / self.radius_range_m[0] > math.radians(50):
            raise ValueError(
                f"WipeCurveConfig: a {2 * half_path:.3f} m path on radius {self.radius_range_m[0]} m tilts "
                "the tool beyond 50 deg; shorten the regions or raise radius_range_m"
            )
        for c in (self.surface_rgba, self.dirt_rgba, self.clean_rgba, self.table_rgba, self.texture_rgba2):
            if len(c) != 4:
                raise ValueError(f"WipeCurveConfig: colour {c}: expected 4 numbers (rgba)")

    @property
    def path_length_m(self) -> float:
        return self.n_regions * self.region_length_m + (self.n_regions - 1) * self.region_gap_m


VARIANTS: dict[str, tuple[str, ...]] = {
    "color": (
        "surface_rgba=[0.25,0.35,0.62,1]",
        "dirt_rgba=[0.9,0.78,0.15,1]",
        "clean_rgba=[0.9,0.9,0.95,1]",
    ),
    "texture": ("surface_texture=checker",),
    "stiffness": ("contact_solref=[0.06,1]",),  # a foam-covered, softer surface
    "geometry": ("radius_range_m=[0.17,0.2]", "n_regions=5", "region_width_m=0.05"),
    "friction": ("friction=0.8",),
}


def _wipe_pad(cfg: WipeCurveConfig) -> ToolSpec:
    """A rod ending in a round sponge pad; TCP at the pad's far point."""
    r, length = cfg.pad_radius_m, cfg.rod_length_m
    rod = ToolGeom("cylinder", (0.012, length / 2), cfg.tool_mass_kg * 0.6, pos=(0, 0, length / 2))
    pad = ToolGeom(
        "sphere",
        (r,),
        cfg.tool_mass_kg * 0.4,
        pos=(0, 0, length + r / 2),
        rgba=(0.95, 0.85, 0.3, 1.0),
        name="tool_tip",
    )
    return ToolSpec("wipe_pad", (rod, pad), tcp_pos_m=(0, 0, length + 1.5 * r))


def _fmt(xs: Sequence[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in xs)


class WipeCurveEnv(TaskEnv):
    """Wipe Curve as a :class:`TaskEnv`; see the module docstring."""

    def __init__(
        self,
        config: WipeCurveConfig | None = None,
        *,
        render_images: bool = True,
        image_size: int = 96,
        render_mode: str | None = None,
    ) -> None:
        self.task_config = config or WipeCurveConfig()
        c = self.task_config
        base = TaskEnvConfig(
            episode_steps=c.episode_steps,
            render_images=render_images,
            image_height=image_size,
            image_width=image_size,
        )
        super().__init__(base, render_mode=render_mode)
        m = self.model
        self._surface_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "wipe_surface")
        self._surface_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wipe_surface")
        self._tip_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tool_tip")
        self._pair = 0  # the pad–surface pair is the scene's only explicit pair
        self._strips = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wipe_region{k}_bin{j}")
                for k in range(c.n_regions)
                for j in range(c.region_bins)
            ]
        )
        m.pair_solref[self._pair] = c.contact_solref
        if np.any(m.geom_sameframe[self._strips]):
            raise RuntimeError(
                "wipe_curve: region strips compiled as same-frame geoms; their poses would be ignored"
            )
        # Region layout in arc length (true surface), centred on the top.
        starts = -c.path_length_m / 2 + np.arange(c.n_regions) * (c.region_length_m + c.region_gap_m)
        bin_len = c.region_length_m / c.region_bins
        self._bin_lo = (starts[:, None] + np.arange(c.region_bins)[None, :] * bin_len).reshape(-1)
        self._bin_hi = self._bin_lo + bin_len
        self._path = (float(starts[0]), float(starts[-1] + c.region_length_m))
        self._dt_s = self.config.control_substeps * float(m.opt.timestep)
        self._world: WipeVisibleWorld | None = None
        self._plan: WipePlan | None = None
        self._expert: WipeRegulator | None = None
        self._force_buf = np.zeros(6)

    # ------------------------------------------------------------------ scene
    def scene(self) -> SceneSpec:
        c = self.task_config
        r0 = float(np.mean(c.radius_range_m))
        if c.surface_texture == "checker":
            asset = (
                f'<texture name="wipe_surface_tex" type="2d" builtin="checker" '
                f'rgb1="{_fmt(c.surface_rgba[:3])}" rgb2="{_fmt(c.texture_rgba2[:3])}" '
                'width="64" height="64"/>'
                '<material name="wipe_surface_mat" texture="wipe_surface_tex" texrepeat="12 12" '
                'texuniform="true"/>'
            )
            look = 'material="wipe_surface_mat"'
        else:
            asset, look = "", f'rgba="{_fmt(c.surface_rgba)}"'
        # Strips get their pose at reset; a non-zero pos here keeps the compiler from marking them
        # "same frame as the body" (geom_sameframe), which would make MuJoCo ignore geom_pos edits.
        strips = "".join(
            f'<geom name="wipe_region{k}_bin{j}" type="box" size="0.001 0.001 0.001" pos="0 0 0.01" '
            f'quat="0.99 0 0.1 0" contype="0" conaffinity="0" rgba="{_fmt(c.dirt_rgba)}"/>'
            for k in range(c.n_regions)
            for j in range(c.region_bins)
        )
        # Cylinder axis (geom z) along the body's y: rotate -90 deg about x.
        cyl_quat = (math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0)
        surface = (
            f'<body name="wipe_surface" pos="0.5 0 {c.table_top_z_m - 0.2:.6g}">'
            f'<geom name="wipe_surface" type="cylinder" size="{r0:.6g} {c.surface_half_length_m:.6g}" '
            f'quat="{_fmt(cyl_quat)}" {look}/>{strips}</body>'
        )
        world = table_xml(c.table_top_z_m, rgba=c.table_rgba) + surface
        contact = sliding_contact_xml(
            "tool_tip",
            "wipe_surface",
            body1="tool_mount",
            body2="wipe_surface",
            friction=c.friction,
            solreffriction=c.solreffriction,
        )
        return SceneSpec(tool=_wipe_pad(c), worldbody=world, asset=asset, contact=contact)

    def _place_surface(self, surf: ArcSurface, friction: float) -> None:
        """Move and resize the cylinder and its strips to ``surf`` (the true surface)."""
        m, c = self.model, self.task_config
        r = surf.radius_m
        m.body_pos[self._surface_body] = surf.axis_center_m
        m.body_quat[self._surface_body] = mat_to_quat(surf.rot)
        g = self._surface_geom
        m.geom_size[g, :2] = (r, c.surface_half_length_m)
        m.geom_rbound[g] = math.hypot(r, c.surface_half_length_m)
        m.geom_aabb[g] = (0.0, 0.0, 0.0, r, r, c.surface_half_length_m)
        mid = 0.5 * (self._bin_lo + self._bin_hi) / r  # strip centre angles
        rr = r + _STRIP_LIFT_M
        half_len = 0.5 * (self._bin_hi[0] - self._bin_lo[0]) * rr / r
        for gid, th in zip(self._strips, mid, strict=True):
            m.geom_pos[gid] = (rr * math.sin(th), 0.0, rr * math.cos(th))
            m.geom_quat[gid] = (math.cos(th / 2), 0.0, math.sin(th / 2), 0.0)
            m.geom_size[gid] = (half_len, c.region_width_m / 2, _STRIP_HALF_THICKNESS_M)
            m.geom_rgba[gid] = c.dirt_rgba
        m.pair_friction[self._pair, :2] = friction

    # ------------------------------------------------------------------ TaskEnv interface
    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        c = self.task_config
        radius = rng.uniform(*c.radius_range_m)
        bump = rng.uniform(*c.bump_height_range_m)
        center_xy = np.array([rng.uniform(*c.center_x_range_m), rng.uniform(*c.center_y_range_m)])
        yaw = rng.uniform(*c.yaw_range_rad)
        start_offset = rng.uniform(-1.0, 1.0, 3) * np.asarray(c.start_offset_m)
        top_z = c.table_top_z_m + bump
        self.nominal = ArcSurface((*center_xy, top_z - radius), yaw, radius)
        unobs = self.unobservable_rng(rng)
        d_height = unobs.uniform(-1.0, 1.0) * c.height_dev_m
        r_true = radius * (1.0 + unobs.uniform(-1.0, 1.0) * c.radius_dev_frac)
        d_xy = unobs.uniform(-1.0, 1.0, 2) * c.position_dev_m
        self.friction = c.friction * (1.0 + unobs.uniform(-1.0, 1.0) * c.friction_dev_frac)
        self.surface = ArcSurface((*(center_xy + d_xy), top_z + d_height - r_true), yaw, r_true)
        self.deviation = {"height_m": d_height, "radius_frac": r_true / radius - 1.0, "xy_m": d_xy}
        self._place_surface(self.surface, self.friction)
        self._reset_progress()
        start = self.nominal.point(self._path[0] - c.expert.path_margin_m, 0.0, c.start_height_m)
        start_pose = np.concatenate([start + start_offset, mat_to_quat(rot_z(yaw) @ _DOWN_AT_YAW0)])
        self._world = WipeVisibleWorld(
            surface=self.nominal,
            path_m=self._path,
            start_pose=tuple(float(x) for x in start_pose),
            dt_s=self._dt_s,
        )
        self._plan = WipePlan(c.expert, self._world)
        self._expert = self.make_regulator()
        return start_pose

    def _reset_progress(self) -> None:
        n_bins = len(self._strips)
        self._wiped_bins = np.zeros(n_bins, dtype=bool)
        self._region_done = np.zeros(self.task_config.n_regions, dtype=bool)
        self._synced_step = -1
        self._prev_valid_s: float | None = None
        self._reached = False
        self._contact_n = 0.0
        self._contact_s = 0.0  # not NaN: info must compare equal across identical runs
        # Counts over steps with the TCP near the surface over the path: no contact / low / band / high.
        self._counts = np.zeros(4, dtype=np.int64)
        self._band_switches = 0
        self._prev_in_band = False
        self._max_force_n = 0.0

    def _contact(self) -> tuple[float, np.ndarray | None]:
        """Total pad–surface normal force (N) and its force-weighted contact point (world), or (0, None)."""
        d = self.data
        if d.ncon == 0:
            return 0.0, None
        g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        hits = np.flatnonzero(
            ((g1 == self._tip_geom) & (g2 == self._surface_geom))
            | ((g2 == self._tip_geom) & (g1 == self._surface_geom))
        )
        total, point = 0.0, np.zeros(3)
        for i in hits:
            mujoco.mj_contactForce(self.model, d, int(i), self._force_buf)
            fn = max(float(self._force_buf[0]), 0.0)
            total += fn
            point += fn * d.contact.pos[i]
        return (total, point / total) if total > 0 else (0.0, None)

    def _sync(self) -> None:
        """Update the wiping progress once per env step (called lazily by every reader)."""
        if self._synced_step == self._steps:
            return
        self._synced_step = self._steps
        c = self.task_config
        force, point = self._contact()
        self._contact_n = force
        tcp = self.arm.tcp_pose()[:3]
        s_tcp, a_tcp, h_tcp = self.surface.project(tcp)
        lo, hi = self._path
        over = lo - 0.005 <= s_tcp <= hi + 0.005 and abs(a_tcp) <= c.region_width_m / 2 + 0.01
        # Reached: the tool got to the path on the surface the cameras show, or on the true one.
        if over and min(h_tcp, self.nominal.project(tcp)[2]) < c.reach_m:
            self._reached = True
        f_lo, f_hi = c.force_band_n
        in_band = point is not None and f_lo <= force <= f_hi
        if over and self._reached and h_tcp < c.near_surface_m:
            level = 0 if force < c.contact_min_n else 1 if force < f_lo else 2 if force <= f_hi else 3
            self._counts[level] += 1
            self._band_switches += int(in_band != self._prev_in_band)
            self._prev_in_band = in_band
            self._max_force_n = max(self._max_force_n, force)
        if point is None:
            self._contact_s = 0.0
            self._prev_valid_s = None
            return
        s_c, a_c, _ = self.surface.project(point)
        self._contact_s = s_c
        if not (in_band and abs(a_c) <= c.region_width_m / 2):
            self._prev_valid_s = None
            return
        s0 = s_c if self._prev_valid_s is None or abs(s_c - self._prev_valid_s) > 0.02 else self._prev_valid_s
        new = (self._bin_hi >= min(s0, s_c)) & (self._bin_lo <= max(s0, s_c)) & ~self._wiped_bins
        self._prev_valid_s = s_c
        if not new.any():
            return
        self._wiped_bins |= new
        coverage = self._wiped_bins.reshape(c.n_regions, c.region_bins).mean(axis=1)
        self._region_done = coverage >= c.region_coverage - 1e-9
        clean = new | np.repeat(self._region_done, c.region_bins)
        self.model.geom_rgba[self._strips[clean]] = c.clean_rgba

    def score(self) -> float:
        self._sync()
        return float(self._region_done.mean())

    def is_success(self) -> bool:
        return self.score() >= self.task_config.success_completion

    def visible_world(self) -> WipeVisibleWorld:
        """The camera-visible part of this world (nominal surface, path, start pose)."""
        if self._world is None:
            raise RuntimeError("WipeCurveEnv.visible_world: call reset() first")
        return self._world

    def make_regulator(self) -> WipeRegulator:
        """A fresh feedback-only regulator built from :meth:`visible_world` alone."""
        return WipeRegulator(self.task_config.expert, self.visible_world())

    def expert_action(self) -> np.ndarray:
        """The expert's (26,) command: the camera-only plan's pose + the regulator's (Σ, S, Ŵ); one
        regulator update per env step."""
        if self._expert is None or self._plan is None:
            raise RuntimeError("WipeCurveEnv.expert_action: call reset() first")
        return self.planned_expert_command(self._plan, self._expert)

    def expert_phase(self) -> int:
        return 0 if self._expert is None else self._expert.phase

    def reached_contact_phase(self) -> bool:
        self._sync()
        return self._reached

    def failure_category(self) -> str | None:
        """None on success; else why: never got to the surface (position), or how the contact went wrong."""
        if self.is_success():
            return None
        if self._unstable:
            return "unstable_contact"
        if not self._reached:
            return "position_error"
        no_contact, low, band, high = (int(x) for x in self._counts)
        total = no_contact + low + band + high
        if total == 0 or (no_contact + low + high) / total < 0.1:
            return "position_error"  # the force was right wherever the tool went: it missed regions
        if band / total >= 0.3 and self._band_switches >= 8:
            return "unstable_contact"  # in and out of the band: chattering or bouncing contact
        worst = int(np.argmax([no_contact, low, high]))
        return ("lost_contact", "insufficient_force", "excess_force_jam")[worst]

    def task_state(self) -> dict[str, Any]:
        self._sync()
        c = self.task_config
        coverage = self._wiped_bins.reshape(c.n_regions, c.region_bins).mean(axis=1)
        return {
            "surface_axis_center": np.asarray(self.surface.axis_center_m, dtype=np.float64),
            "surface_yaw_rad": self.surface.yaw_rad,
            "surface_radius_m": self.surface.radius_m,
            "nominal_axis_center": np.asarray(self.nominal.axis_center_m, dtype=np.float64),
            "nominal_radius_m": self.nominal.radius_m,
            "height_deviation_m": float(self.deviation["height_m"]),
            "radius_deviation_frac": float(self.deviation["radius_frac"]),
            "friction": self.friction,
            "contact_force_n": self._contact_n,
            "in_contact": self._contact_n > 0.0,
            "contact_arc_m": self._contact_s,  # arc coordinate of the contact point (0 without contact)
            "max_force_n": self._max_force_n,
            "region_coverage": coverage,
            "regions_wiped": self._region_done.copy(),
            "completion": float(self._region_done.mean()),
            "contact_counts": self._counts.copy(),  # none / low / band / high while over the path
            "reached_contact": self._reached,
            "phase": self.expert_phase(),
            "phase_name": PHASES[self.expert_phase()],
        }


def make_env(
    config_overrides: Sequence[str] = (),
    variant: str | None = None,
    *,
    render_images: bool = True,
    image_size: int = 96,
    episode_steps: int | None = None,
    render_mode: str | None = None,
) -> WipeCurveEnv:
    """Wipe Curve with a held-out ``variant``'s overrides first, then ``config_overrides`` (``k=v``)."""
    from fp2_plugins.mujoco.tasks import configure_task

    cfg = configure_task(
        WipeCurveConfig(), VARIANTS, variant, config_overrides, episode_steps=episode_steps, task="wipe_curve"
    )
    return WipeCurveEnv(cfg, render_images=render_images, image_size=image_size, render_mode=render_mode)
