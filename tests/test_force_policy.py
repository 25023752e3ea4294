"""π_F: rotations, every Table II variant, losses, normalisation, overfitting, checkpoints, bad inputs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from fp2.bench.timing import single_thread
from fp2.checkpoint import CheckpointError, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2.force_policy import (
    FORCE_POLICY_VARIANTS,
    ForcePolicy,
    ForcePolicyCapabilityError,
    ForcePolicyConfig,
    ForcePolicyInputs,
    ForcePolicyOutput,
    ForcePolicyTargets,
    NormalizationStats,
    compute_normalization_stats,
    fake_inputs,
    force_policy_loss,
    geodesic_angle_deg,
    load_force_policy,
    make_force_policy_config,
    matrix_to_rot6d,
    rot6d_to_matrix,
    save_force_policy,
)
from fp2.force_policy.rotation import quat_wxyz_to_matrix, random_rotation

TINY = {
    "z_dim": 16,
    "context_dim": 12,
    "context_width": 16,
    "history_steps": 6,
    "hidden_sizes": (32, 32),
    "regen_hidden": 16,
    "image_size": (16, 16),
    "image_channels": (4, 8),
    "image_feature_dim": 8,
}


def tiny_config(variant: str, **over: object) -> ForcePolicyConfig:
    dims = {**TINY, **({"regen_horizon": 3} if variant.endswith("+regen") else {}), **over}
    return make_force_policy_config(variant, **dims)


def build(variant: str, seed: int = 0, **over: object) -> ForcePolicy:
    torch.manual_seed(seed)
    return ForcePolicy(tiny_config(variant, **over))


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def assert_rotations(r: torch.Tensor, atol: float = 1e-5) -> None:
    eye = torch.eye(3).expand_as(r)
    torch.testing.assert_close(r.transpose(-1, -2) @ r, eye, atol=atol, rtol=0)
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(r.shape[:-2]), atol=atol, rtol=0)


def random_targets(
    cfg: ForcePolicyConfig, x: ForcePolicyInputs, n: int, g: torch.Generator
) -> ForcePolicyTargets:
    regen = None
    if cfg.has_regen:
        k = cfg.regen_horizon
        pos = x.proprio_hist[:, -1:, :3] + 0.02 * torch.randn(n, k, 3, generator=g)
        quat = F.normalize(torch.randn(n, k, 4, generator=g), dim=-1)
        regen = torch.cat((pos, quat, torch.rand(n, k, 1, generator=g)), dim=-1)
    return ForcePolicyTargets(
        frame=random_rotation(n, generator=g),
        mask=torch.rand(n, 6, generator=g) > 0.5,
        wrench=torch.randn(n, 6, generator=g) * torch.tensor([20.0, 20, 20, 2, 2, 2]),
        regen_actions=regen,
    )


# --- rotations -------------------------------------------------------------------------------------


def test_rot6d_round_trip_and_orthonormality() -> None:
    g = gen(1)
    r = random_rotation(64, generator=g)
    assert_rotations(r)
    torch.testing.assert_close(rot6d_to_matrix(matrix_to_rot6d(r)), r, atol=1e-6, rtol=0)
    raw = torch.randn(64, 6, generator=g) * 3.0  # arbitrary, unnormalised 6-D vectors
    m = rot6d_to_matrix(raw)
    assert_rotations(m)
    torch.testing.assert_close(m[..., :, 0], F.normalize(raw[:, :3], dim=-1), atol=1e-6, rtol=0)
    torch.testing.assert_close(matrix_to_rot6d(rot6d_to_matrix(matrix_to_rot6d(m))), matrix_to_rot6d(m))


def test_geodesic_angle_known_values() -> None:
    angles = torch.tensor([0.0, 1e-4, 0.01, 1.0, 90.0, 179.0])
    half = torch.deg2rad(angles) / 2
    axis = F.normalize(torch.tensor([1.0, -2.0, 0.5]), dim=0)
    q = torch.cat((torch.cos(half)[:, None], torch.sin(half)[:, None] * axis), dim=-1)
    rot = quat_wxyz_to_matrix(q)
    base = random_rotation(1, generator=gen(2)).expand_as(rot)
    got = geodesic_angle_deg(base, base @ rot)
    torch.testing.assert_close(got, angles, atol=2e-3, rtol=1e-4)
    assert geodesic_angle_deg(base, base).abs().max() < 1e-3
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        rot6d_to_matrix(torch.zeros(2, 5))


# --- variants and shapes ---------------------------------------------------------------------------


@pytest.mark.parametrize("variant", sorted(FORCE_POLICY_VARIANTS))
def test_every_variant_builds_with_correct_shapes(variant: str) -> None:
    policy = build(variant).eval()
    cfg = policy.config
    assert cfg.variant == variant
    out = policy.predict(fake_inputs(cfg, 3, num_tokens=8, latent_len=4, generator=gen()))
    assert out.frame_6d.shape == (3, 6) and out.frame.shape == (3, 3, 3)
    assert out.mask_logits.shape == (3, 6) and out.mask().dtype == torch.bool
    assert out.wrench_norm.shape == (3, 6)
    torch.testing.assert_close(out.desired_wrench() / torch.tensor([50.0] * 3 + [5.0] * 3), out.wrench_norm)
    assert_rotations(out.frame)
    if cfg.has_regen:
        acts = out.regen_actions
        assert acts.shape == (3, cfg.regen_horizon, 8)
        torch.testing.assert_close(acts[..., 3:7].norm(dim=-1), torch.ones(3, cfg.regen_horizon))
    else:
        with pytest.raises(ForcePolicyCapabilityError, match="re-generation"):
            _ = out.regen_actions


@pytest.mark.parametrize("variant", ["fp2", "avgpool_wp+regen", "fp2_wrist", "z_only+regen"])
def test_every_parameter_gets_a_gradient(variant: str) -> None:
    policy = build(variant)
    x = fake_inputs(policy.config, 4, num_tokens=8, generator=gen())
    loss, _ = force_policy_loss(policy(x), random_targets(policy.config, x, 4, gen(1)), policy.config)
    loss.backward()
    dead = [n for n, p in policy.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert dead == []


def test_default_config_is_the_fp2_variant() -> None:
    assert make_force_policy_config("fp2") == ForcePolicyConfig()
    cfg = make_force_policy_config("fp2_wrist+regen")
    assert cfg.use_wrist_image and cfg.context == "z" and cfg.regen_horizon > 0


def test_avgpool_ignores_padded_tokens() -> None:
    policy = build("avgpool_wp").eval()
    x = fake_inputs(policy.config, 2, num_tokens=8, generator=gen())
    assert not x.context_mask[:, -1].any() and x.context_mask[:, 0].all()
    ref = policy.predict(x).wrench_norm
    padded = x.context_tokens.clone()
    padded[:, -1] += 100.0
    torch.testing.assert_close(policy.predict(dataclasses.replace(x, context_tokens=padded)).wrench_norm, ref)
    valid = x.context_tokens.clone()
    valid[:, 0] += 1.0
    assert not torch.allclose(policy.predict(dataclasses.replace(x, context_tokens=valid)).wrench_norm, ref)


def test_cached_context_features_give_the_same_output() -> None:
    for variant in ("fp2", "avgpool_wp", "latent_wp+regen"):
        policy = build(variant).eval()
        x = fake_inputs(policy.config, 2, num_tokens=8, generator=gen())
        with torch.inference_mode():
            feats = policy.encode_context(x)
        cached = dataclasses.replace(
            x, z=None, context_tokens=None, action_latent=None, context_features=feats
        )
        torch.testing.assert_close(policy.predict(cached).frame, policy.predict(x).frame, atol=0, rtol=0)


def test_translation_and_quaternion_sign_invariance() -> None:
    policy = build("wp_only").eval()
    x = fake_inputs(policy.config, 2, generator=gen())
    ref = policy.predict(x).wrench_norm
    moved = x.proprio_hist.clone()
    moved[..., 0:3] += torch.tensor([0.25, -0.5, 0.125])  # exact in float32
    flipped = x.proprio_hist.clone()
    flipped[:, ::2, 3:7] *= -1.0  # same rotations, other cover
    for proprio in (moved, flipped):
        out = policy.predict(dataclasses.replace(x, proprio_hist=proprio)).wrench_norm
        torch.testing.assert_close(out, ref, atol=1e-5, rtol=0)


# --- bad inputs and configs ------------------------------------------------------------------------


def test_bad_input_shapes_name_the_input() -> None:
    policy = build("fp2_wrist").eval()
    x = fake_inputs(policy.config, 2, generator=gen())
    h = policy.config.history_steps
    cases = {
        "wrench_hist": dataclasses.replace(x, wrench_hist=torch.zeros(2, h - 1, 6)),
        "proprio_hist": dataclasses.replace(x, proprio_hist=torch.zeros(2, h, 7)),
        "z": dataclasses.replace(x, z=None),
        "wrist_image": dataclasses.replace(x, wrist_image=torch.zeros(2, 3, 8, 8)),
    }
    for name, bad in cases.items():
        with pytest.raises(ValueError, match=rf"ForcePolicyInputs\.{name}"):
            policy.predict(bad)
    with pytest.raises(ValueError, match=r"wrench_hist.*\(B, 6, 6\).*\(2, 6, 5\)"):
        policy.predict(dataclasses.replace(x, wrench_hist=torch.zeros(2, h, 5)))
    with pytest.raises(ValueError, match="batch size 3"):
        policy.predict(dataclasses.replace(x, wrench_hist=torch.zeros(3, h, 6)))
    pooled = build("avgpool_wp")
    xp = fake_inputs(pooled.config, 2, num_tokens=8, generator=gen())
    with pytest.raises(ValueError, match="context_mask"):
        pooled(dataclasses.replace(xp, context_mask=xp.context_mask.float()))


def test_config_errors_are_clear() -> None:
    with pytest.raises(ConfigError, match=r"unknown force-policy variant 'fp3'.*'fp2_wrist\+regen'"):
        make_force_policy_config("fp3")
    with pytest.raises(ConfigError, match="define the variant"):
        make_force_policy_config("fp2", use_wrist_image=True)
    with pytest.raises(ConfigError, match="regen_horizon"):
        make_force_policy_config("fp2", regen_horizon=4)
    with pytest.raises(ConfigError, match="regen_horizon"):
        make_force_policy_config("fp2+regen", regen_horizon=0)
    with pytest.raises(ConfigError, match="unknown field"):
        make_force_policy_config("fp2", zdim=3)
    with pytest.raises(ConfigError, match="context"):
        ForcePolicyConfig(context="mean")  # type: ignore[arg-type]
    cfg = tiny_config("latent_wp+regen")
    assert config_from_dict(ForcePolicyConfig, json.loads(json.dumps(config_to_dict(cfg)))) == cfg


# --- loss and normalisation ------------------------------------------------------------------------


def test_loss_is_zero_for_a_perfect_prediction_and_weights_position_axes() -> None:
    cfg = tiny_config("fp2")
    t = random_targets(cfg, fake_inputs(cfg, 4, generator=gen()), 4, gen(1))
    scale = torch.tensor([50.0] * 3 + [5.0] * 3)

    def output(wrench: torch.Tensor) -> ForcePolicyOutput:
        rot6d = matrix_to_rot6d(t.frame)
        logits = torch.where(t.mask, 30.0, -30.0)
        return ForcePolicyOutput(rot6d, rot6d_to_matrix(rot6d), logits, wrench / scale, scale)

    loss, m = force_policy_loss(output(t.wrench), t, cfg)
    assert float(loss) < 1e-6 and m["mask_acc"] == 1.0 and m["frame_err_deg"] < 0.05
    assert m["wrench_err_n"] < 1e-5 and m["wrench_err_nm"] < 1e-6
    mask = torch.zeros(4, 6, dtype=torch.bool)
    mask[:, 2] = True  # only fz force-controlled
    t2 = dataclasses.replace(t, mask=mask)
    err_force = t.wrench.clone()
    err_force[:, 2] += 5.0
    err_pos = t.wrench.clone()
    err_pos[:, 0] += 5.0
    lf = force_policy_loss(output(err_force), t2, cfg)[1]["loss_wrench"]
    lp = force_policy_loss(output(err_pos), t2, cfg)[1]["loss_wrench"]
    assert lp == pytest.approx(cfg.loss.wrench_position_axes * lf, rel=1e-5)
    with pytest.raises(ValueError, match=r"ForcePolicyTargets\.mask"):
        force_policy_loss(output(t.wrench), dataclasses.replace(t, mask=t.mask[:, :5]), cfg)


def test_normalization_stats_from_data() -> None:
    policy = build("wp_only")
    x = fake_inputs(policy.config, 16, generator=gen())
    stats = compute_normalization_stats(x.wrench_hist, x.proprio_hist)
    assert stats.wrench_std[0] > 5.0 and stats.proprio_std.min() >= 1e-3
    policy.set_normalization(stats)
    torch.testing.assert_close(policy.normalization.proprio_mean, stats.proprio_mean)
    policy.set_normalization(stats.to_tensors())  # a plain mapping, as read from stats.safetensors
    with pytest.raises(ValueError, match="proprio_std"):
        NormalizationStats(stats.wrench_mean, stats.wrench_std, stats.proprio_mean, torch.zeros(8))
    with pytest.raises(ValueError, match="missing"):
        policy.set_normalization({"wrench_mean": stats.wrench_mean})
    assert "wrench_mean" not in policy.state_dict()  # stats go to stats.safetensors, not the weights


@pytest.mark.parametrize("variant", ["fp2", "avgpool_wp", "fp2_wrist+regen"])
def test_overfits_a_tiny_target_set(variant: str) -> None:
    n, steps = 32, 300
    cfg = make_force_policy_config(
        variant,
        **{**TINY, "z_dim": 32, "history_steps": 25, "hidden_sizes": (128, 128), "regen_hidden": 64},
        **({"regen_horizon": 4} if variant.endswith("+regen") else {}),
    )
    torch.manual_seed(0)
    x = fake_inputs(cfg, n, num_tokens=8, generator=gen())
    t = random_targets(cfg, x, n, gen(1))
    policy = ForcePolicy(cfg)
    policy.set_normalization(compute_normalization_stats(x.wrench_hist, x.proprio_hist))
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps, pct_start=0.1)
    with single_thread():  # 2 shared cores: one thread is faster and load-independent
        for _ in range(steps):
            loss, _ = force_policy_loss(policy(x), t, cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
        out = policy.eval().predict(x)  # eval: a_F is sampled (its denoising steps)
    _, m = force_policy_loss(out, t, cfg)
    assert m["mask_acc"] == 1.0
    assert float(geodesic_angle_deg(out.frame, t.frame).max()) < 2.0
    assert m["wrench_err_n"] < 1.0 and m["wrench_err_nm"] < 0.1
    if cfg.has_regen:
        assert m["regen_l1"] < 0.05, m


# --- checkpoints -----------------------------------------------------------------------------------


def _trained_like(variant: str) -> ForcePolicy:
    policy = build(variant, seed=3)
    x = fake_inputs(policy.config, 8, generator=gen(4))
    policy.set_normalization(compute_normalization_stats(x.wrench_hist, x.proprio_hist))
    return policy.eval()


@pytest.mark.parametrize("variant", ["fp2", "avgpool_wp", "latent_wp", "fp2_wrist+regen"])
def test_checkpoint_round_trip_is_exact(tmp_path: Path, variant: str) -> None:
    policy = _trained_like(variant)
    save_force_policy(tmp_path / "pi_f", policy)
    loaded = load_force_policy(tmp_path / "pi_f")
    assert loaded.config == policy.config and not loaded.training
    x = fake_inputs(policy.config, 3, num_tokens=8, generator=gen(5))
    a, b = policy.predict(x), loaded.predict(x)
    for field in ("frame_6d", "frame", "mask_logits", "wrench_norm"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
    if policy.config.has_regen:
        assert torch.equal(a.regen_actions, b.regen_actions)
    for k, v in policy.normalization.to_tensors().items():
        assert torch.equal(v, loaded.normalization.to_tensors()[k])
    header = json.loads((tmp_path / "pi_f" / "config.json").read_text())
    assert header["type"] == "fp2.force_policy" and header["config"]["variant"] == variant


def test_checkpoint_errors(tmp_path: Path) -> None:
    policy = _trained_like("fp2")
    good = save_force_policy(tmp_path / "good", policy)

    write_checkpoint(tmp_path / "other", type="fp2.compressor", config={}, state_dict=policy.state_dict())
    with pytest.raises(CheckpointError, match=r"'fp2\.compressor', expected 'fp2\.force_policy'"):
        load_force_policy(tmp_path / "other")

    trunc = save_force_policy(tmp_path / "trunc", policy)
    weights = trunc / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_force_policy(trunc)

    header = json.loads((good / "config.json").read_text())
    header["config"]["z_dim"] = TINY["z_dim"] * 2
    (good / "config.json").write_text(json.dumps(header))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        load_force_policy(good)
    header["config"]["context"] = "mean"
    (good / "config.json").write_text(json.dumps(header))
    with pytest.raises(CheckpointError, match="invalid force-policy config"):
        load_force_policy(good)

    nostats = save_force_policy(tmp_path / "nostats", policy)
    (nostats / "stats.safetensors").unlink()
    with pytest.raises(CheckpointError, match="missing normalisation tensors"):
        load_force_policy(nostats)


def test_bench_reports_both_heads_and_every_variant() -> None:
    from fp2.bench import force_policy as bench

    res = bench.run(quick=True)
    for key in ("force_policy_ms", "force_policy_regen_ms"):
        assert 0 < res[key]["median"] <= res[key]["p99"]
    assert set(res["force_policy_variant_ms"]) == set(FORCE_POLICY_VARIANTS)
    ratio = res["force_policy_regen_ms"]["median"] / res["force_policy_ms"]["median"]
    assert res["force_policy_regen_over_fp2"] == pytest.approx(ratio, abs=0.01)
    assert all(v > 0 and math.isfinite(v) for v in res["force_policy_variant_tick_ms"].values())


# --- a_F: the iterative denoising (flow-matching) head --------------------------------------------


def test_regen_head_samples_k_denoising_steps_into_a_pose_chunk() -> None:
    cfg = tiny_config("fp2+regen", regen_horizon=5, regen_denoise_steps=7)
    policy = build("fp2+regen", regen_horizon=5, regen_denoise_steps=7).eval()
    assert policy.regen_head is not None
    calls = []
    policy.regen_head.velocity.register_forward_hook(lambda *_: calls.append(1))
    x = fake_inputs(cfg, 3, generator=gen(2))
    out = policy.predict(x)
    assert len(calls) == 7  # one velocity evaluation per denoising step
    chunk = out.regen_actions
    assert chunk.shape == (3, 5, 8) and torch.isfinite(chunk).all()
    torch.testing.assert_close(chunk[..., 3:7].norm(dim=-1), torch.ones(3, 5))
    assert torch.equal(chunk, policy.predict(x).regen_actions)  # sampling starts at x_0 = 0: deterministic
    with pytest.raises(ForcePolicyCapabilityError, match="eval mode only"):
        _ = policy.train()(x).regen_actions  # training pays for the flow loss, not K steps


def test_regen_head_normalised_space_round_trips_and_aligns_quaternion_sign() -> None:
    head = build("fp2+regen", regen_horizon=4).regen_head
    assert head is not None
    x = fake_inputs(tiny_config("fp2+regen", regen_horizon=4), 2, generator=gen(3))
    current = x.proprio_hist[:, -1]
    chunk = torch.cat((current[:, None, 0:3] + 0.01, -current[:, None, 3:7], current[:, None, 7:8]), -1)
    chunk = chunk.expand(2, 4, 8)
    z = head.normalise(chunk, current)
    assert (z[..., 3:7] * current[:, None, 3:7]).sum(-1).min() > 0  # −q flipped to the current's side
    back = head.denormalise(z, current)
    torch.testing.assert_close(back[..., 0:3], chunk[..., 0:3])
    torch.testing.assert_close(back[..., 3:7], -chunk[..., 3:7])  # the same rotation


def test_regen_flow_matching_loss_decreases_when_training() -> None:
    cfg = tiny_config("z_only+regen", regen_horizon=4, regen_hidden=64)
    torch.manual_seed(0)
    policy = build("z_only+regen", regen_horizon=4, regen_hidden=64)
    x = fake_inputs(cfg, 16, generator=gen(6))
    target = random_targets(cfg, x, 16, gen(7)).regen_actions
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)

    def flow_loss() -> float:  # the same noise and times each time: a fair before / after
        torch.manual_seed(8)
        with torch.no_grad():
            return float(policy(x).regen_flow_loss(target))

    before = flow_loss()
    with single_thread():
        for _ in range(300):
            loss = policy(x).regen_flow_loss(target)
            opt.zero_grad()
            loss.backward()
            opt.step()
    assert flow_loss() < 0.5 * before
