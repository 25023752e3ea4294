"""``ViewRecord``: one rollout kept whole for looking at it — the per-step episode log, camera frames at
a low rate, and the demos' force band — as one ``.npz`` (what ``fp2 view`` and the eval's mp4 read).

``fp2 eval --view-trials 0,3`` writes one per selected trial to ``OUT/view/<method>_trial<i>.npz``.
The file is an :meth:`fp2.runtime.EpisodeLog.save` ``.npz`` (so ``EpisodeLog.load`` reads it) with these
arrays beside the log: ``view.info`` (JSON: task, method, trial, seed, success, …), ``view.frame_steps``
(N,) int64 50 Hz step index of each frame, ``view.frames.<camera>`` (N, H, W, 3) uint8 and, when the demos
gave one, ``view.band_n`` (G, 2): the demos' force-norm mean and std (N) on a normalised-time grid
τ ∈ [0, 1]. A plain ``EpisodeLog`` file (``fp2.roll_out(...).save("x.npz")`` or ``.json``) is a record too,
without frames or band.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fp2.errors import FP2Error

if TYPE_CHECKING:
    from fp2.runtime import EpisodeLog

_INFO, _STEPS, _FRAMES, _BAND = "view.info", "view.frame_steps", "view.frames.", "view.band_n"
RECORD_EXPECTED = "an episode record (.npz from `fp2 eval --view-trials`, or an EpisodeLog .npz/.json)"


class RecordError(FP2Error, ValueError):
    """A file that is not a readable episode record."""


@dataclass(frozen=True)
class ViewRecord:
    log: EpisodeLog
    info: dict[str, Any] = field(default_factory=dict)  # task, method, trial, seed, success, score, …
    frame_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (N,) step index
    frames: dict[str, np.ndarray] = field(default_factory=dict)  # camera → (N, H, W, 3) uint8
    band_n: np.ndarray | None = None  # (G, 2) demos' |f| mean, std (N) on τ = linspace(0, 1, G)

    @property
    def title(self) -> str:
        """``"insert_peg fp2[fp2] trial 3 (ok)"`` from what ``info`` has."""
        i = self.info
        parts = [str(i[k]) for k in ("task", "method") if i.get(k)]
        parts += [f"trial {i['trial']}"] if "trial" in i else []
        parts += [f"({'ok' if i['success'] else 'fail'})"] if "success" in i else []
        return " ".join(parts) or "episode"

    def save(self, path: str | os.PathLike[str]) -> Path:
        p = Path(path)
        if p.suffix != ".npz":
            raise RecordError(f"{p}: a view record is written as .npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        extra = {_INFO: np.array(json.dumps(self.info)), _STEPS: np.asarray(self.frame_steps, np.int64)}
        extra |= {_FRAMES + cam: np.asarray(v, np.uint8) for cam, v in self.frames.items()}
        if self.band_n is not None:
            extra[_BAND] = np.asarray(self.band_n, np.float64)
        return self.log.save(p, extra=extra)


def load_view_record(path: str | os.PathLike[str]) -> ViewRecord:
    """Read a record (see the module docstring); raises :class:`RecordError` naming the file otherwise."""
    from fp2.runtime import EpisodeLog

    p = Path(path)
    if not p.is_file():
        raise RecordError(f"{p}: no such file; expected {RECORD_EXPECTED}")
    if p.suffix not in (".npz", ".json"):
        raise RecordError(f"{p}: expected {RECORD_EXPECTED}, got a {p.suffix or 'suffix-less'} file")
    try:
        log = EpisodeLog.load(p)
        if p.suffix == ".json":
            return ViewRecord(log)
        with np.load(p, allow_pickle=False) as z:
            info = json.loads(str(z[_INFO])) if _INFO in z.files else {}
            steps = z[_STEPS] if _STEPS in z.files else np.zeros(0, np.int64)
            frames = {k[len(_FRAMES) :]: z[k] for k in z.files if k.startswith(_FRAMES)}
            band = z[_BAND] if _BAND in z.files else None
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as e:
        # json.JSONDecodeError is a ValueError; a missing step field a KeyError
        raise RecordError(f"{p}: not {RECORD_EXPECTED} ({type(e).__name__}: {e})") from e
    return ViewRecord(log, info, steps, frames, band)
