"""Use lerobot's dataset classes without their noise: a video backend picked quietly, no HF progress bars.

Left to itself, every ``LeRobotDataset`` asks lerobot for a default video backend, whose probe logs
torchcodec's ~100-line loading traceback whenever FFmpeg's shared libraries are missing (lerobot then
falls back to PyAV anyway). Saving an episode runs a Hugging Face ``datasets`` ``map`` whose ``Map:`` bar
would print through FP2's own progress bar.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Iterator
from functools import lru_cache
from typing import Any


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


@contextlib.contextmanager
def quiet_loaders() -> Iterator[None]:
    """Mute loose log lines of the loaders while a dataset opens: their errors come back as one
    DatasetError, and FP2 datasets store PNG frames, so lerobot's video-decoder probe is noise."""
    loggers = [logging.getLogger(n) for n in ("datasets", "lerobot.utils.import_utils")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


@contextlib.contextmanager
def no_tqdm(module: Any) -> Iterator[None]:
    """Inside the block, ``module.tqdm`` (a module that did ``from tqdm import tqdm``, e.g. lerobot's
    ``dataset_tools``) draws no bar: tqdm's own switch (``TQDM_DISABLE``) is read only when tqdm is
    imported."""
    original = module.tqdm
    module.tqdm = functools.partial(original, disable=True)
    try:
        yield
    finally:
        module.tqdm = original
