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


@dataclass(frozen=True)
class Broken:
    """A plugin (or one name it registered) that was set aside: ``reason`` says why, in one line."""

    plugin: str
    distribution: str
    reason: str


class FP2PluginManager:
    """Loads plugins and collects their specs. Use :func:`get_plugin_manager` for the process-wide one.

    A plugin that fails to import, clashes with another plugin's entry-point name or raises in a hook is
    set aside as broken (:meth:`broken`, shown by ``fp2 plugins``) instead of stopping every command; a
    backend/task/robot name claimed by two plugins is usable by neither (FP2's own builtin keeps it), and
    asking for it is the error that names both.
    """

    def __init__(self, *, autoload_third_party: bool | None = None, load_entry_points: bool = True) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._distribution: dict[str, str] = {}
        self._registry: dict[str, dict[str, Registered]] | None = None
        self._load_broken: list[Broken] = []
        self._hook_broken: list[Broken] = []
        self._clashes: dict[str, dict[str, str]] = {kind: {} for kind in _HOOK_FOR_KIND}
        if autoload_third_party is None:
            autoload_third_party = os.environ.get(DISABLE_AUTOLOAD_ENV, "") not in ("1", "true", "yes")
        if load_entry_points:
            self._load_entry_points(third_party=autoload_third_party)
        self.pm.check_pending()

    def _load_entry_points(self, *, third_party: bool) -> None:
        # FP2's own entry points first, so a third-party one reusing a builtin's name is the one set aside.
        eps = sorted(
            md.entry_points(group=ENTRY_POINT_GROUP),
            key=lambda e: (e.name, self._dist_name(e) != BUILTIN_DISTRIBUTION, self._dist_name(e)),
        )
        for ep in eps:
            dist = self._dist_name(ep)
            if dist != BUILTIN_DISTRIBUTION and not third_party:
                log.info(
                    "skipping third-party fp2 plugin %s from %s (%s=1)", ep.name, dist, DISABLE_AUTOLOAD_ENV
                )
                continue
            if self.pm.get_plugin(ep.name) is not None:
                other = self._distribution.get(ep.name, "?")
                self._set_aside(
                    ep.name,
                    dist,
                    f"two fp2 plugins are both named {ep.name!r}: from {other} and from {dist}; "
                    f"the one from {dist} is not loaded (uninstall one or rename its entry point)",
                )
                continue
            try:
                plugin = ep.load()
            except Exception as e:
                error = f"{type(e).__name__}: {e}".replace("\n", " ")
                self._set_aside(ep.name, dist, f"failed to import ({ep.value}): {error}")
                continue
            self.register(plugin, name=ep.name, distribution=dist)

    @staticmethod
    def _dist_name(ep: md.EntryPoint) -> str:
        return ep.dist.name if ep.dist is not None else "?"

    def _set_aside(self, plugin: str, distribution: str, reason: str) -> None:
        self._load_broken.append(Broken(plugin, distribution, reason))
        log.warning("fp2 plugin %r (%s) is broken and was skipped: %s", plugin, distribution, reason)

    def broken(self) -> list[Broken]:
        """Plugins set aside at load time or while registering, and names claimed by two plugins."""
        self.registry()
        return [*self._load_broken, *self._hook_broken]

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
        """Every plugin's specs; a plugin whose hook raises or registers a bad spec contributes none."""
        claims: dict[str, dict[str, list[Registered]]] = {kind: {} for kind in _HOOK_FOR_KIND}
        failed: dict[str, Broken] = {}
        for kind, (hook_name, spec_type) in _HOOK_FOR_KIND.items():
            hook = getattr(self.pm.hook, hook_name)
            # Call implementations one by one so each spec is attributed to the plugin that gave it.
            for impl in hook.get_hookimpls():
                plugin_name = impl.plugin_name
                if plugin_name in failed:
                    continue
                given: list[Registered] = []

                def register(
                    spec: Any,
                    *,
                    _plugin: str = plugin_name,
                    _spec_type: type = spec_type,
                    _hook: str = hook_name,
                    _given: list[Registered] = given,
                ) -> None:
                    if not isinstance(spec, _spec_type):
                        raise PluginError(
                            f"plugin {_plugin!r} registered {type(spec).__name__} via {_hook}; "
                            f"expected {_spec_type.__name__}"
                        )
                    _given.append(Registered(spec, _plugin, self._distribution.get(_plugin, "?")))

                try:
                    self._call(impl, hook_name, register=register)
                except PluginError as e:
                    dist = self._distribution.get(plugin_name, "?")
                    failed[plugin_name] = Broken(plugin_name, dist, str(e))
                    continue
                for reg in given:
                    claims[kind].setdefault(reg.spec.name, []).append(reg)
        self._hook_broken = list(failed.values())
        registry: dict[str, dict[str, Registered]] = {kind: {} for kind in _HOOK_FOR_KIND}
        self._clashes = {kind: {} for kind in _HOOK_FOR_KIND}
        for kind, names in claims.items():
            for name, regs in names.items():
                regs = [r for r in regs if r.plugin not in failed]
                if not regs:
                    continue
                if len(regs) == 1:
                    registry[kind][name] = regs[0]
                    continue
                owners = " and ".join(f"{r.plugin!r} ({r.distribution})" for r in regs)
                message = f"{kind} name {name!r} is claimed by two plugins: {owners}"
                builtin = [r for r in regs if r.distribution == BUILTIN_DISTRIBUTION]
                if len(builtin) == 1:  # FP2's own keeps its name; the other plugins' claim is set aside
                    registry[kind][name] = builtin[0]
                    message += f"; {builtin[0].plugin!r} ({BUILTIN_DISTRIBUTION}) keeps it"
                else:
                    self._clashes[kind][name] = message + "; neither is used (uninstall or rename one)"
                for r in regs:
                    if r not in builtin or len(builtin) != 1:
                        self._hook_broken.append(Broken(r.plugin, r.distribution, message))
        for b in self._hook_broken:
            log.warning("fp2 plugin %r (%s) is broken: %s", b.plugin, b.distribution, b.reason)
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
            if name in self._clashes[kind]:
                raise PluginError(self._clashes[kind][name])
            known = ", ".join(sorted(self.registry()[kind])) or "none"
            broken = sorted({b.plugin for b in self.broken()})
            hint = f"; broken plugins, which may provide it: {', '.join(broken)}" if broken else ""
            raise UnknownNameError(
                f"no {kind} named {name!r} is registered (known: {known}){hint}; see `fp2 plugins`"
            )
        return found

    def backend(self, name: str) -> BackendSpec:
        return self.get("backend", name).spec  # type: ignore[return-value]

    def task(self, name: str) -> TaskSpec:
        return self.get("task", name).spec  # type: ignore[return-value]

    def robot(self, name: str) -> RobotSpec:
        return self.get("robot", name).spec  # type: ignore[return-value]

    def add_commands(self, app: Any) -> None:
        """Add every plugin's commands to ``app``; a plugin whose hook raises is set aside (its commands may
        be partly added)."""
        for impl in self.pm.hook.fp2_register_commands.get_hookimpls():
            try:
                self._call(impl, "fp2_register_commands", app=app)
            except PluginError as e:
                self._set_aside(impl.plugin_name, self._distribution.get(impl.plugin_name, "?"), str(e))


@lru_cache(maxsize=1)
def get_plugin_manager() -> FP2PluginManager:
    """The process-wide plugin manager (entry points are read once)."""
    return FP2PluginManager()


def reset_plugin_manager() -> None:
    """Forget the cached manager, e.g. after installing a plugin or changing the env var in tests."""
    get_plugin_manager.cache_clear()


def iter_specs(kind: str) -> Iterable[Registered]:
    return get_plugin_manager().list(kind)
