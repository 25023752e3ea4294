"""Writing an FP2 plugin — the whole guide.

FP2 discovers backends (RFMs), tasks and robots through the ``fp2`` entry-point group with pluggy.
A plugin is a module with one or more hook implementations::

    # my_fp2_plugin.py
    from fp2.plugins import BackendSpec, hookimpl

    @hookimpl
    def fp2_register_backends(register):
        register(BackendSpec(name="my_vla", factory=make_backend, description="My VLA"))

and one line in the distribution's ``pyproject.toml``::

    [project.entry-points.fp2]
    my_vla = "my_fp2_plugin"

``pip install -e .`` it and ``fp2 plugins`` lists it. Hooks: ``fp2_register_backends``,
``fp2_register_tasks``, ``fp2_register_robots``, ``fp2_register_commands`` (see
:mod:`fp2.plugins.hookspecs`). Two plugins registering the same name is an error naming both when that
name is used; a plugin that fails to import, clashes or raises in a hook is listed as broken by
``fp2 plugins`` and skipped, so it does not stop the commands that do not use it.
Set ``FP2_DISABLE_PLUGIN_AUTOLOAD=1`` to load only FP2's builtin plugins (which use the same group).
``fp2 new-adapter NAME --out DIR`` writes a working backend plugin package to start from.
"""

from __future__ import annotations

from fp2.plugins.hookspecs import hookimpl, hookspec
from fp2.plugins.manager import (
    DISABLE_AUTOLOAD_ENV,
    ENTRY_POINT_GROUP,
    Broken,
    FP2PluginManager,
    PluginError,
    Registered,
    UnknownNameError,
    get_plugin_manager,
    reset_plugin_manager,
)
from fp2.plugins.specs import BackendSpec, RobotSpec, TaskSpec

__all__ = [
    "DISABLE_AUTOLOAD_ENV",
    "ENTRY_POINT_GROUP",
    "BackendSpec",
    "Broken",
    "FP2PluginManager",
    "PluginError",
    "Registered",
    "RobotSpec",
    "TaskSpec",
    "UnknownNameError",
    "get_plugin_manager",
    "hookimpl",
    "hookspec",
    "reset_plugin_manager",
]
