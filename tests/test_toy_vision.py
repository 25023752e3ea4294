"""The toy RFM's vision: spatial soft-argmax keypoints, random shift, and the token count ψ sees."""

from __future__ import annotations

import pytest
import torch

from fp2.config import ConfigError
from fp2_adapters.toy.backend import ToyBackend
from fp2_adapters.toy.config import tiny_config
from fp2_adapters.toy.vision import random_shift, spatial_soft_argmax


def test_soft_argmax_finds_a_peak_with_sub_cell_precision() -> None:
    logits = torch.full((1, 2, 8, 8), -50.0)
    logits[0, 0, 2, 5] = 50.0  # one sharp peak: row 2, column 5
    logits[0, 1, 6, 1] = logits[0, 1, 6, 2] = 50.0  # two equal peaks: halfway between columns 1 and 2
    pos, weights = spatial_soft_argmax(logits)
    cell = 2.0 / 7.0
    assert torch.allclose(pos[0, 0], torch.tensor([-1 + 5 * cell, -1 + 2 * cell]), atol=1e-5)
    assert torch.allclose(pos[0, 1], torch.tensor([-1 + 1.5 * cell, -1 + 6 * cell]), atol=1e-5)
    assert torch.allclose(weights.sum(-1), torch.ones(1, 2))


def test_random_shift_moves_content_by_at_most_pad_pixels() -> None:
    img = torch.zeros(16, 3, 12, 12)
    img[:, :, 6, 6] = 1.0
    out = random_shift(img, 2, generator=torch.Generator().manual_seed(0))
    assert out.shape == img.shape
    rows, cols = torch.nonzero(out[:, 0] > 0.5, as_tuple=True)[1:]
    assert ((rows - 6).abs() <= 2).all() and ((cols - 6).abs() <= 2).all()
    assert len({(int(r), int(c)) for r, c in zip(rows, cols, strict=True)}) > 1  # it does shift
    assert torch.equal(random_shift(img, 0), img)


@pytest.mark.parametrize("encoder", ["keypoints", "patches"])
def test_token_count_matches_config_for_both_encoders(encoder: str) -> None:
    backend = ToyBackend.create(tiny=True, image_encoder=encoder)
    out = backend.infer(backend.make_fake_batch(2))
    assert out.tokens.shape == (2, backend.config.num_tokens, backend.token_dim)


def test_shift_is_training_only_and_config_is_checked() -> None:
    backend = ToyBackend.create(tiny=True, shift_px=2, shift_cameras=("global", "wrist"))
    batch = backend.make_fake_batch(2)
    a, b = backend.infer(batch), backend.infer(batch)
    assert torch.equal(a.actions, b.actions)  # inference never augments
    with pytest.raises(ConfigError, match="shift_cameras"):
        tiny_config(shift_cameras=("side",))
    with pytest.raises(ConfigError, match="image_encoder"):
        tiny_config(image_encoder="resnet")
