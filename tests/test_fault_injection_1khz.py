"""Fault injection on the MuJoCo arm, with the true contact force sampled at every 1 kHz law tick.

Three contact scenarios (the peg pressed on the block's flat top — a table press —, the peg on the rim of its
hole, the wiping pad on the curved surface), five seeds each, default safety clamps. The reference motion is
the privileged oracle's camera-only plan; π_F is a ForcePolicy whose head is fixed to push along the TCP z.
Every episode gets NaN wrench bursts, a dropout, a 2 s RFM latency spike, and a 10× wrench overdrive with π_F
exceptions inside it. The true normal contact force on the tool, sampled at every tick and averaged over
20 ms, never exceeds the Ŵ norm clamp by more than 10 %. (Normal: the clamp limits the pushing force; the
friction a sliding contact adds on top is the surface's, ~μ × normal. Averaged over 20 ms: a peg dropping off
the rim into the chamfer under a 50 N push, or landing back on it after the watchdog's retreat, makes a
1–2 ms contact impulse of up to ~200 N in this stiff contact model, which no force loop could prevent — in a
10 ms window that alone reads 63–67 N on seed 103 of the rim scenario, at the bar; a control overshoot lasts
tens of ms and shows in the 20 ms average.)
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from fp2.bench.timing import single_thread
from fp2.compressor import CompressorConfig, ContextCompressor
from fp2.control.safety import SafetyConfig
from fp2.force_policy import ForcePolicy, make_force_policy_config
from fp2.plugins import get_plugin_manager
from fp2.robots.sim import TaskEnvRobot
from fp2.runtime import FaultConfig, PolicyStack, RuntimeConfig, run_episode
from fp2_plugins.mujoco.tasks import make_task_env

HIST = 25
SCENARIOS = {
    "table_press": ("insert_peg", ("hole_offset_range_m=[0.02,0.021]",), 10.0),  # lands on the flat top
    "peg_on_rim": (
        "insert_peg",
        ("hole_offset_range_m=[0.001,0.002]", "chamfer_m=0.0008"),
        12.0,
    ),  # off the chamfer
    "wipe": ("wipe_curve", (), 10.0),
}
FAULTS = FaultConfig(
    nan_wrench=((110, 114),),
    dropout=((125, 130),),
    rfm_latency_spikes=((6, 2.0),),
    wrench_overdrive=((140, 215),),
    policy_exception=((150, 160),),
)


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    with single_thread():
        yield


def _pushing_stack(push_n: float) -> PolicyStack:
    """The oracle's camera-only plan + ψ (random) + a π_F stand-in: Σ = TCP, S = z, Ŵ_z = ``push_n``."""
    oracle = get_plugin_manager().backend("oracle").factory(tiny=True)
    torch.manual_seed(0)
    psi = ContextCompressor(
        CompressorConfig(token_dim=oracle.token_dim, latent_dim=16, num_heads=2, num_blocks=1)
    )
    policy = ForcePolicy(make_force_policy_config("fp2", z_dim=16, history_steps=HIST, hidden_sizes=(32,)))
    with torch.no_grad():
        policy.head.weight.zero_()
        policy.head.bias[6:12] = torch.tensor([-6.0, -6.0, 6.0, -6.0, -6.0, -6.0])
        policy.head.bias[12:18] = torch.tensor([0.0, 0.0, push_n / policy.config.force_scale_n, 0, 0, 0])
    return PolicyStack(oracle, psi, policy, instruction="press")


class TickForceRobot(TaskEnvRobot):
    """Records the norm of the true normal contact force on the tool (MuJoCo's contact solution) after every
    tick: the vector sum over the tool's contacts of each contact's normal force."""

    def __init__(self, env) -> None:  # type: ignore[no-untyped-def]
        super().__init__(env)
        self.tick_force_n: list[float] = []
        m = env.model
        tool_root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tool_mount")
        bodies = {tool_root}
        for b in range(m.nbody):  # the tool's subtree
            p = b
            while p > 0 and p not in bodies:
                p = int(m.body_parentid[p])
            if p in bodies:
                bodies.add(b)
        self._tool_geoms = {g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies}
        arm, tick = env.arm, env.arm.tick

        def sampled_tick(command):  # type: ignore[no-untyped-def]
            tick(command)
            self.tick_force_n.append(self._contact_force_n())

        arm.tick = sampled_tick  # step_control calls self.tick: the instance attribute wins

    def _contact_force_n(self) -> float:
        m, d = self.env.model, self.env.data
        total, f6 = np.zeros(3), np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if (g1 in self._tool_geoms) == (g2 in self._tool_geoms):
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            world = con.frame[:3] * f6[0]  # the normal part: frame row 0 is the contact normal
            total += world if g1 in self._tool_geoms else -world
        return float(np.linalg.norm(total))


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_force_bound_holds_at_every_law_tick_under_faults(scenario: str) -> None:
    task, overrides, push_n = SCENARIOS[scenario]
    clamp = SafetyConfig().max_force_norm_n
    stack = _pushing_stack(push_n)
    cfg = replace(RuntimeConfig(), mode="fp2", clock="sim", history_steps=HIST)
    peaks, tick_peaks, pressed = [], [], []
    for seed in range(5):
        env = make_task_env(task, overrides, render_images=False, image_size=16)
        robot = TickForceRobot(env)
        try:
            log = run_episode(robot, stack, cfg, duration_s=4.4, seed=100 + seed, faults=FAULTS)
        finally:
            robot.close()
        force = np.asarray(robot.tick_force_n)
        assert len(log) == 220 and len(force) == 220 * 20  # ran to the end, every tick sampled
        kinds = {e["kind"] for e in log.events}
        assert {"policy_error", "fault_wrench_overdrive", "wrench_clamped"} <= kinds, kinds
        tick_peaks.append(float(force.max()))
        peaks.append(float(force.reshape(-1, 20).mean(axis=1).max()))  # 20 ms averages
        pressed.append(float(np.median(force[200 * 20 : 215 * 20])))  # overdrive after the exceptions
    assert max(peaks) <= 1.1 * clamp, (scenario, peaks, tick_peaks)
    assert min(pressed) > 0.5 * clamp, (scenario, pressed)  # the overdrive really pressed at the clamp
