"""Help that answers: every option of every ``fp2`` command says what it is, and ``fp2 --version`` works."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import typer

from fp2 import __version__
from fp2.cli.app import build_app


def _commands(command: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """Every command under ``command`` with its path (typer may vendor click: duck-typed)."""
    yield path, command
    for name, sub in getattr(command, "commands", {}).items():
        yield from _commands(sub, (*path, name))


def test_every_option_of_every_command_has_help() -> None:
    root = typer.main.get_command(build_app())
    missing = [
        f"fp2 {' '.join(path)} {param.opts[0]}"
        for path, command in _commands(root)
        for param in command.params
        if param.param_type_name == "option" and not (getattr(param, "help", None) or "").strip()
    ]
    assert missing == []
    undocumented = [" ".join(path) for path, command in _commands(root) if path and not command.help]
    assert undocumented == []


def test_version_flag() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "fp2.cli.app", "--version"], capture_output=True, text=True, check=True
    )
    assert res.stdout.strip() == f"fp2 {__version__}"
