"""The one plugin loader: pluggy over the ``fp2`` entry-point group, builtins included."""

from __future__ import annotations

import importlib.metadata as md
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import pluggy

from fp2.errors import FP2Error
from fp2.plugins import hookspecs
from fp2.plugins.specs import BackendSpec, RobotSpec, TaskSpec, _Spec

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "fp2"
BUILTIN_DISTRIBUTION = "fp2"
DISABLE_AUTOLOAD_ENV = "FP2_DISABLE_PLUGIN_AUTOLOAD"

_HOOK_FOR_KIND = {
    "backend": ("fp2_register_backends", BackendSpec),
    "task": ("fp2_register_tasks", TaskSpec),
    "robot": ("fp2_register_robots", RobotSpec),
}


class PluginError(FP2Error, RuntimeError):
    """A plugin failed to load, registered a bad spec, or clashes with another plugin."""


class UnknownNameError(FP2Error, KeyError):
    """No plugin registered the requested backend/task/robot name."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


@dataclass(frozen=True)
class Registered:
    """A spec together with the plugin (entry-point name) and distribution that provided it."""

    spec: _Spec
    plugin: str
    distribution: str


class FP2PluginManager:
    """Loads plugins and collects their specs. Use :func:`get_plugin_manager` for the process-wide one."""

    def __init__(self, *, autoload_third_party: bool | None = None, load_entry_points: bool = True) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._distribution: dict[str, str] = {}
        self._registry: dict[str, dict[str, Registered]] | None = None
        if autoload_third_party is None:
            autoload_third_party = os.environ.get(DISABLE_AUTOLOAD_ENV, "") not in ("1", "true", "yes")
        if load_entry_points:
            self._load_entry_points(third_party=autoload_third_party)
        self.pm.check_pending()

    def _load_entry_points(self, *, third_party: bool) -> None:
        for ep in sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            if dist != BUILTIN_DISTRIBUTION and not third_party:
                log.info(
                    "skipping third-party fp2 plugin %s from %s (%s=1)", ep.name, dist, DISABLE_AUTOLOAD_ENV
                )
                continue
            if self.pm.get_plugin(ep.name) is not None:
                other = self._distribution.get(ep.name, "?")
                raise PluginError(
                    f"two fp2 plugins are both named {ep.name!r}: from {other} and from {dist}; "
                    "uninstall one or rename its entry point"
                )
            try:
                plugin = ep.load()
            except Exception as e:
                raise PluginError(
                    f"fp2 plugin {ep.name!r} from {dist} failed to import ({ep.value}): {e}"
                ) from e
            self.register(plugin, name=ep.name, distribution=dist)

    def register(self, plugin: Any, *, name: str, distribution: str = "<local>") -> None:
        """Register a plugin object (a module or any object with hookimpls) under ``name``."""
        self.pm.register(plugin, name=name)
        self._distribution[name] = distribution
        self._registry = None
        self.pm.check_pending()

    def unregister(self, name: str) -> None:
        self.pm.unregister(name=name)
        self._distribution.pop(name, None)
        self._registry = None

    def plugin_names(self) -> list[str]:
        return sorted(n for n, _ in self.pm.list_name_plugin())

    def _collect(self) -> dict[str, dict[str, Registered]]:
        registry: dict[str, dict[str, Registered]] = {kind: {} for kind in _HOOK_FOR_KIND}
        for kind, (hook_name, spec_type) in _HOOK_FOR_KIND.items():
            hook = getattr(self.pm.hook, hook_name)
            # Call implementations one by one so each spec is attributed to the plugin that gave it.
            for impl in hook.get_hookimpls():
                plugin_name = impl.plugin_name

                def register(
                    spec: Any,
                    *,
                    _plugin: str = plugin_name,
                    _kind: str = kind,
                    _spec_type: type = spec_type,
                    _hook: str = hook_name,
                ) -> None:
                    if not isinstance(spec, _spec_type):
                        raise PluginError(
                            f"plugin {_plugin!r} registered {type(spec).__name__} via {_hook}; "
                            f"expected {_spec_type.__name__}"
                        )
                    existing = registry[_kind].get(spec.name)
                    if existing is not None:
                        raise PluginError(
                            f"{_kind} name {spec.name!r} is claimed by two plugins: "
                            f"{existing.plugin!r} ({existing.distribution}) and {_plugin!r} "
                            f"({self._distribution.get(_plugin, '?')})"
                        )
                    registry[_kind][spec.name] = Registered(
                        spec, _plugin, self._distribution.get(_plugin, "?")
                    )

                self._call(impl, hook_name, register=register)
        return registry

    def _call(self, impl: Any, hook_name: str, **kwargs: Any) -> None:
        """Call one plugin's hook; an exception it raises is reported with the plugin and distribution."""
        try:
            impl.function(**kwargs)
        except PluginError:
            raise
        except Exception as e:
            plugin = impl.plugin_name
            raise PluginError(
                f"plugin {plugin!r} (distribution {self._distribution.get(plugin, '?')}) failed in "
                f"{hook_name}: {type(e).__name__}: {e}"
            ) from e

    def registry(self) -> dict[str, dict[str, Registered]]:
        if self._registry is None:
            self._registry = self._collect()
        return self._registry

    def list(self, kind: str) -> list[Registered]:
        if kind not in _HOOK_FOR_KIND:
            raise ValueError(f"kind {kind!r}: expected one of {sorted(_HOOK_FOR_KIND)}")
        return [self.registry()[kind][n] for n in sorted(self.registry()[kind])]

    def get(self, kind: str, name: str) -> Registered:
        found = self.registry()[kind].get(name)
        if found is None:
            known = ", ".join(sorted(self.registry()[kind])) or "none"
            raise UnknownNameError(
                f"no {kind} named {name!r} is registered (known: {known}); see `fp2 plugins`"
            )
        return found

    def backend(self, name: str) -> BackendSpec:
        return self.get("backend", name).spec  # type: ignore[return-value]

    def task(self, name: str) -> TaskSpec:
        return self.get("task", name).spec  # type: ignore[return-value]

    def robot(self, name: str) -> RobotSpec:
        return self.get("robot", name).spec  # type: ignore[return-value]

    def add_commands(self, app: Any) -> None:
        for impl in self.pm.hook.fp2_register_commands.get_hookimpls():
            self._call(impl, "fp2_register_commands", app=app)


@lru_cache(maxsize=1)
def get_plugin_manager() -> FP2PluginManager:
    """The process-wide plugin manager (entry points are read once)."""
    return FP2PluginManager()


def reset_plugin_manager() -> None:
    """Forget the cached manager, e.g. after installing a plugin or changing the env var in tests."""
    get_plugin_manager.cache_clear()


def iter_specs(kind: str) -> Iterable[Registered]:
    return get_plugin_manager().list(kind)
