"""The one config mechanism: frozen dataclasses, serialised to JSON-able dicts, overridable by ``k=v``.

Every model, task and training config in FP2 is a frozen dataclass. ``config_to_dict`` /
``config_from_dict`` are strict (unknown or missing keys are errors naming the key) so that a
checkpoint written by one version never silently loads into a different shape.
"""

from __future__ import annotations

import dataclasses
import json
import operator
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from fp2.errors import FP2Error


class ConfigError(FP2Error, ValueError):
    """A config value or override is invalid; the message names the key and what was expected."""


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Turn a (possibly nested) frozen dataclass into plain JSON-able values (tuples become lists)."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise ConfigError(f"expected a dataclass instance, got {type(cfg).__name__}")
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        out[f.name] = _to_plain(getattr(cfg, f.name))
    return out


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return config_to_dict(value)
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _to_plain(v) for k, v in value.items()}
    return value


def config_from_dict[C](cls: type[C], data: Mapping[str, Any], *, where: str = "config") -> C:
    """Build ``cls`` from ``data``; unknown keys raise, missing keys fall back to field defaults."""
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown} for {cls.__name__}; expected some of {sorted(names)}"
        )
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], f"{where}.{f.name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key {f.name!r} for {cls.__name__}")
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            keys = ", ".join(f.name for f in dataclasses.fields(tp))
            raise ConfigError(
                f"{where}: is a nested config ({tp.__name__}), not a value; got {value!r} "
                f"(set one of its keys instead, e.g. {where.split('.', 1)[-1]}.<key>=...; keys: {keys})"
            )
        return config_from_dict(tp, value, where=where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, where)
            except (ConfigError, TypeError, ValueError):
                continue
        raise ConfigError(f"{where}: {value!r} does not match {tp}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, where) for v in value)
        if args and len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
        return (
            tuple(_coerce(a, v, where) for a, v in zip(args, value, strict=False)) if args else tuple(value)
        )
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {list(args)}")
        return value
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if tp is int and isinstance(value, bool):
        raise ConfigError(f"{where}: expected int, got bool")
    if tp in (int, str, bool) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def require_range(cfg: Any, **bounds: tuple[float | None, float | None]) -> None:
    """Raise :class:`ConfigError` unless each named field of ``cfg`` lies within ``(low, high)``. Integer
    bounds are inclusive (``steps=(1, None)``: at least 1), float bounds exclusive (a fraction
    ``(0.0, 1.0)``, a learning rate ``(0.0, None)``). Configs call it in ``__post_init__``, so a bad value
    fails before any work."""
    for name, (low, high) in bounds.items():
        value = getattr(cfg, name)
        closed = isinstance(low if low is not None else high, int)
        too_low = low is not None and (value < low if closed else value <= low)
        too_high = high is not None and (value > high if closed else value >= high)
        if too_low or too_high:
            lo = "" if low is None else (f"[{low}" if closed else f"({low}")
            want = (
                (f">= {low}" if closed else f"> {low}")
                if high is None
                else f"in {lo}, {high}" + ("]" if closed else ")")
            )
            raise ConfigError(f"{type(cfg).__name__}.{name}: expected {want}, got {value!r}")


def require_multiple(cfg: Any, **divisors: str) -> None:
    """Raise :class:`ConfigError` unless each named field of ``cfg`` is a multiple of the field (or dotted
    path, e.g. ``"encoder.patch_size"``) named as its divisor: ``require_multiple(cfg, d_model="num_heads")``.
    Configs call it in ``__post_init__``."""
    for name, divisor in divisors.items():
        value, by = getattr(cfg, name), operator.attrgetter(divisor)(cfg)
        if by < 1 or value % by != 0:
            raise ConfigError(f"{type(cfg).__name__}.{name}={value}: expected a multiple of {divisor}={by}")


def parse_override_value(text: str) -> Any:
    """``--set`` values are JSON when they parse as JSON (numbers, lists, true/false), else strings."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides[C](cfg: C, overrides: Iterable[str]) -> C:
    """Return ``cfg`` with ``key=value`` overrides applied (``a.b=1`` reaches nested dataclasses)."""
    data = config_to_dict(cfg)
    overrides = list(overrides)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ConfigError(f"override {item!r}: {p!r} is not a nested config of {type(cfg).__name__}")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(
                f"override {item!r}: unknown key {key!r} for {type(cfg).__name__}; known: {sorted(node)}"
            )
        value = parse_override_value(raw)
        if isinstance(node[parts[-1]], dict) and not isinstance(value, dict):
            raise ConfigError(
                f"override {item!r}: {key!r} is a nested config, not a value; set one of its keys "
                f"({', '.join(f'{key}.{k}' for k in sorted(node[parts[-1]]))})"
            )
        node[parts[-1]] = value
    try:
        return config_from_dict(type(cfg), data, where=type(cfg).__name__)
    except ConfigError:
        raise
    except ValueError as err:  # a config's own __post_init__ check failed on the overridden values
        raise ConfigError(f"override {' '.join(overrides)!r}: {err}") from err
