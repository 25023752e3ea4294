"""Insert EV Charger: push a charger plug into a tilted socket whose detent needs a large axial force.

Physics. The plug is a box rigidly held by the arm (TCP at its front face, TCP z = out of the plug). The
socket is a square bore in a panel tilted ``tilt`` below the horizontal and yawed, so the insertion axis
(socket z, into the panel) points forward and down — never simply vertical. The bore has ``clearance_m`` per
side and a 45° chamfer of ``chamfer_m`` (alignment is easy once at the mouth). Inside, the plug meets the
contact sleeve: a carriage on two slide joints in series along the socket axis (MuJoCo ``frictionloss`` is a
breakaway force: below it the joint holds, above it the joint slides while resisting with that force):

* ``sleeve`` — ``sleeve_travel_m`` of low resistance (the contact springs gripping the pins, ≈ 4–12 N);
* ``latch`` — ``latch_travel_m`` behind it that needs the detent force (28–45 N) to click, then a hard stop.

An interference fit would jam stably in MuJoCo (shared/notes/mujoco.md), hence the joints. Seated = latch
clicked and the plug's face at full depth; a latch that clicked keeps its position (no return spring), so a
plug pulled back out is "lost contact".

Why force control. The camera-only reference (:class:`~.insert_ev_charger_expert.EVPlan`) runs along the
nominal axis to ``expert_enter_beyond_m`` past the nominal seat; pure impedance (S = 0, default
Kp = 1000 N/m) on it stalls at the latch: 1000 N/m × (that overshoot + the latch travel ± the unseen
``socket_depth_jitter_m``) ≈ 9–17 N against a ≥ 28 N detent. The regulator
(:class:`~.insert_ev_charger_expert.EVRegulator`) pushes along the socket axis in force mode and ramps the
force past any detent (55 N, within the law's 60 N per-axis ``max_wrench`` and 80 N
``measured_force_limit_n``), with the lateral axes compliant (force mode, 0 N) so the chamfer centres the
plug, and feels the click from the measured depth alone (never the latch state).

Randomisation. Nominal (visible, from ``rng``): socket position, tilt, yaw, detent and sleeve forces' class,
the start pose. Unobservable (``unobservable_rng``): ±``socket_lateral_jitter_m`` of socket offset across the
axis, ±``socket_depth_jitter_m`` along it, ±``detent_force_jitter`` of the detent, ±``sleeve_friction_jitter``
of the sleeve and ±``friction_jitter`` of the bore's friction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from fp2.control.frames import axis_angle_to_quat, mat_to_quat, quat_error, quat_mul, quat_to_mat
from fp2_plugins.mujoco.arm import ToolGeom, ToolSpec
from fp2_plugins.mujoco.sim_robot import IKError
from fp2_plugins.mujoco.task_catalog import TASKS
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig
from fp2_plugins.mujoco.tasks.insert_ev_charger_expert import PHASES, EVPlan, EVRegulator, EVVisibleWorld

__all__ = [
    "DESCRIPTION",
    "INSTRUCTION",
    "PHASES",
    "VARIANTS",
    "InsertEVChargerConfig",
    "InsertEVChargerEnv",
    "make_env",
]

INSTRUCTION = TASKS["insert_ev_charger"].instruction
DESCRIPTION = (
    "Push a rigidly held EV-charger plug along the axis of a tilted, yawed socket past a spring detent that "
    "needs 28-45 N (partly unobservable) until it clicks and seats; pose replay stalls for lack of force."
)
Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class InsertEVChargerConfig:
    """Every physical, randomisation, expert and success parameter of the task (SI units)."""

    episode_steps: int = 250  # 50 Hz periods (5 s)
    # Nominal socket placement: mouth centre (base frame), axis tilt below horizontal and yaw about z.
    socket_x_range_m: tuple[float, float] = (0.56, 0.64)
    socket_y_range_m: tuple[float, float] = (-0.12, 0.12)
    socket_z_range_m: tuple[float, float] = (0.24, 0.34)
    # Tilt: 52-68° below horizontal = 22-38° off vertical, leaning any way within ±40° of forward (beyond
    # that the Panda's wrist runs into joint 6's limit at the seat).
    socket_tilt_range_deg: tuple[float, float] = (52.0, 68.0)
    socket_yaw_range_deg: tuple[float, float] = (-40.0, 40.0)
    # Start: this far back along the axis, offset across it, tilted off it.
    start_standoff_range_m: tuple[float, float] = (0.09, 0.13)
    start_lateral_m: float = 0.03
    start_tilt_deg: float = 8.0
    # Geometry (socket frame: z into the panel, origin at the mouth centre).
    plug_half_width_m: float = 0.011
    plug_length_m: float = 0.045
    plug_mass_kg: float = 0.25
    clearance_m: float = 0.0015  # per side
    chamfer_m: float = 0.004
    panel_half_size_m: float = 0.06
    bore_depth_m: float = 0.036
    sleeve_depth_m: float = 0.015  # depth of the sleeve's face before it moves
    sleeve_travel_m: float = 0.008
    latch_travel_m: float = 0.003
    # Detent and friction: nominal class from rng, relative jitter unobservable.
    detent_force_range_n: tuple[float, float] = (32.0, 40.0)
    detent_force_jitter: float = 0.12
    sleeve_friction_range_n: tuple[float, float] = (6.0, 9.0)
    sleeve_friction_jitter: float = 0.3
    sleeve_spring_n_per_m: float = 0.0  # pushes the sleeve back out (the "stiffness" variant)
    contact_friction: float = 0.4  # plastic on plastic
    friction_jitter: float = 0.3
    contact_solref: tuple[float, float] = (0.005, 1.0)
    contact_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    # Unobservable socket offset (socket frame).
    socket_lateral_jitter_m: float = 0.002
    socket_depth_jitter_m: float = 0.004
    # Looks.
    plug_rgba: Rgba = (0.1, 0.1, 0.12, 1.0)
    handle_rgba: Rgba = (0.15, 0.45, 0.25, 1.0)
    socket_rgba: Rgba = (0.8, 0.8, 0.82, 1.0)
    sleeve_rgba: Rgba = (0.85, 0.55, 0.1, 1.0)
    socket_texture: bool = False  # checker texture on the panel (the "texture" variant)
    texture_rgb2: tuple[float, float, float] = (0.2, 0.3, 0.6)
    # Expert (camera-only plan + force-feedback regulator): speeds, contact threshold, force ramp.
    expert_approach_speed_mps: float = 0.15
    expert_rotation_rate_radps: float = 1.2
    expert_standoff_m: float = 0.03  # pre-insertion point in front of the mouth
    expert_settle_s: float = 0.3  # the plan waits there this long
    expert_enter_speed_mps: float = 0.04
    expert_enter_beyond_m: float = 0.01  # the plan's enter ends this far past the nominal seat depth
    expert_contact_force_n: float = 3.0
    expert_push_start_n: float = 8.0
    expert_push_rate_nps: float = 60.0
    expert_push_max_n: float = 55.0
    expert_hold_force_n: float = 10.0
    # At the maximum push and no progress for expert_stall_s (wedged on the chamfer): ease off to
    # expert_push_start_n and circle with a lateral force until it advances, then ramp again.
    expert_stall_s: float = 0.2
    expert_stall_tol_m: float = 0.0005
    expert_unjam_progress_m: float = 0.002
    expert_wiggle_max_s: float = 1.2
    expert_wiggle_force_n: float = 5.0
    expert_wiggle_period_s: float = 0.4
    # Seated, felt: >= expert_seat_jump_frac x latch_travel_m deeper since the push passed
    # expert_seat_break_frac x the nominal detent, then at rest (expert_seat_still_s) under the full push.
    expert_seat_still_s: float = 0.1
    expert_seat_break_frac: float = 0.6
    expert_seat_jump_frac: float = 0.7
    # Success and failure analysis.
    seat_tolerance_m: float = 0.0015
    latch_tolerance_m: float = 0.0005
    jam_force_n: float = 75.0

    def __post_init__(self) -> None:
        for name in ("plug_half_width_m", "plug_length_m", "chamfer_m", "sleeve_travel_m", "latch_travel_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"InsertEVChargerConfig.{name}={getattr(self, name)}: expected > 0")
        if self.seat_depth_m + 0.006 > self.bore_depth_m:
            raise ValueError(
                f"InsertEVChargerConfig: bore_depth_m={self.bore_depth_m} must exceed the seat depth "
                f"{self.seat_depth_m:.4f} m + 6 mm (sleeve thickness and back plate)"
            )
        if self.plug_length_m < self.seat_depth_m + 0.01:
            raise ValueError(
                f"InsertEVChargerConfig.plug_length_m={self.plug_length_m}: expected >= seat depth + 10 mm"
            )
        if self.episode_steps < 1:
            raise ValueError(f"InsertEVChargerConfig.episode_steps={self.episode_steps}: expected >= 1")

    @property
    def seat_depth_m(self) -> float:
        """Depth of the plug's face when seated (sleeve and latch at their stops)."""
        return self.sleeve_depth_m + self.sleeve_travel_m + self.latch_travel_m

    @property
    def bore_half_width_m(self) -> float:
        return self.plug_half_width_m + self.clearance_m


VARIANTS: dict[str, tuple[str, ...]] = {
    "color": (
        "plug_rgba=[0.85,0.85,0.2,1]",
        "handle_rgba=[0.6,0.1,0.1,1]",
        "socket_rgba=[0.25,0.25,0.3,1]",
        "sleeve_rgba=[0.2,0.6,0.9,1]",
    ),
    "texture": ("socket_texture=true", "texture_rgb2=[0.7,0.2,0.2]"),
    "stiffness": ("sleeve_spring_n_per_m=400", "contact_solref=[0.012,1]"),
    "geometry": (
        "plug_half_width_m=0.008",
        "chamfer_m=0.003",
        "latch_travel_m=0.004",
        "sleeve_depth_m=0.012",
    ),
    "friction": ("contact_friction=0.8", "sleeve_friction_range_n=[8,11]"),
}


_STAND_HALF_HEIGHT_M = 0.2
# The carriage is light, and MuJoCo's soft constraints scale with the inverse inertia: without armature and
# near-hard impedances its joint limits give way by millimetres at 50 N and the detent creeps under its own
# weight. With these the latch creeps < 0.1 mm in 5 s at a third of its breakaway force.
_CARRIAGE_JOINT = (
    'damping="5" armature="0.5" solreflimit="0.004 1" solimplimit="0.99 0.999 0.001" '
    'solimpfriction="0.9999 0.9999 0.001"'
)


def _fmt(xs: Sequence[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in xs)


def _box(
    name: str, center: Sequence[float], half: Sequence[float], quat: Sequence[float] = (1, 0, 0, 0)
) -> str:
    return (
        f'<geom name="{name}" type="box" pos="{_fmt(center)}" size="{_fmt(half)}" quat="{_fmt(quat)}" '
        f'material="socket_mat" class="socket"/>'
    )


def socket_xml(c: InsertEVChargerConfig) -> str:
    """The socket: a mocap panel with a chamfered square bore and the sleeve + latch carriage inside."""
    h, ch, big, depth = c.bore_half_width_m, c.chamfer_m, c.panel_half_size_m, c.bore_depth_m
    parts: list[str] = []
    # Four sides, each the +x side rotated about the socket axis: a face layer (hole h + chamfer), the bore
    # wall (hole h) behind it and a 45° chamfer block whose slanted face spans (h + ch, 0) → (h, ch).
    t = 0.004  # chamfer block thickness
    tilt = axis_angle_to_quat(np.array([0.0, 1.0, 0.0]), math.pi / 4)  # its z → the slanted face's normal
    normal_in = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    for k in range(4):
        rz = axis_angle_to_quat(np.array([0.0, 0.0, 1.0]), k * math.pi / 2)
        rot = quat_to_mat(rz)
        face_w, wall_w = (big - h - ch) / 2, (big - h) / 2
        # ±x pieces span the whole panel, ±y pieces only the gap between them (no coplanar overlaps).
        face_span, wall_span = (big, big) if k % 2 == 0 else (h + ch, h)
        face_c = rot @ [h + ch + face_w, 0, ch / 2]
        parts.append(_box(f"socket_face{k}", face_c, (face_w, face_span, ch / 2), rz))
        wall_c = rot @ [h + wall_w, 0, (depth + ch) / 2]
        parts.append(_box(f"socket_wall{k}", wall_c, (wall_w, wall_span, (depth - ch) / 2), rz))
        chamfer_c = rot @ (np.array([h + ch / 2, 0.0, ch / 2]) + normal_in * t)
        chamfer_half = (ch / math.sqrt(2), h + ch, t)  # ends flush with the wall: no ledge in the bore
        parts.append(_box(f"socket_chamfer{k}", chamfer_c, chamfer_half, quat_mul(rz, tilt)))
    parts.append(_box("socket_back", (0, 0, depth + 0.003), (big, big, 0.003)))
    sleeve_half = h - 0.001
    # frictionloss here is the range's low end; reset_task sets each episode's drawn value.
    carriage = (
        f'<body name="latch" pos="0 0 0">'
        f'<joint name="latch" type="slide" axis="0 0 1" range="0 {c.latch_travel_m:.6g}" '
        f'frictionloss="{c.detent_force_range_n[0]:.6g}" {_CARRIAGE_JOINT}/>'
        f'<inertial pos="0 0 {c.sleeve_depth_m:.6g}" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>'
        f'<body name="sleeve" pos="0 0 0">'
        f'<joint name="sleeve" type="slide" axis="0 0 1" range="0 {c.sleeve_travel_m:.6g}" '
        f'frictionloss="{c.sleeve_friction_range_n[0]:.6g}" {_CARRIAGE_JOINT} '
        f'stiffness="{c.sleeve_spring_n_per_m:.6g}" springref="0"/>'
        f'<geom name="sleeve_face" type="box" pos="0 0 {c.sleeve_depth_m + 0.002:.6g}" '
        f'size="{sleeve_half:.6g} {sleeve_half:.6g} 0.002" mass="0.05" rgba="{_fmt(c.sleeve_rgba)}" '
        f'class="socket"/>'
        f"</body></body>"
    )
    # A visual stand under the panel (placed at reset; its lower part disappears below the floor).
    stand = (
        f'<body name="socket_stand" mocap="true"><geom name="socket_stand" type="box" '
        f'size="0.02 0.02 {_STAND_HALF_HEIGHT_M:.6g}" rgba="0.3 0.3 0.32 1" contype="0" conaffinity="0"/>'
        f"</body>"
    )
    return f'<body name="socket" mocap="true">{"".join(parts)}{carriage}</body>{stand}'


def plug_tool(c: InsertEVChargerConfig) -> ToolSpec:
    """Handle + box plug along the mount's z; TCP at the plug's front face."""
    contact = f'solref="{_fmt(c.contact_solref)}" solimp="{_fmt(c.contact_solimp)}"'
    handle = ToolGeom(
        "cylinder",
        (0.02, 0.025),
        0.3 * c.plug_mass_kg,
        pos=(0, 0, 0.035),
        rgba=c.handle_rgba,
        name="plug_handle",
    )
    w = c.plug_half_width_m
    plug = ToolGeom(
        "box",
        (w, w, c.plug_length_m / 2),
        0.7 * c.plug_mass_kg,
        pos=(0, 0, 0.06 + c.plug_length_m / 2),
        rgba=c.plug_rgba,
        friction=(0.1, 0.005, 0.0001),  # MuJoCo takes the larger friction: the socket's (randomised) governs
        name="plug",
        extra_attrs=contact,
    )
    return ToolSpec("ev_plug", (handle, plug), tcp_pos_m=(0, 0, 0.06 + c.plug_length_m))


def socket_rotation(tilt_rad: float, yaw_rad: float) -> np.ndarray:
    """(3, 3) socket → base: z = insertion direction (forward and ``tilt`` down), x/y along the bore walls;
    at tilt 90° and yaw 0 it equals the TCP's home orientation (pointing down, x along base x)."""
    home = np.diag([1.0, -1.0, -1.0])
    b = -(math.pi / 2 - tilt_rad)
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    cz, sz = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ home


def _scene_defaults(c: InsertEVChargerConfig) -> str:
    return (
        f'<default class="socket"><geom friction="{c.contact_friction:.6g} 0.005 0.0001" '
        f'solref="{_fmt(c.contact_solref)}" solimp="{_fmt(c.contact_solimp)}"/></default>'
    )


def _scene_assets(c: InsertEVChargerConfig) -> str:
    if not c.socket_texture:
        return f'<material name="socket_mat" rgba="{_fmt(c.socket_rgba)}"/>'
    return (
        f'<texture name="socket_tex" type="cube" builtin="checker" rgb1="{_fmt(c.socket_rgba[:3])}" '
        f'rgb2="{_fmt(c.texture_rgb2)}" width="32" height="32"/>'
        f'<material name="socket_mat" texture="socket_tex" texrepeat="6 6" texuniform="true"/>'
    )


class InsertEVChargerEnv(TaskEnv):
    """The task env (see the module docstring). ``config`` holds every task parameter."""

    def __init__(
        self,
        config: InsertEVChargerConfig | None = None,
        *,
        render_images: bool = True,
        image_size: int = 96,
        render_mode: str | None = None,
    ) -> None:
        self.task_config = config or InsertEVChargerConfig()
        env_cfg = TaskEnvConfig(
            episode_steps=self.task_config.episode_steps,
            render_images=render_images,
            image_height=image_size,
            image_width=image_size,
        )
        super().__init__(env_cfg, render_mode=render_mode)
        m = self.model
        self._socket_mocap = int(m.body_mocapid[m.body("socket").id])
        self._stand_mocap = int(m.body_mocapid[m.body("socket_stand").id])
        self._latch_q = int(m.jnt_qposadr[m.joint("latch").id])
        self._sleeve_q = int(m.jnt_qposadr[m.joint("sleeve").id])
        self._latch_dof = int(m.jnt_dofadr[m.joint("latch").id])
        self._sleeve_dof = int(m.jnt_dofadr[m.joint("sleeve").id])
        sid = m.body("socket").id
        self._socket_geoms = np.flatnonzero(m.geom_bodyid == sid)
        self._socket_geoms = self._socket_geoms[m.geom_contype[self._socket_geoms] > 0]
        self._sleeve_geom = m.geom("sleeve_face").id
        self._plug_geom = m.geom("plug").id
        self._world: EVVisibleWorld | None = None
        self._plan: EVPlan | None = None
        self._expert: EVRegulator | None = None
        self._init_episode_state()

    # ------------------------------------------------------------------ scene and reset
    def scene(self) -> SceneSpec:
        c = self.task_config
        return SceneSpec(
            tool=plug_tool(c),
            worldbody=socket_xml(c),
            asset=_scene_assets(c),
            default=_scene_defaults(c),
            contact='<exclude body1="socket" body2="sleeve"/>',
        )

    def _init_episode_state(self) -> None:
        self.socket_pos_nominal = np.zeros(3)
        self.socket_rot = np.eye(3)
        self.socket_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.socket_pos = np.zeros(3)
        self.detent_force_n = 0.0
        self.sleeve_friction_n = 0.0
        self._tracked_tick = -1
        self._max_axial_force_n = 0.0
        self._at_mouth = False
        self._entered = False
        self._touched_sleeve = False
        self._was_seated = False
        self._contact_flips = 0
        self._in_contact = False

    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        c = self.task_config
        self._init_episode_state()
        # Nominal world (what the cameras see).
        pos = np.array([rng.uniform(*c.socket_x_range_m), rng.uniform(*c.socket_y_range_m), 0.0])
        pos[2] = rng.uniform(*c.socket_z_range_m)
        tilt = math.radians(rng.uniform(*c.socket_tilt_range_deg))
        yaw = math.radians(rng.uniform(*c.socket_yaw_range_deg))
        detent_nominal = rng.uniform(*c.detent_force_range_n)
        sleeve_nominal = rng.uniform(*c.sleeve_friction_range_n)
        standoff = rng.uniform(*c.start_standoff_range_m)
        lateral = rng.uniform(-c.start_lateral_m, c.start_lateral_m, 2)
        tilt_axis = rng.normal(size=3)
        tilt_angle = math.radians(rng.uniform(0.0, c.start_tilt_deg))
        # Deviations the cameras cannot resolve.
        u = self.unobservable_rng(rng)
        offset = np.array(
            [
                *u.uniform(-c.socket_lateral_jitter_m, c.socket_lateral_jitter_m, 2),
                u.uniform(-c.socket_depth_jitter_m, c.socket_depth_jitter_m),
            ]
        )
        self.detent_force_n = detent_nominal * (
            1.0 + u.uniform(-c.detent_force_jitter, c.detent_force_jitter)
        )
        self.sleeve_friction_n = sleeve_nominal * (
            1.0 + u.uniform(-c.sleeve_friction_jitter, c.sleeve_friction_jitter)
        )
        friction = c.contact_friction * (1.0 + u.uniform(-c.friction_jitter, c.friction_jitter))

        self.socket_rot = socket_rotation(tilt, yaw)
        self.socket_pos_nominal = pos
        self.socket_pos = pos + self.socket_rot @ offset
        self.socket_quat = mat_to_quat(self.socket_rot)
        self.data.mocap_pos[self._socket_mocap] = self.socket_pos
        self.data.mocap_quat[self._socket_mocap] = self.socket_quat
        back = self.socket_pos + self.socket_rot[:, 2] * (c.bore_depth_m + 0.02)
        self.data.mocap_pos[self._stand_mocap] = back - np.array([0.0, 0.0, _STAND_HALF_HEIGHT_M])
        self.model.dof_frictionloss[self._latch_dof] = self.detent_force_n
        self.model.dof_frictionloss[self._sleeve_dof] = self.sleeve_friction_n
        self.model.geom_friction[self._socket_geoms, 0] = friction
        self.model.geom_friction[self._sleeve_geom, 0] = friction
        mujoco.mj_forward(self.model, self.data)

        start_rot = quat_to_mat(axis_angle_to_quat(tilt_axis, tilt_angle)) @ self.socket_rot
        start = pos + self.socket_rot @ np.array([lateral[0], lateral[1], -standoff])
        pose = np.concatenate([start, self._reachable_start_quat(start, start_rot, yaw)])
        self._world = EVVisibleWorld(
            socket_pos_m=(float(pos[0]), float(pos[1]), float(pos[2])),
            socket_quat=tuple(float(x) for x in self.socket_quat),
            detent_force_n=float(detent_nominal),
            seat_depth_m=float(c.seat_depth_m),
            latch_travel_m=float(c.latch_travel_m),
            start_pose=tuple(float(x) for x in pose),
            dt_s=self.period_s,
        )
        self._plan = EVPlan(c, self._world)
        self._expert = self.make_regulator()
        return pose

    def _reachable_start_quat(self, pos: np.ndarray, rot: np.ndarray, yaw_rad: float) -> np.ndarray:
        """The start orientation, turned part-way towards pointing straight down where the arm's IK (which
        ``reset`` runs from the home posture) does not converge for it; the approach turns the plug back."""
        target = mat_to_quat(rot)
        down = mat_to_quat(socket_rotation(math.pi / 2, yaw_rad))
        err = quat_error(target, down)
        angle = float(np.linalg.norm(err))
        if angle < 1e-9:
            return target
        for frac in (1.0, 0.75, 0.5, 0.25):
            quat = target if frac == 1.0 else quat_mul(axis_angle_to_quat(err, frac * angle), down)
            try:
                self.arm.solve_ik(pos, quat)
                return quat
            except IKError:
                continue
        return down

    # ------------------------------------------------------------------ state, success, failure analysis
    def plug_in_socket(self) -> np.ndarray:
        """(3,) the plug face centre (TCP) in the true socket frame: lateral x, y and depth z (m)."""
        return self.socket_rot.T @ (self.arm.tcp_pose()[:3] - self.socket_pos)

    def axial_force_n(self) -> float:
        """Measured robot-on-socket force along the insertion axis (N, filtered F/T)."""
        return float(self.arm.wrench_base()[:3] @ self.socket_rot[:, 2])

    def latched(self) -> bool:
        c = self.task_config
        return bool(self.data.qpos[self._latch_q] >= c.latch_travel_m - c.latch_tolerance_m)

    def seated(self) -> bool:
        c = self.task_config
        return self.latched() and bool(self.plug_in_socket()[2] >= c.seat_depth_m - c.seat_tolerance_m)

    def _plug_contact(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            g1, g2 = d.contact.geom1[i], d.contact.geom2[i]
            if self._plug_geom in (g1, g2):
                return True
        return False

    def _track(self) -> None:
        """Per-step bookkeeping for failure analysis (lazy: runs once per simulated state)."""
        tick = round(self.data.time / self.model.opt.timestep)
        if tick == self._tracked_tick:
            return
        self._tracked_tick = tick
        c = self.task_config
        p = self.plug_in_socket()
        self._max_axial_force_n = max(self._max_axial_force_n, self.axial_force_n())
        lateral = float(np.abs(p[:2]).max())
        if p[2] > -0.001 and lateral < c.clearance_m + c.chamfer_m:
            self._at_mouth = True  # within the chamfer's capture: interaction starts here
        if p[2] > c.chamfer_m and lateral < c.clearance_m + 0.0005:
            self._entered = True
        if p[2] > c.sleeve_depth_m - 0.001 or self.data.qpos[self._sleeve_q] > 0.0005:
            self._touched_sleeve = True
        self._was_seated = self._was_seated or self.seated()
        contact = self._plug_contact()
        if self._entered and contact != self._in_contact:
            self._contact_flips += 1
        self._in_contact = contact

    def is_success(self) -> bool:
        self._track()
        return self.seated()

    def reached_contact_phase(self) -> bool:
        self._track()
        return self._at_mouth or self._entered or self._touched_sleeve

    def failure_category(self) -> str | None:
        self._track()
        c = self.task_config
        if self.seated():
            return None
        if self._unstable:
            return "unstable_contact"
        if not self.reached_contact_phase():
            return "position_error"
        if self._was_seated or self.plug_in_socket()[2] < 0.0:
            return "lost_contact"
        if not self._entered or self._max_axial_force_n > c.jam_force_n:
            return "excess_force_jam"  # wedged on the chamfer, or pushed far beyond any detent
        if self._max_axial_force_n >= self.detent_force_n and not self.latched():
            return "excess_force_jam"  # enough force, no progress: jammed in the bore
        if self._contact_flips > 20:
            return "unstable_contact"
        return "insufficient_force"

    def task_state(self) -> dict[str, Any]:
        self._track()
        p = self.plug_in_socket()
        return {
            "socket_pose": np.concatenate([self.socket_pos, mat_to_quat(self.socket_rot)]),
            "socket_pos_nominal": self.socket_pos_nominal.copy(),
            "plug_lateral_m": p[:2].copy(),
            "plug_depth_m": float(p[2]),
            "seat_depth_m": self.task_config.seat_depth_m,
            "sleeve_pos_m": float(self.data.qpos[self._sleeve_q]),
            "latch_pos_m": float(self.data.qpos[self._latch_q]),
            "latched": self.latched(),
            "seated": self.seated(),
            "axial_force_n": self.axial_force_n(),
            "max_axial_force_n": self._max_axial_force_n,
            "detent_force_n": self.detent_force_n,
            "sleeve_friction_n": self.sleeve_friction_n,
            "plug_contact": self._in_contact,
            "phase": self.expert_phase(),
        }

    # ------------------------------------------------------------------ expert
    def visible_world(self) -> EVVisibleWorld:
        """The camera-visible part of this world (nominal socket pose, detent class, start pose)."""
        if self._world is None:
            raise RuntimeError("InsertEVChargerEnv.visible_world: call reset() first")
        return self._world

    def make_regulator(self) -> EVRegulator:
        """A fresh feedback-only regulator built from :meth:`visible_world` alone."""
        return EVRegulator(self.task_config, self.visible_world())

    def expert_action(self) -> np.ndarray:
        """The expert's (26,) command: the camera-only plan's pose + the regulator's (Σ, S, Ŵ); one
        regulator update per env step."""
        if self._expert is None or self._plan is None:
            raise RuntimeError("InsertEVChargerEnv.expert_action: call reset() first")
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
) -> InsertEVChargerEnv:
    """The task with a held-out ``variant`` (see :data:`VARIANTS`) and then ``k=v`` config overrides."""
    from fp2_plugins.mujoco.tasks import configure_task

    cfg = configure_task(
        InsertEVChargerConfig(),
        VARIANTS,
        variant,
        config_overrides,
        episode_steps=episode_steps,
        task="insert_ev_charger",
    )
    return InsertEVChargerEnv(
        cfg, render_images=render_images, image_size=image_size, render_mode=render_mode
    )
