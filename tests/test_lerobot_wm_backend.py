"""lerobot's LingBot-VA world model as an FP2 backend (tiny random config, offline): discovery, one video
commit pass per sample whose last-block states are the tokens, LoRA stage 1 with the real dual-stream loss,
checkpoints with the frozen VAE / text encoder bundled."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fp2 import lora
from fp2.bench.timing import single_thread
from fp2.checkpoint import CheckpointError
from fp2.plugins import get_plugin_manager
from fp2_adapters.groot import BatchError

pytest.importorskip("lerobot.policies.lingbot_va")


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """bf16 Wan models on 2 shared cores: intra-op threads only contend (measured 3× slower), so this module
    runs on one thread; the previous setting is restored afterwards."""
    with single_thread():
        yield


def _build(seed: int = 0):
    return get_plugin_manager().backend("lingbot_va").factory(tiny=True, seed=seed, noise_seed=0)


@pytest.fixture(scope="module")
def backend():
    return _build()


def _same(a, b) -> bool:
    pairs = ((a.actions, b.actions), (a.tokens, b.tokens), (a.token_mask, b.token_mask))
    return all(torch.equal(x, y) for x, y in pairs) and torch.equal(a.action_latent, b.action_latent)


def test_found_through_the_entry_point(backend) -> None:
    registered = get_plugin_manager().get("backend", "lingbot_va")
    assert (registered.plugin, registered.distribution) == ("lerobot_wm", "fp2")
    assert type(backend).__name__ == "LingbotBackend" and backend.camera_names == ("global", "wrist")
    assert backend.lora_target_modules == ("to_q", "to_k", "to_v")


def test_tokens_are_the_committed_future_frames_of_one_video_pass(backend) -> None:
    batch = backend.make_fake_batch(1, seed=1)
    policy = backend.policy
    captured: dict[str, dict] = {}

    def grab(_m, args, kwargs):
        if not kwargs["action_mode"] and kwargs["update_cache"] == 1:
            captured["input"] = {k: v.clone() if torch.is_tensor(v) else v for k, v in args[0].items()}

    handle = policy.transformer.register_forward_pre_hook(grab, with_kwargs=True)
    before, calls = backend.num_forward_calls, backend.num_transformer_calls
    try:
        out = backend.infer(batch)
    finally:
        handle.remove()
    assert backend.num_forward_calls - before == 1
    cfg = policy.config
    # 3 video + 3 action denoising steps, each followed by the committing pass at t = 0.
    assert (
        backend.num_transformer_calls - calls == cfg.num_inference_steps + cfg.action_num_inference_steps + 2
    )
    assert out.tokens.shape == (1, backend.num_tokens, backend.token_dim) == (1, 24, 48)
    assert out.token_mask.all() and out.token_mask.shape == (1, 24)
    assert out.actions.shape == (1, backend.chunk_length, 8) == (1, 8, 8)
    assert out.action_latent.shape == (1, 8, 48)
    torch.testing.assert_close(out.actions[..., 3:7].norm(dim=-1), torch.ones(1, 8))

    # Re-run that pass explicitly on the captured inputs with an empty KV cache: same last-block states.
    found = {}

    def keep(_m, _a, output) -> None:
        found["x"] = output

    hook = policy.transformer.blocks[-1].register_forward_hook(keep)
    try:
        policy.reset()
        policy._init_streaming_cache(None)
        with torch.inference_mode():
            policy.transformer(captured["input"], update_cache=1, cache_name="pos", action_mode=False)
    finally:
        hook.remove()
        policy.reset()
    assert torch.equal(out.tokens, found["x"][:1].float())
    assert _same(backend.infer(batch), out)  # noise_seed: reproducible chunks

    # B > 1: each sample is its own stateless chunk (one commit pass each).
    pair = {k: v * 2 if isinstance(v, list) else torch.cat([v, v]) for k, v in batch.items()}
    before = backend.num_forward_calls
    two = backend.infer(pair)
    assert backend.num_forward_calls - before == 2
    assert torch.equal(two.tokens, out.tokens.expand(2, -1, -1)) and torch.equal(two.actions[1:], out.actions)


def test_training_without_clips_is_a_clear_error(backend) -> None:
    batch = backend.make_fake_batch(1, with_actions=True)
    batch["observation.images.global"] = batch["observation.images.global"][:, 0]
    with pytest.raises(BatchError, match=r"observation.images.global.*clip"):
        backend.training_loss(batch)


def test_lora_stage1_trains_only_adapters_and_checkpoints_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    backend = _build()
    train = backend.make_fake_batch(1, with_actions=True, seed=2)
    backend.fit_normalization(train["observation.state"], train["action"], train["action_is_pad"])
    base_before = {k: v.clone() for k, v in lora.base_state_dict(backend.module).items()}
    lora.apply_lora(backend, rank=4, alpha=8)
    assert lora.count_lora_modules(backend.module) == 12  # 2 blocks × (self, cross) × (q, k, v)
    trainable = [p for p in backend.module.parameters() if p.requires_grad]
    assert all("lora_" in n for n, p in backend.module.named_parameters() if p.requires_grad)
    lora_before = {n: p.detach().clone() for n, p in backend.module.named_parameters() if "lora_" in n}
    optimiser = torch.optim.Adam(trainable, lr=1e-2)
    backend.module.train()
    for _ in range(2):
        optimiser.zero_grad()
        loss = backend.training_loss(train)
        assert torch.isfinite(loss)
        loss.backward()
        optimiser.step()
    backend.eval()
    base_after = lora.base_state_dict(backend.module)
    assert all(torch.equal(base_before[k], base_after[k]) for k in base_before)
    assert any(
        not torch.equal(p, lora_before[n]) for n, p in backend.module.named_parameters() if "lora_" in n
    )

    batch = backend.make_fake_batch(1, seed=3)
    out = backend.infer(batch)
    lora.save_lora_adapter(backend, tmp_path / "adapter")
    fresh = _build()
    fresh.codec.set_stats(**backend.codec.stats())
    lora.load_lora_adapter(fresh, tmp_path / "adapter")
    assert _same(fresh.infer(batch), out)

    backend.save(tmp_path / "ckpt")
    files = {p.name for p in (tmp_path / "ckpt").iterdir()}
    assert {"config.json", "model.safetensors", "fp2", "vae", "text_encoder", "tokenizer", "adapter"} <= files
    loaded = get_plugin_manager().backend("lingbot_va").factory(checkpoint=str(tmp_path / "ckpt"))
    assert lora.is_lora_wrapped(loaded.module) and loaded.config.noise_seed == 0
    assert _same(loaded.infer(batch), out)
    with pytest.raises(CheckpointError, match=r"missing config\.json"):
        type(backend).load(tmp_path / "adapter")


# --- FastWAM ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fastwam():
    return get_plugin_manager().backend("fastwam").factory(tiny=True, seed=0)


def test_fastwam_tokens_are_its_one_video_prefill_pass(fastwam) -> None:
    from unittest import mock

    assert get_plugin_manager().get("backend", "fastwam").plugin == "lerobot_wm"
    assert fastwam.lora_target_modules == ("q", "k", "v")
    batch = fastwam.make_fake_batch(2, seed=1)
    model = fastwam.policy.model
    with mock.patch.object(model.mot, "prefill_video_cache", wraps=model.mot.prefill_video_cache) as prefill:
        before = fastwam.num_forward_calls
        out = fastwam.infer(batch)
    assert fastwam.num_forward_calls - before == 2 == prefill.call_count  # one per sample
    assert (
        out.tokens.shape == (2, fastwam.num_tokens, fastwam.token_dim) == (2, 8, 48) and out.token_mask.all()
    )
    assert out.actions.shape == (2, 8, 8) and out.action_latent.shape == (2, 8, 32)

    # The second sample's video pass, re-run explicitly through every MoT layer: same last-layer output.
    found = {}

    def keep(_m, _a, output) -> None:
        found["x"] = output[0]

    hook = model.mot.layers[-1].register_forward_hook(keep)
    try:
        with torch.inference_mode():
            model.mot.prefill_video_cache(**prefill.call_args.kwargs)
    finally:
        hook.remove()
    assert torch.equal(out.tokens[1:], found["x"].float())
    assert _same(fastwam.infer(batch), out)  # FastWAM seeds its own start noise (noise_seed=42)


def test_fastwam_lora_stage1_and_checkpoint_round_trip(tmp_path: Path) -> None:
    backend = get_plugin_manager().backend("fastwam").factory(tiny=True, seed=0)
    train = backend.make_fake_batch(2, with_actions=True, seed=2)
    backend.fit_normalization(train["observation.state"], train["action"], train["action_is_pad"])
    base_before = {k: v.clone() for k, v in lora.base_state_dict(backend.module).items()}
    lora.apply_lora(backend, rank=4, alpha=8)
    assert lora.count_lora_modules(backend.module) == 24  # 2 layers × 2 experts × (self, cross) × (q, k, v)
    optimiser = torch.optim.Adam([p for p in backend.module.parameters() if p.requires_grad], lr=1e-2)
    backend.module.train()
    for _ in range(2):
        optimiser.zero_grad()
        backend.training_loss(train).backward()
        optimiser.step()
    backend.eval()
    assert all(torch.equal(base_before[k], v) for k, v in lora.base_state_dict(backend.module).items())
    batch = backend.make_fake_batch(1, seed=3)
    out = backend.infer(batch)
    backend.save(tmp_path / "ckpt")
    loaded = type(backend).load(tmp_path / "ckpt")
    assert lora.is_lora_wrapped(loaded.module) and _same(loaded.infer(batch), out)
    still = train.copy()
    still["observation.images.global"] = still["observation.images.global"][:, :2]
    with pytest.raises(BatchError, match=r"observation\.images\.global.*clip"):
        backend.training_loss(still)
