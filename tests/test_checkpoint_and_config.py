"""The one checkpoint format and the one config mechanism."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from fp2.checkpoint import (
    CheckpointError,
    load_state_strict,
    read_checkpoint,
    write_checkpoint,
)
from fp2.config import ConfigError, apply_overrides, config_from_dict, config_to_dict, require_multiple


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    sizes: tuple[int, ...] = (1, 2)
    inner: Inner = Inner()
    flag: bool = False


def test_config_round_trip_and_overrides() -> None:
    cfg = Outer(sizes=(3, 4), inner=Inner(gain=2.5))
    assert config_from_dict(Outer, json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    over = apply_overrides(cfg, ["inner.gain=7", "flag=true", "sizes=[5]", "name=peg"])
    assert over == Outer(name="peg", sizes=(5,), inner=Inner(gain=7.0), flag=True)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [(["nope=1"], "unknown key 'nope'"), (["inner.gain=abc"], "expected"), (["gain"], "key=value")],
)
def test_bad_overrides_name_the_key(overrides, match) -> None:
    with pytest.raises(ConfigError, match=match):
        apply_overrides(Outer(), overrides)


@dataclass(frozen=True)
class Checked:
    gain: float = 1.0

    def __post_init__(self) -> None:
        if self.gain <= 0:
            raise ValueError(f"Checked.gain={self.gain}: expected > 0")


def test_an_override_that_fails_the_configs_own_check_is_a_config_error() -> None:
    """A task's ``__post_init__`` raises ValueError; through ``--set`` that is the user's input, so the CLI
    prints it as one line (ConfigError) instead of an internal-error traceback."""
    with pytest.raises(ConfigError, match=r"override 'gain=-2': Checked.gain=-2.0: expected > 0"):
        apply_overrides(Checked(), iter(["gain=-2"]))


@dataclass(frozen=True)
class Shaped:
    width: int = 64
    heads: int = 4
    inner: Inner = Inner(gain=8.0)


def test_require_multiple_names_both_fields() -> None:
    require_multiple(Shaped(), width="heads")
    require_multiple(Shaped(width=24), width="inner.gain")  # a dotted path names a nested field
    with pytest.raises(ConfigError, match=r"Shaped.width=30: expected a multiple of heads=4"):
        require_multiple(Shaped(width=30), width="heads")
    with pytest.raises(ConfigError, match=r"expected a multiple of heads=0"):  # not a ZeroDivisionError
        require_multiple(Shaped(heads=0), width="heads")


def test_unknown_config_key_is_an_error() -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        config_from_dict(Outer, {"name": "a", "bogus": 1})


def _module() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.Linear(3, 2))


def test_exact_round_trip(tmp_path: Path) -> None:
    m = _module()
    write_checkpoint(
        tmp_path / "c", type="t", config={"a": 1}, state_dict=m.state_dict(), stats={"s": torch.ones(2)}
    )
    ck = read_checkpoint(tmp_path / "c", expected_type="t")
    m2 = torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.Linear(3, 2))
    load_state_strict(m2, ck.state_dict, where="c")
    for a, b in zip(m.state_dict().values(), m2.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert ck.config == {"a": 1} and torch.equal(ck.stats["s"], torch.ones(2))


def test_wrong_type_version_and_truncation(tmp_path: Path) -> None:
    d = write_checkpoint(tmp_path / "c", type="t", config={}, state_dict=_module().state_dict())
    with pytest.raises(CheckpointError, match="type 't', expected 'u'"):
        read_checkpoint(d, expected_type="u")
    header = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**header, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format_version 99"):
        read_checkpoint(d)
    (d / "config.json").write_text(json.dumps(header))
    weights = d / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        read_checkpoint(d)
    with pytest.raises(CheckpointError, match="not a directory"):
        read_checkpoint(tmp_path / "missing")


def test_shape_mismatch_names_the_tensor(tmp_path: Path) -> None:
    d = write_checkpoint(tmp_path / "c", type="t", config={}, state_dict=_module().state_dict())
    other = torch.nn.Sequential(torch.nn.Linear(4, 5), torch.nn.Linear(5, 2))
    with pytest.raises(CheckpointError, match=r"0\.weight: checkpoint \(3, 4\) vs model \(5, 4\)"):
        load_state_strict(other, read_checkpoint(d).state_dict, where=str(d))


def test_failed_write_keeps_previous_checkpoint(tmp_path: Path) -> None:
    target = write_checkpoint(tmp_path / "c", type="t", config={"v": 1}, state_dict=_module().state_dict())
    with pytest.raises(TypeError):
        write_checkpoint(target, type="t", config={"v": object()}, state_dict=_module().state_dict())
    assert read_checkpoint(target).config == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["c"]  # no temp directories left behind
