"""Warnings that matter go into a command's summary, not loose stderr lines.

Inside :func:`collect_warnings`, WARNING-level records of FP2's own loggers (``fp2``, ``fp2_plugins``,
``fp2_adapters``: a camera falling back to slow OSMesa rendering, a real-time loop without SCHED_FIFO, a
broken plugin, a backend warning) and Python ``warnings.warn`` calls are kept, each distinct message
once and in order of first appearance, instead of being printed; commands put the list into their JSON
summary under ``"warnings"`` (``fp2 eval``, ``fp2 pipeline``). Worker processes collect their own and
send them back with their results.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

LOGGERS = ("fp2", "fp2_plugins", "fp2_adapters", "py.warnings")
MAX_WARNINGS = 50


class WarningList(logging.Handler):
    """Distinct ``"<logger>: <message>"`` lines of the WARNING (or worse) records it receives."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        line = f"{record.name}: {record.getMessage()}".strip()
        if line not in self.messages and len(self.messages) < MAX_WARNINGS:
            self.messages.append(line)


@contextlib.contextmanager
def collect_warnings(skip: tuple[str, ...] = ()) -> Iterator[list[str]]:
    """Yield the list that receives the block's warnings (see the module docstring); loggers named in
    ``skip`` (e.g. ``fp2.control.safety``, whose messages go to the trial records) are left alone."""
    handler = WarningList()
    handler.addFilter(lambda r: not any(r.name == s or r.name.startswith(s + ".") for s in skip))
    loggers = [logging.getLogger(n) for n in LOGGERS]
    saved = [(lg.propagate, lg.level) for lg in loggers]
    logging.captureWarnings(True)
    for lg in loggers:
        lg.addHandler(handler)
        lg.propagate = False
        if lg.getEffectiveLevel() > logging.WARNING:
            lg.setLevel(logging.WARNING)
    try:
        yield handler.messages
    finally:
        logging.captureWarnings(False)
        for lg, (propagate, level) in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            lg.propagate = propagate
            lg.setLevel(level)


def merge(*lists: list[str]) -> list[str]:
    """The distinct lines of ``lists``, in order of first appearance."""
    return list(dict.fromkeys(line for lines in lists for line in lines))[:MAX_WARNINGS]


__all__ = ["collect_warnings", "merge"]
