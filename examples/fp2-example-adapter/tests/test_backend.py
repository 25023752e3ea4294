"""Contract tests for the example_vla backend, run through the same entry-point path FP2 uses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from fp2 import lora
from fp2.plugins import FP2PluginManager


def make_backend(**kwargs):
    spec = FP2PluginManager().backend("example_vla")  # found via the installed entry point
    return spec.factory(**{"tiny": True, **kwargs})


def test_registered_through_entry_point():
    names = [r.spec.name for r in FP2PluginManager().list("backend")]
    assert "example_vla" in names


def test_one_infer_call_gives_chunk_tokens_mask_and_latent():
    backend = make_backend()
    out = backend.infer(backend.make_fake_batch(2))
    assert out.actions.shape == (2, backend.chunk_length, backend.action_layout.dim)
    assert out.tokens.shape[0] == 2 and out.tokens.shape[2] == backend.token_dim
    assert out.token_mask.shape == out.tokens.shape[:2] and out.token_mask.dtype == torch.bool
    assert out.action_latent.shape[:2] == (2, backend.chunk_length)
    assert backend.num_forward_calls == 1


def test_tiny_and_config_overrides_shape_the_model():
    default, tiny = make_backend(tiny=False), make_backend()
    assert tiny.token_dim < default.token_dim
    wide = make_backend(dim=48, depth=3)
    assert wide.token_dim == 48 and len(wide.model.blocks) == 3


def test_save_load_round_trip_is_exact(tmp_path):
    backend = make_backend()
    batch = backend.make_fake_batch(1)
    backend.save(tmp_path / "ckpt")
    reloaded = make_backend(tiny=False, checkpoint=str(tmp_path / "ckpt"))
    assert torch.equal(backend.infer(batch).actions, reloaded.infer(batch).actions)


def test_training_loss_has_gradients():
    backend = make_backend()
    loss = backend.training_loss(backend.make_fake_batch(2, with_actions=True))
    loss.backward()
    assert loss.ndim == 0
    assert any(p.grad is not None for p in backend.module.parameters())


def test_lora_round_trip_adapts_the_tokens(tmp_path):
    backend = make_backend()
    batch = backend.make_fake_batch(2)
    before = backend.infer(batch)
    lora.apply_lora(backend, rank=2, alpha=4)
    assert lora.count_lora_modules(backend.module) >= 4  # q/k/v/o of the encoder, not only the head
    params = [p for p in backend.module.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=1e-2)
    for step in range(2):
        opt.zero_grad()
        backend.training_loss(backend.make_fake_batch(2, with_actions=True, seed=step)).backward()
        opt.step()
    adapted = backend.infer(batch)
    assert not torch.allclose(adapted.tokens, before.tokens)  # LoRA reaches the token encoder
    backend.save(tmp_path / "adapted")
    assert (tmp_path / "adapted" / "adapter" / "adapter_config.json").is_file()
    loaded = make_backend(tiny=False, checkpoint=str(tmp_path / "adapted"))
    again = loaded.infer(batch)
    assert torch.equal(again.actions, adapted.actions) and torch.equal(again.tokens, adapted.tokens)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from fp2_plugins.mujoco.demos import record_demos

    root = tmp_path_factory.mktemp("demos") / "insert_peg"
    record_demos("insert_peg", 2, root, seed=0, image_size=32)
    return root


def test_whole_chain_on_two_demos(demos, tmp_path):
    """Stage 1 (LoRA from a fresh default model) → ψ → π_F → one eval trial with and without FP2."""
    from fp2.evaluation.run_eval import RUN_FILE, EvalSpec, evaluate
    from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
    from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
    from fp2.training.loop import TrainConfig
    from fp2.training.rfm_stages import AdaptConfig, adapt_backend, load_adapted_backend

    few, run = TrainConfig(steps=2, batch_size=2, lr=1e-2), tmp_path / "run"
    adapt_backend("example_vla", None, [demos], run / "s1", config=AdaptConfig(lora_rank=2, train=few),
                  tiny=True, show_progress=False)  # fmt: skip
    adapted, fresh = load_adapted_backend(run / "s1"), make_backend()  # same seed: the un-adapted base
    batch = fresh.make_fake_batch(2)
    assert not torch.allclose(adapted.infer(batch).tokens, fresh.infer(batch).tokens)
    psi = CompressorStageConfig(latent_dim=16, num_heads=2, decoder_dim=16, train=few)
    train_compressor_stage(run / "s1", [demos], run / "s2", config=psi, show_progress=False)
    policy = ForcePolicyStageConfig(history_steps=10, train=few)
    train_force_policy_stage(run / "s2", [demos], run / "s3", config=policy, show_progress=False)
    layout = {"task": "insert_peg", "demos": {"insert_peg": str(demos)}, "adapted": "s1", "compressor": "s2",
              "force_policies": {"fp2": "s3"}}  # fmt: skip
    (run / RUN_FILE).write_text(json.dumps(layout))
    for method in ("foundation", "fp2"):
        spec = EvalSpec("insert_peg", str(run), method, image_size=32, overrides=("episode_steps=30",))
        summary = evaluate(spec, 1, 100_000, Path(run / f"eval_{method}"), workers=1)
        assert summary["trials"] == 1
