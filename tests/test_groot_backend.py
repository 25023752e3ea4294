"""The GR00T N1.7 backend (lerobot's real policy, tiny random config, offline): discovery, one backbone pass
per infer with tokens identical to the backbone's own output, LoRA stage 1 through peft, checkpoints."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from fp2 import lora
from fp2.checkpoint import CheckpointError
from fp2.plugins import get_plugin_manager
from fp2_adapters.groot import BatchError

pytest.importorskip("lerobot.policies.groot")


def _build(seed: int = 0):
    return get_plugin_manager().backend("groot").factory(tiny=True, seed=seed, noise_seed=0)


@pytest.fixture(scope="module")
def backend():
    return _build()


def _same(a, b) -> bool:
    pairs = ((a.actions, b.actions), (a.tokens, b.tokens), (a.token_mask, b.token_mask))
    return all(torch.equal(x, y) for x, y in pairs) and torch.equal(a.action_latent, b.action_latent)


def test_found_through_the_entry_point(backend) -> None:
    registered = get_plugin_manager().get("backend", "groot")
    assert (registered.plugin, registered.distribution) == ("groot", "fp2")
    assert type(backend).__name__ == "GrootBackend" and backend.name == "groot"
    assert backend.lora_target_modules == ("q_proj", "v_proj", "to_q", "to_k", "to_v")


def test_one_backbone_pass_gives_chunk_tokens_mask_and_latent(backend) -> None:
    batch = backend.make_fake_batch(2, seed=1)
    batch["task"] = ["insert the peg", "wipe"]
    before = backend.num_forward_calls
    out = backend.infer(batch)
    assert backend.num_forward_calls - before == 1
    s, h = backend.num_tokens, backend.chunk_length
    assert out.tokens.shape == (2, s, backend.token_dim) and out.token_mask.shape == (2, s)
    # Left padding: the shorter instruction has more padding, the prompt itself is always valid.
    assert out.token_mask.sum(1).tolist()[0] > out.token_mask.sum(1).tolist()[1]
    assert out.token_mask[:, -1].all() and not out.token_mask[1, 0]
    assert out.actions.shape == (2, h, 8) and out.action_latent.shape == (2, h, 32)
    torch.testing.assert_close(out.actions[..., 3:7].norm(dim=-1), torch.ones(2, h))
    assert ((out.actions[..., 7] >= 0) & (out.actions[..., 7] <= 1)).all()

    # The tokens are the backbone's own output on the same inputs, bit for bit.
    groot = backend.policy._groot_model
    backbone_inputs, _ = groot.prepare_input(backend.model_inputs(batch))
    with torch.inference_mode():
        ref = groot.backbone(backbone_inputs)
    assert torch.equal(out.tokens, ref["backbone_features"].float())
    assert torch.equal(out.token_mask, ref["backbone_attention_mask"])

    # token_source="vl_context": what the DiT cross-attends to (VL LayerNorm + self-attention), same pass.
    ctx_backend = type(backend)(
        dataclasses.replace(backend.config, token_source="vl_context"),
        backend.policy,
        backend.tokenizer,
        backend.model_config,
        backend.backbone_config,
    )
    ctx = ctx_backend.infer(batch)
    head = groot.action_head
    with torch.inference_mode():
        ref_ctx = head.vl_self_attention(head.vlln(ref["backbone_features"]))
    assert torch.equal(ctx.tokens, ref_ctx.float()) and torch.equal(ctx.actions, out.actions)
    # noise_seed fixes the flow-matching start noise: the same batch gives the same chunk.
    assert _same(backend.infer(batch), out)


def test_bad_batch_names_the_key(backend) -> None:
    batch = backend.make_fake_batch(1)
    del batch["observation.images.wrist"]
    with pytest.raises(BatchError, match=r"observation\.images\.wrist"):
        backend.infer(batch)


def test_lora_stage1_trains_only_adapters_and_reloads_onto_a_fresh_base(tmp_path: Path) -> None:
    torch.manual_seed(0)
    backend = _build()
    train = backend.make_fake_batch(2, with_actions=True, seed=2)
    backend.fit_normalization(train["observation.state"], train["action"], train["action_is_pad"])
    base_before = {k: v.clone() for k, v in lora.base_state_dict(backend.module).items()}
    lora.apply_lora(backend, rank=4, alpha=8)
    assert lora.count_lora_modules(backend.module) == 13  # 2 LLM layers × q,v + 3 attentions × q,k,v
    trainable = [p for p in backend.module.parameters() if p.requires_grad]
    assert trainable and all("lora_" in n for n, p in backend.module.named_parameters() if p.requires_grad)
    lora_before = {n: p.detach().clone() for n, p in backend.module.named_parameters() if "lora_" in n}
    optimiser = torch.optim.Adam(trainable, lr=1e-2)
    backend.module.train()
    for _ in range(3):
        optimiser.zero_grad()
        loss = backend.training_loss(train)
        assert torch.isfinite(loss)
        loss.backward()
        optimiser.step()
    backend.eval()
    base_after = lora.base_state_dict(backend.module)
    assert base_after.keys() == base_before.keys()
    assert all(torch.equal(base_before[k], base_after[k]) for k in base_before)
    changed = [
        n for n, p in backend.module.named_parameters() if "lora_" in n and not torch.equal(p, lora_before[n])
    ]
    assert changed

    batch = backend.make_fake_batch(2, seed=3)
    out = backend.infer(batch)
    lora.save_lora_adapter(backend, tmp_path / "adapter")
    fresh = _build()
    fresh.codec.set_stats(**backend.codec.stats())
    assert not _same(fresh.infer(batch), out)  # the adapter matters
    lora.load_lora_adapter(fresh, tmp_path / "adapter")
    assert _same(fresh.infer(batch), out)

    # The backend's own checkpoint: lerobot layout + fp2/ + tokenizer/ + adapter/, reloaded exactly.
    backend.save(tmp_path / "ckpt")
    files = {p.name for p in (tmp_path / "ckpt").iterdir()}
    assert {"config.json", "model.safetensors", "fp2", "tokenizer", "adapter"} <= files
    loaded = get_plugin_manager().backend("groot").factory(checkpoint=str(tmp_path / "ckpt"), noise_seed=0)
    assert lora.is_lora_wrapped(loaded.module)
    assert _same(loaded.infer(batch), out)
    assert all(torch.equal(loaded.codec.stats()[k], v) for k, v in backend.codec.stats().items())


def test_plain_save_load_round_trip_and_bad_checkpoints(backend, tmp_path: Path) -> None:
    batch = backend.make_fake_batch(1, seed=4)
    backend.save(tmp_path / "plain")
    loaded = type(backend).load(tmp_path / "plain", noise_seed=0)
    assert not lora.is_lora_wrapped(loaded.module)
    assert _same(loaded.infer(batch), backend.infer(batch))
    with pytest.raises(CheckpointError, match=r"missing config\.json"):  # neither FP2's nor lerobot's layout
        type(backend).load(tmp_path)
    (tmp_path / "plain" / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CheckpointError, match=r"model\.safetensors"):
        type(backend).load(tmp_path / "plain")
