"""Warnings that matter are collected for a command's summary instead of printed (fp2.collected_warnings)."""

from __future__ import annotations

import logging
import warnings

import pytest

from fp2.collected_warnings import collect_warnings, merge


def test_fp2_warnings_and_python_warnings_are_collected_once_and_not_printed(
    capfd: pytest.CaptureFixture[str],
) -> None:
    with collect_warnings(skip=("fp2.control.safety",)) as got:
        for _ in range(3):
            logging.getLogger("fp2_plugins.mujoco.cameras").warning("EGL rendering failed (%s)", "no display")
        logging.getLogger("fp2.control.safety").warning("safety: kept for the trial records")
        logging.getLogger("fp2.runtime").info("not a warning")
        warnings.warn("a deprecated path", UserWarning, stacklevel=1)
    assert got[0] == "fp2_plugins.mujoco.cameras: EGL rendering failed (no display)"
    assert len(got) == 2 and "a deprecated path" in got[1]
    assert not any("safety" in line or "not a warning" in line for line in got)
    err = capfd.readouterr().err
    assert "EGL rendering failed" not in err and "a deprecated path" not in err
    # outside the block the loggers behave as before
    assert logging.getLogger("fp2").propagate and not logging.getLogger("fp2").handlers


def test_merge_keeps_first_appearance_order() -> None:
    assert merge(["a", "b"], ["b", "c"], ["a"]) == ["a", "b", "c"]
