"""`fp2 --help` and `fp2 plugins` stay fast: reading the plugins imports no heavy library."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("torch", "mujoco", "lerobot", "numba", "rerun")

PROBE = f"""
import json, sys
HEAVY = {HEAVY!r}
from fp2.cli.app import build_app
from fp2.cli.plugins_cmd import plugins_listing
build_app()
listing = plugins_listing()
print(json.dumps({{"loaded": [m for m in HEAVY if m in sys.modules], "listing": listing}}))
"""


def test_building_the_cli_and_listing_plugins_imports_no_heavy_library() -> None:
    res = subprocess.run([sys.executable, "-c", PROBE], check=True, capture_output=True, text=True)
    out = json.loads(res.stdout)
    assert out["loaded"] == [], f"imported at start-up: {out['loaded']}"
    # The listing is complete all the same: every builtin kind, the example adapter and task, the four tasks.
    names = {kind: {row["name"] for row in rows} for kind, rows in out["listing"].items()}
    assert {"toy", "pi0", "pi05", "groot", "lawam", "lingbot_va", "fastwam", "example_vla"} <= names[
        "backend"
    ]
    assert names["task"] >= {"flip_box", "insert_ev_charger", "insert_peg", "wipe_curve", "press_table"}
    assert names["robot"] >= {"sim_panda"}


def test_plugin_factories_still_build() -> None:
    """The lazy factories import their backend / robot on first use."""
    from fp2.plugins import FP2PluginManager

    pm = FP2PluginManager()
    backend = pm.backend("toy").factory(tiny=True)
    assert backend.infer(backend.make_fake_batch(1)).actions.shape[0] == 1
    arm = pm.robot("sim_panda").factory(tool="peg")
    arm.close()


def test_lazy_factory_imports_its_target_when_called() -> None:
    from fp2.lazy import lazy_factory

    join = lazy_factory("os.path:join")
    assert join("a", "b") == "a/b"
    with pytest.raises(ValueError, match=r"expected 'module:attribute\.path'"):
        lazy_factory("os.path.join")


def test_the_python_api_is_at_top_level_and_lazy() -> None:
    """``import fp2`` names what a user needs (load a run, build the stack, roll out) without importing it."""
    probe = (
        "import json, sys, fp2; names = sorted(fp2.__all__); "
        f"print(json.dumps({{'names': names, 'loaded': [m for m in {HEAVY!r} if m in sys.modules]}}))"
    )
    res = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True, text=True)
    out = json.loads(res.stdout)
    assert out["loaded"] == []
    assert {"load_run", "load_policy_stack", "roll_out", "demo_forces", "plot_force_traces"} <= set(
        out["names"]
    )
    import fp2

    assert all(getattr(fp2, name) is not None for name in fp2.__all__)
