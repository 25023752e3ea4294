"""The safety layer between π_F and the control law: clamps, hysteresis, contact gate, watchdog, fallbacks."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from fp2.control.frames import quat_to_mat
from fp2.control.quat import quat_exp
from fp2.control.safety import (
    EVENT_KINDS,
    PolicyCommand,
    SafeCommand,
    SafetyConfig,
    SafetyLayer,
    SensorReading,
)

DT = 0.02  # 50 Hz
Z_FORCE = np.array([0, 0, 1.0, 0, 0, 0])


def reading(
    force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), pos=(0.4, 0.0, 0.3)
) -> SensorReading:
    return SensorReading(np.r_[force, torque], np.array(pos, dtype=float), np.array(quat, dtype=float))


def policy(prob=Z_FORCE, wrench=(0, 0, 10.0, 0, 0, 0), sigma=None) -> PolicyCommand:
    return PolicyCommand(
        np.eye(3) if sigma is None else sigma, np.asarray(prob, float), np.asarray(wrench, float)
    )


def kinds(events) -> list[str]:
    return [e.kind for e in events]


class Clock:
    """Runs a layer at 50 Hz with fresh context, so tests read like a timeline."""

    def __init__(self, layer: SafetyLayer) -> None:
        self.layer, self.t = layer, 0.0
        layer.notify_context(0.0)

    def step(self, cmd, meas, *, context: bool = True):
        self.t += DT
        if context:
            self.layer.notify_context(self.t)
        return self.layer.filter(cmd, meas, self.t)


def in_force_mode(layer: SafetyLayer) -> Clock:
    """In contact (5 N) with z force-controlled after the on-debounce."""
    clock = Clock(layer)
    for _ in range(layer.config.mask_on_steps):
        out, _ = clock.step(policy(), reading(force=(0, 0, 5.0)))
    assert out.selection[2] == 1.0 and out.mode == "nominal"
    return clock


# Tests that pin Ŵ right after an axis switches to force run without the rate limit (tested on its own).
NO_RAMP = {"max_force_rate_nps": 1e9, "max_torque_rate_nmps": 1e9}


def test_nominal_command_after_debounce_and_contact() -> None:
    clock = Clock(SafetyLayer(SafetyConfig(**NO_RAMP)))
    outs = [clock.step(policy(), reading(force=(0, 0, 5.0))) for _ in range(4)]
    assert [o.selection[2] for o, _ in outs] == [0.0, 0.0, 1.0, 1.0]
    assert kinds(outs[0][1]) == ["mask_debounced"] and kinds(outs[2][1]) == ["mask_switched"]
    cmd, events = outs[3]
    assert events == [] and isinstance(cmd, SafeCommand)
    np.testing.assert_array_equal(cmd.wrench_des, [0, 0, 10.0, 0, 0, 0])
    np.testing.assert_array_equal(cmd.sigma_rel, np.eye(3))
    assert cmd.stiffness_scale == 1.0 and not cmd.hold_reference and not cmd.reference_offset_base_m.any()


def test_ten_times_limit_wrench_is_clamped() -> None:
    cfg = SafetyConfig(**NO_RAMP)
    clock = in_force_mode(SafetyLayer(cfg))
    huge = 10.0 * np.asarray(cfg.max_wrench)
    for _ in range(cfg.mask_on_steps):  # all six axes force-controlled
        cmd, events = clock.step(policy(prob=np.ones(6), wrench=huge), reading(force=(0, 0, 5.0)))
    assert np.all(cmd.selection == 1.0)
    assert "wrench_clamped" in kinds(events)
    assert np.linalg.norm(cmd.wrench_des[:3]) == pytest.approx(cfg.max_force_norm_n)
    assert np.linalg.norm(cmd.wrench_des[3:]) == pytest.approx(cfg.max_torque_norm_nm)
    assert np.all(np.abs(cmd.wrench_des) <= np.asarray(cfg.max_wrench) + 1e-12)
    # a single axis keeps its direction and sign
    cmd, _ = clock.step(policy(wrench=(0, 0, -1000.0, 0, 0, 0)), reading(force=(0, 0, 5.0)))
    np.testing.assert_allclose(cmd.wrench_des, [0, 0, -cfg.max_wrench[2], 0, 0, 0])


def _switches(sel: np.ndarray) -> int:
    return int(np.abs(np.diff(sel)).sum())


def test_wrench_growth_is_rate_limited_and_drops_at_once() -> None:
    """A step in Ŵ (π_F switching on, an overdrive) becomes a max_force_rate_nps ramp; a drop is immediate."""
    cfg = SafetyConfig()
    clock = in_force_mode(SafetyLayer(cfg))
    forces = [clock.step(policy(wrench=(0, 0, 40.0, 0, 0, 0)), reading(force=(0, 0, 5.0)))[0].wrench_des[2]]
    for _ in range(20):
        forces.append(
            clock.step(policy(wrench=(0, 0, 40.0, 0, 0, 0)), reading(force=(0, 0, 5.0)))[0].wrench_des[2]
        )
    steps = np.diff(forces)
    assert steps.max() <= cfg.max_force_rate_nps * DT + 1e-9 and forces[-1] == pytest.approx(40.0)
    cmd, _ = clock.step(policy(wrench=(0, 0, 2.0, 0, 0, 0)), reading(force=(0, 0, 5.0)))
    assert cmd.wrench_des[2] == pytest.approx(2.0)


def test_hysteresis_no_chatter_near_half() -> None:
    rng = np.random.default_rng(0)
    layer = SafetyLayer(SafetyConfig(require_contact=False))
    clock = Clock(layer)
    p_uniform = 0.5 + rng.uniform(-0.08, 0.08, size=500)
    sel = np.array(
        [clock.step(policy(prob=[0, 0, p, 0, 0, 0]), reading())[0].selection[2] for p in p_uniform]
    )
    assert _switches(sel) == 0 and _switches((p_uniform > 0.5).astype(float)) > 100
    # Gaussian noise that does cross the thresholds now and then: rare switches, each state held a while
    p_gauss = np.clip(0.5 + rng.normal(scale=0.15, size=1000), 0, 1)
    sel = np.array([clock.step(policy(prob=[0, 0, p, 0, 0, 0]), reading())[0].selection[2] for p in p_gauss])
    raw = _switches((p_gauss > 0.5).astype(float))
    assert _switches(sel) <= raw / 20
    runs = np.diff(np.flatnonzero(np.diff(sel)))
    assert runs.size == 0 or runs.min() >= min(layer.config.mask_on_steps, layer.config.mask_off_steps)


def test_mask_needs_n_on_and_m_off_steps() -> None:
    cfg = SafetyConfig(require_contact=False, mask_on_steps=3, mask_off_steps=5)
    clock = Clock(SafetyLayer(cfg))
    on = [
        clock.step(policy(prob=[0, 0, p, 0, 0, 0]), reading())[0].selection[2] for p in (0.9, 0.9, 0.2, 0.9)
    ]
    assert on == [0, 0, 0, 0]  # the dip below the on-threshold restarts the count
    on = [clock.step(policy(prob=[0, 0, 0.9, 0, 0, 0]), reading())[0].selection[2] for _ in range(2)]
    assert on == [0, 1]
    off = [clock.step(policy(prob=[0, 0, 0.1, 0, 0, 0]), reading())[0].selection[2] for _ in range(5)]
    assert off == [1, 1, 1, 1, 0]


def test_contact_gate_searches_with_bounded_force_and_travel() -> None:
    """Before contact a force axis is a guarded search: Ŵ capped at search_force_n, and once the TCP has
    moved search_travel_m along the searching axes the axis holds position until contact. A surface the
    reference stops short of (Wipe Curve's lower-than-nominal worlds) is found this way."""
    cfg = SafetyConfig(mask_on_steps=1, **NO_RAMP)
    clock = Clock(SafetyLayer(cfg))
    z = 0.3
    clock.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(pos=(0.4, 0, z)))  # the rate limit's first step
    for _ in range(5):  # π_F asks for 10 N on z in free space: searching with the capped force
        z -= 0.002
        cmd, events = clock.step(
            policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(force=(0, 0, 0.5), pos=(0.4, 0, z))
        )
        assert cmd.selection[2] == 1.0 and cmd.wrench_des[2] == pytest.approx(cfg.search_force_n)
        assert "contact_gate" in kinds(events)
    # sideways motion (position axes) is not search travel
    cmd, _ = clock.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(pos=(0.45, 0.02, z)))
    assert cmd.selection[2] == 1.0
    while 0.3 - z < cfg.search_travel_m - 1e-9:  # the travel runs out: position mode ...
        z -= 0.002
        cmd, events = clock.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(pos=(0.4, 0, z)))
    assert not cmd.selection.any() and not cmd.wrench_des.any() and "contact_gate" in kinds(events)
    cmd, _ = clock.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(pos=(0.4, 0, 0.3)))
    assert not cmd.selection.any()  # ... and stays there when the reference pulls the TCP back
    cmd, events = clock.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(force=(0, 0, 2.5)))
    assert cmd.selection[2] == 1.0 and cmd.wrench_des[2] == 10.0 and "contact_gate" not in kinds(events)
    # light touch between the two thresholds keeps contact; below the release threshold it ends after N steps
    for _ in range(30):
        assert clock.step(policy(), reading(force=(0, 0, 1.5)))[0].selection[2] == 1.0
    out = [clock.step(policy(), reading(force=(0, 0, 0.2)))[0] for _ in range(cfg.contact_release_steps)]
    assert [o.wrench_des[2] for o in out] == [10.0] * (cfg.contact_release_steps - 1) + [cfg.search_force_n]
    # contact lost: a fresh search (full travel again) with the capped force
    assert out[-1].selection[2] == 1.0
    blocked = Clock(SafetyLayer(SafetyConfig(search_travel_m=0.0, **NO_RAMP)))
    for _ in range(5):  # no search at all: force axes wait for contact in position mode
        cmd, _ = blocked.step(policy(prob=[0, 0, 1.0, 0, 0, 0]), reading(force=(0, 0, 0.5)))
        assert not cmd.selection.any() and not cmd.wrench_des.any()
    ungated = Clock(SafetyLayer(SafetyConfig(require_contact=False, **NO_RAMP)))
    for _ in range(3):
        cmd, _ = ungated.step(policy(), reading())
    assert cmd.selection[2] == 1.0 and cmd.wrench_des[2] == 10.0


def test_only_pushing_force_axes_search_before_contact() -> None:
    """An axis meant to comply once in contact (Ŵ ≈ 0: an insertion's x/y) and every torque axis hold position
    in free space; only the axis that pushes searches. Nothing pushes: all hold position until contact."""
    clock = Clock(SafetyLayer(SafetyConfig(mask_on_steps=1, **NO_RAMP)))
    comply_xy = policy(prob=[1.0, 1.0, 1.0, 1.0, 0, 0], wrench=(0.3, -0.2, 8.0, 0.5, 0, 0))
    clock.step(comply_xy, reading())
    cmd, _ = clock.step(comply_xy, reading())
    np.testing.assert_array_equal(cmd.selection, [0, 0, 1, 0, 0, 0])
    np.testing.assert_allclose(cmd.wrench_des, [0, 0, 3.0, 0, 0, 0])
    cmd, _ = clock.step(policy(prob=[1.0, 1.0, 1.0, 0, 0, 0], wrench=(0.3, -0.2, 1.0, 0, 0, 0)), reading())
    assert not cmd.selection.any() and not cmd.wrench_des.any()
    cmd, _ = clock.step(comply_xy, reading(force=(0, 0, 3.0)))  # in contact: everything π_F asked for
    np.testing.assert_array_equal(cmd.selection, [1, 1, 1, 1, 0, 0])


def test_contact_search_takes_over_where_the_reference_stops() -> None:
    """With the reference given (the runtime gives it): while it moves or leads the TCP towards the contact
    the approach stays in position mode; once it has stopped and the TCP has caught up, the force axis
    searches on past it, and
    after search_travel_m past it holds position until contact."""
    cfg = SafetyConfig(mask_on_steps=1, **NO_RAMP)
    layer = SafetyLayer(cfg)
    layer.notify_context(0.0)
    t, ask = 0.0, policy(prob=[0, 0, 1.0, 0, 0, 0], wrench=(0, 0, -10.0, 0, 0, 0))  # push along −z

    def step(tcp_z: float, ref_z: float) -> SafeCommand:
        nonlocal t
        t += DT
        layer.notify_context(t)
        return layer.filter(ask, reading(pos=(0.4, 0, tcp_z)), t, reference_pos=np.array([0.4, 0, ref_z]))[0]

    for k in range(10):  # the reference descends 2 mm per step, the TCP 10 mm behind it: position mode
        assert not step(0.31 - 0.002 * k, 0.30 - 0.002 * k).selection.any()
    for k in range(10, 14):  # the TCP on a reference still moving: no search overtakes it
        assert not step(0.30 - 0.002 * k, 0.30 - 0.002 * k).selection.any()
    ref_z = 0.28  # the reference has stopped short of the surface; the TCP catches up
    assert not step(ref_z + 0.003, ref_z).selection.any()
    assert step(ref_z + 0.0005, ref_z).wrench_des[2] == pytest.approx(-cfg.search_force_n)
    for extra in np.arange(0.002, 0.03, 0.002):  # the search goes on past the reference, then stops
        cmd = step(ref_z - extra, ref_z)
        assert cmd.selection[2] == (1.0 if extra < cfg.search_travel_m - 1e-9 else 0.0), extra
    assert not step(ref_z, ref_z).selection.any()  # spent: position mode until contact


def test_watchdog_scales_then_trips_and_retreats() -> None:
    cfg = SafetyConfig(**NO_RAMP)
    layer = SafetyLayer(cfg)
    clock = in_force_mode(layer)
    cmd, events = clock.step(policy(), reading(force=(0, 0, 70.0)))  # half way between soft 60 and hard 80
    assert cmd.selection[2] == 1.0 and cmd.wrench_des[2] == pytest.approx(5.0)
    assert "force_watchdog" in kinds(events)
    # hard limit with a rotated TCP and Σ: position mode, retreat along −Σz expressed in the base frame
    tcp_q = quat_exp(np.array([0.3, -0.5, 0.2]))
    sigma = quat_to_mat(quat_exp(np.array([0.0, 0.4, 0.0])))
    sigma_z_base = quat_to_mat(tcp_q) @ sigma[:, 2]
    cmd, events = clock.step(policy(sigma=sigma), reading(force=(0, 0, 120.0), quat=tcp_q))
    assert "force_watchdog" in kinds(events) and cmd.mode == "watchdog"
    assert not cmd.selection[:3].any() and not cmd.wrench_des[:3].any()
    offsets = [cmd.reference_offset_base_m]
    for _ in range(cfg.retreat_ramp_steps + 3):
        cmd, _ = clock.step(policy(sigma=sigma), reading(force=(0, 0, 50.0), quat=tcp_q))
        offsets.append(cmd.reference_offset_base_m)
    assert np.linalg.norm(offsets[0]) == pytest.approx(cfg.retreat_distance_m / cfg.retreat_ramp_steps)
    np.testing.assert_allclose(offsets[-1], -cfg.retreat_distance_m * sigma_z_base, atol=1e-12)
    assert not cmd.selection[:3].any()  # still latched: below soft, but not for long enough yet
    for _ in range(cfg.watchdog_release_steps + cfg.retreat_ramp_steps):
        cmd, events = clock.step(policy(sigma=sigma), reading(force=(0, 0, 5.0), quat=tcp_q))
    assert cmd.selection[2] == 1.0 and cmd.mode == "nominal" and not cmd.reference_offset_base_m.any()
    assert any(e.kind == "force_watchdog" and "released" in e.detail for e in layer.events)


def test_watchdog_hold_mode_and_torque_limit() -> None:
    cfg = SafetyConfig(watchdog_action="hold", require_contact=False)
    clock = in_force_mode(SafetyLayer(cfg))
    cmd, events = clock.step(policy(prob=np.ones(6)), reading(force=(0, 0, 5.0), torque=(0, 12.0, 0)))
    assert cmd.hold_reference and not cmd.reference_offset_base_m.any()
    assert not cmd.selection[3:].any() and "force_watchdog" in kinds(events)


def test_stale_context_holds_compliantly() -> None:
    cfg = SafetyConfig(stale_timeout_s=0.5)
    layer = SafetyLayer(cfg)
    clock = in_force_mode(layer)
    seen = []
    for _ in range(40):  # 0.8 s without a new z / chunk
        cmd, events = clock.step(policy(), reading(force=(0, 0, 5.0)), context=False)
        seen.append((cmd.mode, kinds(events)))
    assert seen[20][0] == "nominal" and seen[-1][0] == "stale"
    assert cmd.hold_reference and cmd.stiffness_scale == cfg.stale_stiffness_scale and not cmd.selection.any()
    assert "stale_context" in seen[-1][1]
    cmd, events = clock.step(policy(), reading(force=(0, 0, 5.0)))  # context is back
    assert "context_restored" in kinds(events) and cmd.mode == "nominal" and not cmd.hold_reference
    assert cmd.selection[2] == 0.0  # force re-enters only through the debounce
    for _ in range(cfg.mask_on_steps - 1):
        cmd, _ = clock.step(policy(), reading(force=(0, 0, 5.0)))
    assert cmd.selection[2] == 1.0


@pytest.mark.parametrize(
    "bad",
    [
        SensorReading(np.full(6, np.nan), np.zeros(3), np.array([1.0, 0, 0, 0])),
        SensorReading(np.r_[0, 0, np.inf, 0, 0, 0], np.zeros(3), np.array([1.0, 0, 0, 0])),
        SensorReading(None, np.zeros(3), np.array([1.0, 0, 0, 0])),
        SensorReading(np.zeros(6), None, np.array([1.0, 0, 0, 0])),
        SensorReading(np.zeros(6), np.zeros(3), np.zeros(4)),
        SensorReading(np.zeros(5), np.zeros(3), np.array([1.0, 0, 0, 0])),
        None,
    ],
    ids=[
        "nan_wrench",
        "inf_wrench",
        "missing_wrench",
        "missing_pose",
        "zero_quat",
        "short_wrench",
        "no_reading",
    ],
)
def test_bad_sensor_burst_holds_impedance(bad, caplog: pytest.LogCaptureFixture) -> None:
    layer = SafetyLayer()
    clock = in_force_mode(layer)
    sigma_before = layer._last_safe.sigma_rel.copy()
    with caplog.at_level(logging.WARNING, logger="fp2.control.safety"):
        for _ in range(5):
            cmd, events = clock.step(policy(), bad)
            assert kinds(events) == ["bad_sensor"]
            assert cmd.mode == "bad_sensor" and cmd.hold_reference and not cmd.selection.any()
            assert not cmd.wrench_des.any() and cmd.stiffness_scale < 1.0
            np.testing.assert_array_equal(cmd.sigma_rel, sigma_before)
    assert (
        sum("bad_sensor" in r.message or "missing" in r.message for r in caplog.records) == 1
    )  # logged once
    cmd, _ = clock.step(policy(), reading(force=(0, 0, 5.0)))  # sensors back: force only after the debounce
    assert cmd.mode == "nominal" and cmd.selection[2] == 0.0
    assert layer.event_counts["bad_sensor"] == 5


class _Garbage:
    sigma_rel = "identity"
    selection = (1, 2)
    wrench_des = object()


@pytest.mark.parametrize(
    "garbage",
    [
        None,
        _Garbage(),
        object(),
        PolicyCommand(np.eye(3), Z_FORCE, np.r_[0, 0, np.nan, 0, 0, 0]),
        PolicyCommand(np.full((3, 3), np.inf), Z_FORCE, np.zeros(6)),
        PolicyCommand(np.eye(3), np.r_[0, 0, 3.2, 0, 0, -4.0], np.zeros(6)),  # logits, not probabilities
        PolicyCommand(np.eye(4), Z_FORCE, np.zeros(6)),
        PolicyCommand(np.eye(3), Z_FORCE, torch.zeros(7)),
    ],
    ids=[
        "none",
        "garbage_types",
        "no_attributes",
        "nan_wrench",
        "inf_sigma",
        "logits",
        "sigma_4x4",
        "wrench_7",
    ],
)
def test_bad_policy_output_falls_back_to_impedance(garbage) -> None:
    layer = SafetyLayer()
    clock = in_force_mode(layer)
    cmd, events = clock.step(garbage, reading(force=(0, 0, 5.0)))
    assert kinds(events) == ["bad_policy_output"] and cmd.mode == "bad_policy"
    assert not cmd.selection.any() and not cmd.wrench_des.any()
    np.testing.assert_array_equal(cmd.sigma_rel, np.eye(3))
    # the watchdog keeps working while the policy output is unusable
    cmd, events = clock.step(garbage, reading(force=(0, 0, 150.0)))
    assert "force_watchdog" in kinds(events) and np.linalg.norm(cmd.reference_offset_base_m) > 0


def test_sigma_reorthonormalised_or_rejected() -> None:
    layer = SafetyLayer(SafetyConfig(require_contact=False))
    clock = Clock(layer)
    good = quat_to_mat(quat_exp(np.array([0.2, 0.1, -0.3])))
    cmd, events = clock.step(policy(sigma=good), reading())
    assert events[0].kind == "mask_debounced" and np.allclose(cmd.sigma_rel, good)
    rng = np.random.default_rng(1)
    cmd, events = clock.step(policy(sigma=good + 0.01 * rng.normal(size=(3, 3))), reading())
    assert "frame_reorthonormalized" in kinds(events)
    np.testing.assert_allclose(cmd.sigma_rel.T @ cmd.sigma_rel, np.eye(3), atol=1e-12)
    assert np.linalg.det(cmd.sigma_rel) > 0 and np.abs(cmd.sigma_rel - good).max() < 0.05
    for bad in (np.diag([1.0, 1.0, -1.0]), np.zeros((3, 3)), 3.0 * np.eye(3)):
        cmd, events = clock.step(policy(sigma=bad), reading())
        assert "frame_fallback" in kinds(events)
        np.testing.assert_allclose(cmd.sigma_rel.T @ cmd.sigma_rel, np.eye(3), atol=1e-12)


class _BrokenSensor:
    @property
    def wrench_base(self) -> np.ndarray:
        raise RuntimeError("driver crashed")


def test_filter_never_raises_and_keeps_an_episode_log() -> None:
    layer = SafetyLayer()
    clock = in_force_mode(layer)
    cmd, events = clock.step(policy(), _BrokenSensor())
    assert kinds(events) == ["internal_error"] and not cmd.selection.any() and cmd.hold_reference
    cmd, events = clock.step(policy(), reading(force=(0, 0, 5.0)), context=True)
    assert cmd.mode == "nominal"
    assert {e.kind for e in layer.events} <= set(EVENT_KINDS)
    assert [e.step for e in layer.events] == sorted(e.step for e in layer.events)
    assert layer.event_counts["internal_error"] == 1
    layer.reset()
    assert layer.events == [] and layer.step == 0 and not layer.event_counts


def test_reads_law_arm_state_and_force_policy_output() -> None:
    from fp2.control.law import ArmState
    from fp2.force_policy.model import ForcePolicyOutput

    state = ArmState(7)
    state.wrench_base[:] = [0, 0, 5.0, 0, 0, 0]
    out = ForcePolicyOutput(
        frame_6d=torch.tensor([[1.0, 0, 0, 0, 1, 0]]),
        frame=torch.eye(3)[None],
        mask_logits=torch.tensor([[-5.0, -5.0, 5.0, -5.0, -5.0, -5.0]]),
        wrench_norm=torch.tensor([[0.0, 0.0, 0.2, 0.0, 0.0, 0.0]]),
        wrench_scale=torch.tensor([50.0, 50.0, 50.0, 5.0, 5.0, 5.0]),
    )
    cmd = PolicyCommand.from_force_policy_output(out)
    assert cmd.selection[2] == pytest.approx(torch.sigmoid(torch.tensor(5.0)).item())
    clock = Clock(SafetyLayer(SafetyConfig(**NO_RAMP)))
    for _ in range(3):
        safe, _ = clock.step(cmd, state)
    assert safe.selection[2] == 1.0 and safe.wrench_des[2] == pytest.approx(10.0)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="mask_off_threshold"):
        SafetyConfig(mask_on_threshold=0.4, mask_off_threshold=0.6)
    with pytest.raises(ValueError, match="watchdog_soft_force_n"):
        SafetyConfig(watchdog_soft_force_n=90.0, watchdog_hard_force_n=80.0)
    with pytest.raises(ValueError, match="max_wrench"):
        SafetyConfig(max_wrench=(1.0, 1.0, 1.0))  # type: ignore[arg-type]
