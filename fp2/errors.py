"""The common base of FP2's own errors: bad input or state that the user can fix.

The CLI prints such an error as ``fp2 <command>: error: <message>`` and exits 1 (no traceback unless
``--verbose`` or ``FP2_DEBUG=1``); any other exception is a bug and keeps its traceback. Each subclass
also derives from the builtin it refines (``ValueError``, ``RuntimeError``, ...) so callers that catch
the builtin keep working.
"""

from __future__ import annotations


class FP2Error(Exception):
    """An error the user can act on; its message names the input and what was expected."""
