"""Plugin discovery through real entry points, duplicate names, the autoload switch, broken plugins."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from fp2.plugins import BackendSpec, Broken, FP2PluginManager, PluginError, UnknownNameError, hookimpl

BACKEND_PLUGIN = """
from fp2.plugins import BackendSpec, hookimpl

@hookimpl
def fp2_register_backends(register):
    register(BackendSpec(name="{name}", factory=dict, description="fake"))
"""


def test_builtin_toy_and_example_adapter_found_through_entry_points() -> None:
    pm = FP2PluginManager()
    backends = {r.spec.name: r for r in pm.list("backend")}
    assert backends["toy"].distribution == "fp2"
    # examples/fp2-example-adapter is pip-installed by the bootstrap like any third-party package.
    assert backends["example_vla"].distribution == "fp2-example-vla"
    assert backends["example_vla"].plugin == "example_vla"


def test_fake_distribution_is_discovered(install_fake_plugin) -> None:
    install_fake_plugin("acme-fp2", "acme", BACKEND_PLUGIN.format(name="acme_vla"))
    got = FP2PluginManager().get("backend", "acme_vla")
    assert (got.plugin, got.distribution) == ("acme", "acme-fp2")


def _broken(pm: FP2PluginManager) -> dict[str, Broken]:
    return {b.plugin: b for b in pm.broken()}


def test_a_plugin_claiming_a_builtin_name_is_set_aside_and_the_builtin_kept(install_fake_plugin) -> None:
    install_fake_plugin("evil-fp2", "evil", BACKEND_PLUGIN.format(name="toy"))
    pm = FP2PluginManager()
    assert pm.get("backend", "toy").distribution == "fp2"
    reason = _broken(pm)["evil"].reason
    assert "'toy'" in reason and "evil" in reason and "(fp2)" in reason and "keeps it" in reason


def test_a_name_claimed_by_two_third_party_plugins_is_refused_naming_both(install_fake_plugin) -> None:
    install_fake_plugin("acme-fp2", "acme", BACKEND_PLUGIN.format(name="shared_vla"))
    install_fake_plugin("rival-fp2", "rival", BACKEND_PLUGIN.format(name="shared_vla"))
    pm = FP2PluginManager()
    with pytest.raises(PluginError, match=r"'shared_vla'.*'acme' \(acme-fp2\).*'rival' \(rival-fp2\)"):
        pm.backend("shared_vla")
    assert {"acme", "rival"} <= set(_broken(pm))
    assert pm.backend("toy").name == "toy"  # the rest of the registry is unaffected


def test_duplicate_entry_point_name_keeps_the_builtin(install_fake_plugin) -> None:
    install_fake_plugin("other-fp2", "toy", BACKEND_PLUGIN.format(name="other_toy"))
    pm = FP2PluginManager()
    assert pm.get("backend", "toy").distribution == "fp2"
    assert "other_toy" not in {r.spec.name for r in pm.list("backend")}
    broken = [b for b in pm.broken() if b.distribution == "other-fp2"]
    assert len(broken) == 1 and "'toy'" in broken[0].reason and "fp2" in broken[0].reason


def test_a_raising_hook_contributes_nothing_and_is_listed_as_broken(install_fake_plugin) -> None:
    source = """
    from fp2.plugins import BackendSpec, hookimpl

    @hookimpl
    def fp2_register_backends(register):
        register(BackendSpec(name="half_done", factory=dict, description="fake"))
        raise RuntimeError("boom")
    """
    install_fake_plugin("flaky-fp2", "flaky", source)
    pm = FP2PluginManager()
    assert "half_done" not in {r.spec.name for r in pm.list("backend")}
    reason = _broken(pm)["flaky"].reason
    assert "flaky-fp2" in reason and "fp2_register_backends" in reason and "boom" in reason


def test_disable_autoload_keeps_builtins_only(install_fake_plugin, monkeypatch) -> None:
    install_fake_plugin("acme-fp2", "acme", BACKEND_PLUGIN.format(name="acme_vla"))
    monkeypatch.setenv("FP2_DISABLE_PLUGIN_AUTOLOAD", "1")
    names = [r.spec.name for r in FP2PluginManager().list("backend")]
    assert "toy" in names
    assert "acme_vla" not in names and "example_vla" not in names


def test_misspelt_hook_is_rejected_by_check_pending() -> None:
    class Typo:
        @hookimpl
        def fp2_register_backend(self, register):  # missing "s"
            pass

    pm = FP2PluginManager(load_entry_points=False)
    with pytest.raises(Exception, match="fp2_register_backend"):
        pm.register(Typo(), name="typo")


def test_wrong_spec_type_sets_the_plugin_aside_naming_it() -> None:
    class Bad:
        @hookimpl
        def fp2_register_backends(self, register):
            register({"name": "x"})

    pm = FP2PluginManager(load_entry_points=False)
    pm.register(Bad(), name="bad")
    assert pm.list("backend") == []
    assert re.search(r"'bad'.*registered dict.*BackendSpec", _broken(pm)["bad"].reason)


def test_unknown_name_lists_known_ones() -> None:
    class Good:
        @hookimpl
        def fp2_register_backends(self, register):
            register(BackendSpec(name="only_one", factory=dict, description="d"))

    pm = FP2PluginManager(load_entry_points=False)
    pm.register(Good(), name="good")
    with pytest.raises(UnknownNameError, match="only_one"):
        pm.backend("missing")


def test_spec_name_must_be_snake_case() -> None:
    with pytest.raises(ValueError, match="lower_snake_case"):
        BackendSpec(name="My-VLA", factory=dict, description="d")


def test_a_plugin_that_fails_to_import_is_set_aside(install_fake_plugin) -> None:
    install_fake_plugin("broken-fp2", "broken", "raise ImportError('needs torch 9')\n")
    pm = FP2PluginManager()
    b = _broken(pm)["broken"]
    assert b.distribution == "broken-fp2" and "failed to import" in b.reason and "needs torch 9" in b.reason
    assert pm.backend("toy").name == "toy"
    with pytest.raises(UnknownNameError, match="broken plugins, which may provide it: broken"):
        pm.backend("what_broken_had")


def test_cli_lists_broken_plugins_and_runs_commands_without_them(install_fake_plugin, tmp_path) -> None:
    """Through real entry points in a subprocess: a plugin that fails to import, two that claim one
    backend name; ``fp2 plugins`` lists all three as broken, other commands run, the clashing name is a
    one-line error naming both."""
    install_fake_plugin("broken-fp2", "broken", "raise ImportError('needs torch 9')\n")
    install_fake_plugin("acme-fp2", "acme", BACKEND_PLUGIN.format(name="shared_vla"))
    install_fake_plugin("rival-fp2", "rival", BACKEND_PLUGIN.format(name="shared_vla"))
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "FP2_DEBUG": ""}

    def fp2(*args: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-m", "fp2.cli.app", *args]
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)

    listing = fp2("plugins", "--json")
    assert listing.returncode == 0, listing.stderr
    broken = {b["plugin"]: b for b in json.loads(listing.stdout)["broken"]}
    assert {"broken", "acme", "rival"} <= set(broken)
    assert "needs torch 9" in broken["broken"]["reason"] and broken["broken"]["distribution"] == "broken-fp2"
    table = fp2("plugins")
    assert table.returncode == 0 and "BROKEN" in table.stdout and "broken-fp2" in table.stdout
    ok = fp2("inspect", "--backend", "toy", "--tiny", "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)
    clash = fp2("inspect", "--backend", "shared_vla", "--tiny")
    errors = [line for line in clash.stderr.splitlines() if ": error: " in line]
    assert clash.returncode == 1 and "Traceback" not in clash.stderr
    assert len(errors) == 1 and "'acme' (acme-fp2)" in errors[0] and "'rival' (rival-fp2)" in errors[0]


def test_cli_plugins_lists_kinds_and_plugin_names() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "fp2.cli.app", "plugins", "--json"], check=True, capture_output=True, text=True
    )
    listing = json.loads(out.stdout)
    assert set(listing) == {"backend", "task", "robot", "broken"}
    toy = next(r for r in listing["backend"] if r["name"] == "toy")
    assert toy["plugin"] == "toy" and toy["description"]
