"""The training stages end to end on tiny synthetic demos (toy backend), each in well under a minute."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from fp2 import lora
from fp2.bench.timing import single_thread
from fp2.datasets import DatasetError, DemoWriter, demo_features
from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
from fp2.training.loop import TrainConfig
from fp2.training.rfm_stages import AdaptConfig, adapt_backend, load_adapted_backend, pretrain_toy
from fp2.training.token_cache import TokenCache

TOY = {"image_size": 16, "patch_size": 4, "d_model": 32, "num_layers": 2, "num_heads": 2, "chunk_length": 4}
DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP pointing down: TCP z = −base z


def _episode(rng: np.random.Generator, length: int = 80) -> dict[str, np.ndarray]:
    """Descend to an unknown height, press to 10 N, then slide along +x while pressing — or, in half of the
    episodes, make exactly the same motion with no surface there (no force). Only the wrench tells them
    apart, so a π_F that ignores the force channel cannot predict S."""
    h = rng.uniform(0.0, 0.02)
    touches = rng.random() < 0.5
    z = np.maximum(h + 0.04 - 0.002 * np.arange(length), h)
    contact = np.flatnonzero(z <= h + 1e-9)[0]
    x = 0.4 + np.where(np.arange(length) > contact + 20, 0.0006 * (np.arange(length) - contact - 20), 0.0)
    fz = np.clip((np.arange(length) - contact) / 5.0, 0.0, 1.0) * 10.0
    fx = np.where(np.arange(length) > contact + 20, 3.0, 0.0)
    wrench = np.zeros((length, 6))
    wrench[:, 0], wrench[:, 2] = fx, fz
    wrench[:, :3] += rng.normal(0, 0.2, (length, 3)) * (fz[:, None] > 0)
    wrench *= float(touches)
    pose = np.column_stack([x, np.zeros(length), z, np.tile(DOWN, (length, 1)), np.ones(length)])
    images = np.tile(np.uint8(rng.integers(20, 220)), (length, 16, 16, 3))
    return {"pose": pose, "wrench": wrench, "images": images}


def make_dataset(root: Path, episodes: int, seed: int, *, nan_episode: int | None = None) -> Path:
    features = demo_features(("global", "wrist"), (16, 16), with_twist=False, with_expert_labels=False)
    rng = np.random.default_rng(seed)
    with DemoWriter(root, features=features, fps=50) as writer:
        for e in range(episodes):
            ep = _episode(rng)
            for t in range(len(ep["pose"])):
                wrench = ep["wrench"][t].copy()
                if e == nan_episode and t == 30:
                    wrench[2] = np.nan
                writer.dataset.add_frame(  # bypass DemoWriter's own NaN check to make a bad dataset
                    {
                        "observation.images.global": ep["images"][t],
                        "observation.images.wrist": ep["images"][t],
                        "observation.state": ep["pose"][t].astype(np.float32),
                        "observation.wrench": wrench.astype(np.float32),
                        "action": ep["pose"][min(t + 1, len(ep["pose"]) - 1)].astype(np.float32),
                        "task": "press and slide",
                    }
                )
                writer._frames_in_episode += 1
            writer.save_episode()
    return root


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data") / "demos", episodes=8, seed=0)


@pytest.fixture(scope="module")
def pretrained(demos: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("s0") / "pretrained"
    with single_thread():
        result = pretrain_toy(
            [demos], out, config=TrainConfig(steps=60, batch_size=16, lr=3e-3), toy_overrides=TOY
        )
    assert result.final_loss < result.history[0]["loss"]
    return out


@pytest.fixture(scope="module")
def adapted(demos: Path, pretrained: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("s1") / "adapted"
    cfg = AdaptConfig(lora_rank=4, train=TrainConfig(steps=40, batch_size=16, lr=3e-3))
    with single_thread():
        adapt_backend("toy", pretrained, [demos], out, config=cfg)
    return out


@pytest.fixture(scope="module")
def stage2(demos: Path, adapted: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("s2") / "compressor"
    cfg = CompressorStageConfig(
        latent_dim=32,
        num_heads=2,
        decoder_dim=32,
        rfm_stride=5,
        train=TrainConfig(steps=150, batch_size=16, lr=3e-3),
    )
    with single_thread():
        report = train_compressor_stage(adapted, [demos], out, config=cfg)
    return out, report


def test_stage1_changes_only_lora_weights_and_lowers_the_loss(
    demos: Path, pretrained: Path, adapted: Path
) -> None:
    from fp2_adapters.toy.backend import ToyBackend

    header = json.loads((adapted / "fp2_adapted.json").read_text())
    assert header["mode"] == "lora" and header["result"]["final_loss"] < header["result"]["first_loss"]
    base = ToyBackend.load(pretrained)
    tuned = load_adapted_backend(adapted)
    base_sd = base.module.state_dict()
    for name, value in lora.base_state_dict(tuned.module).items():
        assert torch.equal(value, base_sd[name]), f"stage 1 changed base weight {name}"
    assert any("lora_" in n for n, _ in tuned.module.named_parameters())
    batch = tuned.make_fake_batch(2, seed=3)
    assert not torch.equal(tuned.infer(batch).actions, base.infer(batch).actions)


def test_stage0_and_stage1_report_held_out_chunk_errors(pretrained: Path, adapted: Path) -> None:
    """The figures that say whether the foundation policy can reach the interaction (issue: competent toy)."""
    stage0 = json.loads((pretrained / "fp2_train.json").read_text())["held_out"]
    stage1 = json.loads((adapted / "fp2_adapted.json").read_text())
    for report in (stage0, stage1["held_out"], stage1["held_out_before"]):
        assert report["samples"] > 0
        assert 0 <= report["step_1"]["pos_mm_median"] <= report["step_1"]["pos_mm_p90"]
        assert math.isfinite(report["step_1"]["rot_deg_median"])


def test_stage1_resume_continues_exactly(demos: Path, pretrained: Path, tmp_path: Path, monkeypatch) -> None:
    cfg = AdaptConfig(lora_rank=2, train=TrainConfig(steps=12, batch_size=8, lr=3e-3, checkpoint_every=6))
    with single_thread():
        adapt_backend("toy", pretrained, [demos], tmp_path / "straight", config=cfg, show_progress=False)
        from fp2.training import loop

        real_step = torch.optim.AdamW.step
        calls = {"n": 0}

        def failing_step(self, *a, **k):
            calls["n"] += 1
            if calls["n"] == 9:
                raise KeyboardInterrupt("simulated interruption")
            return real_step(self, *a, **k)

        monkeypatch.setattr(torch.optim.AdamW, "step", failing_step)
        with pytest.raises(KeyboardInterrupt):
            adapt_backend("toy", pretrained, [demos], tmp_path / "resumed", config=cfg, show_progress=False)
        assert (tmp_path / "resumed" / loop.RESUME_DIR / "state.json").is_file()
        monkeypatch.setattr(torch.optim.AdamW, "step", real_step)
        result = adapt_backend(
            "toy", pretrained, [demos], tmp_path / "resumed", config=cfg, show_progress=False
        )
    assert result.resumed_from == 6
    a = load_adapted_backend(tmp_path / "straight")
    b = load_adapted_backend(tmp_path / "resumed")
    batch = a.make_fake_batch(2, seed=1)
    assert torch.equal(a.infer(batch).actions, b.infer(batch).actions)
    assert not (tmp_path / "resumed" / loop.RESUME_DIR).exists()


def test_token_cache_round_trips_in_fp16_and_reads_lazily(
    stage2, adapted: Path, demos: Path, monkeypatch
) -> None:
    import safetensors.torch

    from fp2.training.data import ChunkDataset, collate, load_dataset

    out, _ = stage2
    monkeypatch.setattr(
        safetensors.torch, "load_file", lambda *a, **k: pytest.fail("cache must not load whole files")
    )
    cache = TokenCache(out / "token_cache")
    assert len(cache) == 8 * 16  # 80 frames at stride 5
    backend = load_adapted_backend(adapted)
    frames = ChunkDataset(
        [load_dataset(demos, backend.camera_names)],
        cameras=backend.camera_names,
        chunk_length=1,
        action_period_s=1.0,
        stride=5,
    )
    i = 7  # cached in the first inference batch of 16 (the same batch reproduces the same floats)
    expected = backend.infer(collate([frames[j] for j in range(16)]))
    assert torch.equal(cache.get(i, "tokens"), expected.tokens[i].to(torch.float16))
    assert torch.equal(cache.get(i, "mask"), expected.token_mask[i])
    assert cache.get(i, "tokens").dtype == torch.float16


def test_stage2_beats_the_untrained_compressor_on_held_out(stage2) -> None:
    out, report = stage2
    assert report["held_out_trained"]["cos_sim"] > report["held_out_untrained"]["cos_sim"] + 0.2
    assert report["held_out_trained"]["mse"] < report["held_out_untrained"]["mse"]
    assert (out / "compressor" / "model.safetensors").is_file() and not (out / "decoder").exists()


def test_stage3_learns_s_above_majority_and_uses_force(stage2, demos: Path, tmp_path: Path) -> None:
    out, _ = stage2
    cfg = ForcePolicyStageConfig(history_steps=10, train=TrainConfig(steps=300, batch_size=64, lr=3e-3))
    with single_thread():
        report = train_force_policy_stage(out, [demos], tmp_path / "pif", config=cfg)
    held = report["held_out"]
    assert held["mask_acc"] > held["majority_pattern_rate"] + 0.1, held
    assert held["zero_wrench_mask_flip_rate"] > 0.2, held  # π_F reads the wrench channel
    assert (tmp_path / "pif" / "model.safetensors").is_file() and (
        tmp_path / "pif" / "stats.safetensors"
    ).is_file()


def test_stage3_refuses_nan_wrench_naming_episode_and_key(adapted: Path, tmp_path: Path) -> None:
    bad = make_dataset(tmp_path / "bad", episodes=2, seed=1, nan_episode=1)
    cfg = CompressorStageConfig(
        latent_dim=16, num_heads=2, decoder_dim=16, train=TrainConfig(steps=2, batch_size=4)
    )
    with single_thread():
        train_compressor_stage(adapted, [bad], tmp_path / "c", config=cfg, show_progress=False)
        with pytest.raises(DatasetError, match=r"episode 1: 'observation\.wrench' has NaN"):
            train_force_policy_stage(
                tmp_path / "c", [bad], tmp_path / "p", config=replace(ForcePolicyStageConfig())
            )


def test_accelerate_launch_runs_stage1_with_one_cpu_process(
    demos: Path, pretrained: Path, tmp_path: Path
) -> None:
    launcher = Path(sys.executable).with_name("accelerate")
    cmd = [
        str(launcher),
        "launch",
        "--num_processes",
        "1",
        "--cpu",
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "-m",
        "fp2.cli.app",
        "adapt",
        "--backend",
        "toy",
        "--base",
        str(pretrained),
        "--dataset",
        str(demos),
        "--out",
        str(tmp_path / "acc"),
        "--steps",
        "3",
        "--batch-size",
        "4",
        "--lora-rank",
        "2",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1])["steps"] == 3
    assert (tmp_path / "acc" / "adapter" / "adapter_config.json").is_file()
