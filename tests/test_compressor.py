"""ψ, its reconstruction decoder, loss, checkpoints and a short self-supervised training run."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import torch

from fp2.bench.timing import single_thread
from fp2.checkpoint import CheckpointError
from fp2.compressor import (
    CompressorConfig,
    ContextCompressor,
    DecoderConfig,
    ReconstructionDecoder,
    evaluate_reconstruction,
    load_compressor,
    load_decoder,
    reconstruction_loss,
    save_compressor,
    save_decoder,
    train_compressor_steps,
)


def _perturbed(model: torch.nn.Module, seed: int, scale: float = 0.2) -> torch.nn.Module:
    """Random weights everywhere (LayerNorm gains and biases included), not just the default init."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(scale * torch.randn(p.shape, generator=gen))
    return model


def _padded_batch(b: int, s: int, dim: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    tokens = 1.5 * torch.randn(b, s, dim, generator=gen) + 0.3 * torch.randn(b, s, 1, generator=gen)
    lengths = torch.randint(1, s + 1, (b,), generator=gen)
    lengths[0] = s  # one full row, one single-token row
    lengths[-1] = 1
    mask = torch.arange(s)[None] < lengths[:, None]
    return tokens, mask


SHAPES = [  # (B, S, D, d, heads, blocks, final_norm)
    (3, 7, 16, 8, 2, 1, True),
    (4, 33, 48, 32, 4, 2, False),
    (2, 64, 128, 64, 8, 3, True),
]


@pytest.mark.parametrize("numba", ["1", "0"])  # inference passes as numba kernels, or torch's products
@pytest.mark.parametrize(("b", "s", "dim", "d", "heads", "blocks", "final_norm"), SHAPES)
def test_folded_forward_matches_naive(b, s, dim, d, heads, blocks, final_norm, numba, monkeypatch) -> None:
    monkeypatch.setenv("FP2_NUMBA", numba)
    cfg = CompressorConfig(
        token_dim=dim, latent_dim=d, num_heads=heads, num_blocks=blocks, final_norm=final_norm
    )
    torch.manual_seed(0)
    psi = _perturbed(ContextCompressor(cfg), seed=1)
    tokens, mask = _padded_batch(b, s, dim, seed=2)
    with torch.no_grad():
        z_naive = psi.naive_forward(tokens, mask)
        # The folded path must really run here, not its exact-path fallback.
        monkeypatch.setattr(psi, "_naive", lambda *_: pytest.fail("forward fell back to the naive path"))
        z_fast = psi(tokens, mask)
    assert z_fast.shape == (b, d)
    torch.testing.assert_close(z_fast, z_naive, atol=1e-5, rtol=0)


def _attend_reference(keys, tokens, mask, eps):
    """float64 textbook version of :func:`fp2.compressor.kernels.attend` (LN stats, softmax, pooling)."""
    t = tokens.double()
    mean = t.mean(-1, keepdim=True)
    rstd = (t.var(-1, unbiased=False, keepdim=True) + eps).rsqrt()
    k = keys.double()
    scores = ((t @ k.T) - mean * k.sum(-1)) * rstd  # (B, S, H)
    attn = scores.masked_fill(~mask[..., None], float("-inf")).softmax(dim=1) * rstd
    return torch.einsum("bsh,bsd->bhd", attn, t) - torch.einsum("bsh,bsi->bhi", attn, mean)


@pytest.mark.parametrize(("s", "heads"), [(5, 3), (31, 4), (70, 8), (97, 6)])
def test_fused_token_pass_matches_the_textbook_computation(s: int, heads: int) -> None:
    """The one-read-per-block kernel: tiles (S not a multiple of the tile or of 4), head padding, padding,
    and a running max that grows late (the last valid token matches the keys best: its tile rescales)."""
    from fp2.compressor import kernels

    gen = torch.Generator().manual_seed(s)
    tokens = torch.randn(2, s, 40, generator=gen) + 0.2 * torch.randn(2, s, 1, generator=gen)
    keys = 0.3 * torch.randn(heads, 40, generator=gen)
    mask = torch.ones(2, s, dtype=torch.bool)
    mask[1, max(1, s // 3) :] = False  # later tiles wholly padded
    last = int(mask[0].sum()) - 1
    tokens[0, last] = 4.0 * keys.sum(0) / keys.sum(0).norm() * 40**0.5
    res = kernels.attend(keys, tokens, mask, 1e-5, None)
    assert res is not None
    pooled, (mean, rstd) = res
    torch.testing.assert_close(
        pooled.double(), _attend_reference(keys, tokens, mask, 1e-5), atol=2e-5, rtol=0
    )
    assert float(torch.from_numpy(rstd)[~mask].abs().max()) == 0.0  # padding: zero statistics
    # Later blocks reuse the first block's statistics and give the same result.
    again = kernels.attend(keys.expand(2, heads, 40), tokens, mask, 1e-5, (mean, rstd))
    torch.testing.assert_close(again[0], pooled, atol=0, rtol=0)
    # A token whose mean dwarfs its spread makes the fold unsafe: the kernel says so instead of guessing.
    offset = tokens.clone()
    offset[0, 0] = 50.0 + 0.01 * offset[0, 0]
    assert kernels.attend(keys, offset, mask, 1e-5, None) is None


def test_folded_gradients_match_naive() -> None:
    """Training uses the folded path, so its parameter gradients must be the naive path's."""
    torch.manual_seed(0)
    psi = _perturbed(ContextCompressor(CompressorConfig(token_dim=24, latent_dim=16, num_heads=4)), seed=3)
    tokens, mask = _padded_batch(3, 11, 24, seed=4)
    tokens = tokens.masked_fill(~mask[..., None], 0.0).requires_grad_()  # all-zero padding rows
    target = torch.randn(3, 16)
    grads = []
    for fn in (psi.forward, psi.naive_forward):
        psi.zero_grad()
        tokens.grad = None
        ((fn(tokens, mask) - target) ** 2).sum().backward()
        grads.append({"tokens": tokens.grad.clone()} | {n: p.grad.clone() for n, p in psi.named_parameters()})
    for name in grads[0]:
        torch.testing.assert_close(grads[0][name], grads[1][name], atol=1e-5, rtol=1e-4, msg=name)


def test_inference_folds_follow_parameter_changes() -> None:
    """Inference caches ψ's parameter-only products; every way of changing a parameter must refresh them."""
    torch.manual_seed(0)
    cfg = CompressorConfig(token_dim=24, latent_dim=16, num_heads=4)
    psi = _perturbed(ContextCompressor(cfg), seed=12)
    tokens, mask = _padded_batch(2, 9, 24, seed=13)

    def check(model: ContextCompressor) -> None:
        with torch.no_grad():
            torch.testing.assert_close(
                model(tokens, mask), model.naive_forward(tokens, mask), atol=1e-5, rtol=0
            )

    check(psi)
    with torch.no_grad():
        psi.blocks[1].v.weight.mul_(2.0)  # in place, like an optimiser step
    check(psi)
    other = _perturbed(ContextCompressor(cfg), seed=14)
    psi.load_state_dict(other.state_dict())  # copied in place
    check(psi)
    psi.load_state_dict(_perturbed(ContextCompressor(cfg), seed=15).state_dict(), assign=True)  # new objects
    check(psi)
    double = copy.deepcopy(psi).double()
    with torch.no_grad():
        torch.testing.assert_close(
            double(tokens.double(), mask).float(), psi(tokens, mask), atol=1e-5, rtol=0
        )
    with torch.inference_mode():  # parameters made here keep no version counter: no cache, same z
        fresh = ContextCompressor(cfg)
        torch.testing.assert_close(fresh(tokens, mask), fresh.naive_forward(tokens, mask), atol=1e-5, rtol=0)


def test_bench_floor_times_the_token_products() -> None:
    from fp2.bench.compressor import TOY_SHAPE, time_floor_at

    res = time_floor_at(TOY_SHAPE, iters=3, warmup=1)
    assert 0.0 < res["median"] <= res["p99"]


def test_large_token_offset_falls_back_to_exact_path() -> None:
    """μ² ≫ σ² would cancel in the folded float32 sums; ψ then computes the naive path itself."""
    torch.manual_seed(0)
    psi = _perturbed(ContextCompressor(CompressorConfig(token_dim=32, latent_dim=16, num_heads=2)), seed=5)
    tokens, mask = _padded_batch(2, 9, 32, seed=6)
    tokens = 50.0 + 0.1 * tokens
    with torch.no_grad():
        assert torch.equal(psi(tokens, mask), psi.naive_forward(tokens, mask))
        ref = copy.deepcopy(psi).double().naive_forward(tokens.double(), mask)
    torch.testing.assert_close(psi(tokens, mask).double(), ref, atol=1e-4, rtol=0)


@pytest.mark.parametrize("path", ["forward", "naive_forward"])
def test_padding_values_do_not_change_z(path: str) -> None:
    torch.manual_seed(0)
    psi = _perturbed(ContextCompressor(CompressorConfig(token_dim=16, latent_dim=8, num_heads=2)), seed=7)
    tokens, mask = _padded_batch(4, 10, 16, seed=8)
    other = tokens.clone()
    other[~mask] = (1e3 if path == "naive_forward" else 1e25) * torch.randn(int((~mask).sum()), 16)
    fn = getattr(psi, path)
    with torch.no_grad():
        z, z_other = fn(tokens, mask), fn(other, mask)
    torch.testing.assert_close(z, z_other, atol=1e-6, rtol=0)
    # A longer padded tail changes nothing either.
    longer = torch.cat([tokens, torch.randn(4, 5, 16)], dim=1)
    longer_mask = torch.cat([mask, torch.zeros(4, 5, dtype=torch.bool)], dim=1)
    with torch.no_grad():
        torch.testing.assert_close(fn(longer, longer_mask), z, atol=1e-5, rtol=0)


def test_bad_inputs_raise_clear_errors() -> None:
    psi = ContextCompressor(CompressorConfig(token_dim=16, latent_dim=8, num_heads=2))
    tokens = torch.randn(2, 5, 16)
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[1] = False
    for fn in (psi.forward, psi.naive_forward):
        with pytest.raises(ValueError, match=r"mask: sample\(s\) \[1\] have no valid token"):
            fn(tokens, mask)
    with pytest.raises(ValueError, match=r"tokens: expected shape \(B, S, 16\)"):
        psi(torch.randn(2, 5, 17), torch.ones(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask: expected a bool tensor"):
        psi(tokens, torch.ones(2, 5))
    with pytest.raises(ValueError, match="num_heads=3: expected a divisor of latent_dim=8"):
        CompressorConfig(token_dim=16, latent_dim=8, num_heads=3)


def _tiny_decoder(seed: int = 0) -> ReconstructionDecoder:
    torch.manual_seed(seed)
    cfg = DecoderConfig(token_dim=16, latent_dim=8, max_tokens=12, model_dim=16, num_heads=2, num_layers=1)
    return ReconstructionDecoder(cfg)


def test_decoder_output_depends_on_position_and_z() -> None:
    dec = _tiny_decoder().eval()
    z = torch.randn(2, 8)
    with torch.no_grad():
        out = dec(z, 10)
    assert out.shape == (2, 10, 16)
    assert (out[:, 0] - out[:, 1]).abs().max() > 1e-3  # positions differ
    assert (out[0] - out[1]).abs().max() > 1e-3  # different z, different reconstruction
    with pytest.raises(ValueError, match=r"num_tokens=13: expected 1\.\.max_tokens=12"):
        dec(z, 13)
    with pytest.raises(ValueError, match=r"z: expected shape \(B, 8\)"):
        dec(torch.randn(2, 9), 4)


def test_reconstruction_loss_ignores_padding() -> None:
    gen = torch.Generator().manual_seed(0)
    target = torch.randn(2, 6, 5, generator=gen)
    pred = target + 0.1 * torch.randn(2, 6, 5, generator=gen)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 3:] = False
    loss, parts = reconstruction_loss(pred, target, mask, cos_weight=0.5)
    garbage = pred.clone()
    garbage[1, 3:] = float("nan")
    target_garbage = target.clone()
    target_garbage[1, 3:] = 1e6
    loss_g, parts_g = reconstruction_loss(garbage, target_garbage, mask, cos_weight=0.5)
    # With NaN in padded predictions the masked mean must still be finite and equal.
    assert torch.isfinite(loss_g)
    torch.testing.assert_close(loss_g, loss)
    valid_p, valid_t = pred[mask], target[mask]
    mse = ((valid_p - valid_t) ** 2).mean()
    cos = torch.nn.functional.cosine_similarity(valid_p, valid_t, dim=-1).mean()
    torch.testing.assert_close(parts["mse"], mse)
    torch.testing.assert_close(parts["cos_sim"], cos)
    torch.testing.assert_close(loss, mse + 0.5 * (1 - cos))
    assert torch.equal(parts_g["mse"], parts["mse"])
    with pytest.raises(ValueError, match="mask: no valid token"):
        reconstruction_loss(pred, target, torch.zeros(2, 6, dtype=torch.bool))


def test_checkpoint_round_trip_is_exact(tmp_path: Path) -> None:
    torch.manual_seed(0)
    psi = _perturbed(ContextCompressor(CompressorConfig(token_dim=16, latent_dim=8, num_heads=2)), seed=9)
    dec = _perturbed(_tiny_decoder(), seed=10)
    tokens, mask = _padded_batch(3, 12, 16, seed=11)
    save_compressor(tmp_path / "psi", psi)
    save_decoder(tmp_path / "dec", dec)
    psi2, dec2 = load_compressor(tmp_path / "psi"), load_decoder(tmp_path / "dec")
    assert psi2.cfg == psi.cfg and dec2.cfg == dec.cfg
    with torch.no_grad():
        z, z2 = psi(tokens, mask), psi2(tokens, mask)
        assert torch.equal(z, z2)
        assert torch.equal(dec.eval()(z, 12, mask), dec2(z2, 12, mask))
    # ψ ships alone: its checkpoint holds no decoder tensor.
    assert not any(k.startswith(("queries", "layers", "head")) for k in psi2.state_dict())


def test_checkpoint_errors(tmp_path: Path) -> None:
    psi = ContextCompressor(CompressorConfig(token_dim=16, latent_dim=8, num_heads=2))
    save_compressor(tmp_path / "psi", psi)
    save_decoder(tmp_path / "dec", _tiny_decoder())
    with pytest.raises(CheckpointError, match=r"expected 'fp2\.compressor'"):
        load_compressor(tmp_path / "dec")
    with pytest.raises(CheckpointError, match=r"expected 'fp2\.compressor_decoder'"):
        load_decoder(tmp_path / "psi")
    # A config that disagrees with the stored tensors is a shape mismatch, named.
    header_path = tmp_path / "psi" / "config.json"
    header = json.loads(header_path.read_text())
    header["config"]["token_dim"] = 20
    header_path.write_text(json.dumps(header))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        load_compressor(tmp_path / "psi")
    header["config"]["num_heads"] = 3
    header_path.write_text(json.dumps(header))
    with pytest.raises(CheckpointError, match="num_heads=3"):
        load_compressor(tmp_path / "psi")
    weights = tmp_path / "dec" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_decoder(tmp_path / "dec")


def _structured_tokens(n: int, seed: int, s: int = 32, dim: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """Tokens from an 8-D per-sample latent through a fixed random nonlinear map, plus positional structure.

    The map and positional codes are fixed (seed 1234); ``seed`` draws the latents and padding lengths.
    """
    latent, code = 8, 4
    fixed = torch.Generator().manual_seed(1234)
    w1 = torch.randn(latent + code, 96, generator=fixed) / (latent + code) ** 0.5
    w2 = torch.randn(96, dim, generator=fixed) / 96**0.5
    pos_code = torch.randn(s, code, generator=fixed)
    pos_emb = 0.3 * torch.randn(s, dim, generator=fixed)
    gen = torch.Generator().manual_seed(seed)
    h = torch.randn(n, latent, generator=gen)
    inp = torch.cat([h[:, None, :].expand(n, s, latent), pos_code.expand(n, s, code)], dim=-1)
    tokens = torch.tanh(1.5 * inp @ w1) @ w2 + pos_emb
    lengths = torch.randint(s // 2, s + 1, (n,), generator=gen)
    mask = torch.arange(s)[None] < lengths[:, None]
    return tokens.masked_fill(~mask[..., None], 0.0), mask


def test_training_learns_a_useful_bottleneck() -> None:
    torch.manual_seed(0)
    psi = ContextCompressor(CompressorConfig(token_dim=64, latent_dim=32, num_heads=4))
    dec_cfg = DecoderConfig(token_dim=64, latent_dim=32, max_tokens=32, model_dim=64, num_heads=4)
    dec = ReconstructionDecoder(dec_cfg)
    train, held_out = _structured_tokens(1024, seed=1), _structured_tokens(256, seed=2)
    before = evaluate_reconstruction(psi, dec, *held_out)
    # One thread: two OpenMP threads on two shared, busy cores are several times slower than one.
    with single_thread():
        history = train_compressor_steps(psi, dec, train, steps=150, lr=3e-3, cos_weight=1.0, seed=0)
    after = evaluate_reconstruction(psi, dec, *held_out)
    with torch.no_grad():  # the same decoder fed another sample's z: what position alone explains
        z = psi.eval()(*held_out)
        shuffled = dec.eval()(torch.roll(z, 1, dims=0), 32, held_out[1])
        _, parts = reconstruction_loss(shuffled, held_out[0], held_out[1])
    # Observed: untrained cos 0.013, trained 0.954, trained with shuffled z 0.407 (MSE 0.986 → 0.062).
    assert len(history) == 150 and history[-1].loss < history[0].loss
    assert after["cos_sim"] >= before["cos_sim"] + 0.2
    assert after["cos_sim"] >= float(parts["cos_sim"]) + 0.2  # z carries the sample, not just positions
    assert after["mse"] < 0.5 * before["mse"]


def test_training_data_forms() -> None:
    """A list of batches is re-iterated per epoch; a one-shot iterator that runs dry is an error."""
    psi = ContextCompressor(CompressorConfig(token_dim=16, latent_dim=8, num_heads=2))
    dec = _tiny_decoder()
    batches = [_padded_batch(2, 12, 16, seed=i) for i in range(2)]
    with single_thread():
        history = train_compressor_steps(psi, dec, batches, steps=5, lr=1e-3)
        assert [r.step for r in history] == list(range(5))
        with pytest.raises(ValueError, match="ran out of batches after 2 of 5 steps"):
            train_compressor_steps(psi, dec, iter(batches), steps=5)
    wrong = ReconstructionDecoder(DecoderConfig(token_dim=16, latent_dim=4, max_tokens=12, model_dim=16))
    with pytest.raises(ValueError, match="do not match the compressor's 16/8"):
        train_compressor_steps(psi, wrong, batches, steps=1)
