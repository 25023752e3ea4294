"""Use lerobot's dataset classes without their noise: a video backend picked quietly, no HF progress bars.

Left to itself, every ``LeRobotDataset`` asks lerobot for a default video backend, whose probe logs
torchcodec's ~100-line loading traceback whenever FFmpeg's shared libraries are missing (lerobot then
falls back to PyAV anyway). Saving an episode runs a Hugging Face ``datasets`` ``map`` whose ``Map:`` bar
would print through FP2's own progress bar.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from functools import lru_cache


@lru_cache(maxsize=1)
def video_backend() -> str:
    """``"torchcodec"`` when it loads in this environment, else ``"pyav"`` — decided without logging."""
    try:
        import torchcodec  # noqa: F401  (a failed load raises; it prints nothing)
    except (ImportError, OSError, RuntimeError):
        return "pyav"
    return "torchcodec"


@contextlib.contextmanager
def no_hf_progress_bars() -> Iterator[None]:
    """Silence Hugging Face ``datasets`` progress bars inside the block, restoring the previous setting."""
    from datasets.utils import logging as hf_logging

    was_enabled = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        yield
    finally:
        if was_enabled:
            hf_logging.enable_progress_bar()
