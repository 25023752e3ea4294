"""One rollout record logged to rerun (the ``viz`` extra: ``pip install 'fp2[viz]'``), sim time as the
timeline ``sim_time``.

Entities (per 50 Hz step unless noted; wrenches robot-on-environment, TCP frame for the measurement and
Σ frame for the command; positions base frame, m):

- ``camera/<name>``: the kept camera frames (10 fps in an eval record);
- ``wrench/force``, ``wrench/torque``: measured force (N) and torque (N m), 3 series each;
- ``command/selection`` (S after safety, 6 × 0/1), ``command/wrench`` (Ŵ after safety, N / N m);
  ``policy/selection`` (π_F's S probabilities) and ``policy/wrench`` (π_F's Ŵ), NaN where π_F gave nothing;
- ``tcp/position/measured``, ``tcp/position/reference``: x, y, z scalars;
- ``world/measured_tcp``, ``world/reference_tcp``: the same as 3-D points; ``world/path/measured``,
  ``world/path/reference``: the whole paths as line strips (static);
- ``world/tcp``: the measured TCP pose; ``world/tcp/sigma``: Σ (after safety) relative to it, drawn as axes;
- ``events``: safety and runtime events as text.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from fp2.errors import FP2Error
from fp2.evaluation.view_record import ViewRecord

TIMELINE = "sim_time"
AXIS_LENGTH_M = 0.05  # Σ's axes at the TCP
_XYZ = ["x", "y", "z"]
_SIX = ["x", "y", "z", "rx", "ry", "rz"]


class RerunMissing(FP2Error, ImportError):
    """rerun-sdk is not installed."""


class ViewerUnavailable(FP2Error, RuntimeError):
    """The rerun viewer cannot be opened here (no display, no executable)."""


def require_rerun() -> Any:
    """The ``rerun`` module, or :class:`RerunMissing` saying how to install it."""
    try:
        import rerun
    except ImportError as e:
        raise RerunMissing(
            "rerun-sdk is not installed; install the viewer with `pip install 'fp2[viz]'`"
        ) from e
    return rerun


def log_to_rerun(record: ViewRecord, out: str | os.PathLike[str]) -> Path:
    """Log ``record`` to the ``.rrd`` file ``out``; returns its path."""
    rr = require_rerun()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("fp2", recording_id=record.title)
    rec.set_sinks(rr.FileSink(str(path)))
    _log(rr, rec, record)
    rec.flush()
    rec.disconnect()  # finalises the file: readable as soon as this returns
    return path


def open_viewer(rrd: str | os.PathLike[str]) -> None:
    """Open ``rrd`` in the rerun viewer (a detached process; rerun-sdk ships the executable)."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise ViewerUnavailable(
            f"--spawn: no display here (DISPLAY and WAYLAND_DISPLAY are unset); {rrd} is written, "
            f"open it with `rerun {rrd}` where there is one"
        )
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("rerun", path=search)
    if exe is None:
        raise ViewerUnavailable(f"--spawn: no rerun viewer executable next to {sys.executable} or on PATH")
    subprocess.Popen([exe, str(rrd)], start_new_session=True)


def _log(rr: Any, rec: Any, record: ViewRecord) -> None:
    s = record.log.steps
    t = np.asarray(s["time_s"], dtype=np.float64)
    index = [rr.TimeColumn(TIMELINE, duration=t)]

    def scalars(path: str, values: np.ndarray, names: list[str]) -> None:
        rec.log(path, rr.SeriesLines(names=names), static=True)
        rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

    wrench = s["measured_wrench_tcp"]
    scalars("wrench/force", wrench[:, :3], [f"f{a}" for a in _XYZ])
    scalars("wrench/torque", wrench[:, 3:], [f"m{a}" for a in _XYZ])
    scalars("command/selection", s["safe_selection"], [f"S_{a}" for a in _SIX])
    scalars("command/wrench", s["safe_wrench"], [f"W_{a}" for a in _SIX])
    scalars("policy/selection", s["policy_selection"], [f"p(S_{a})" for a in _SIX])
    scalars("policy/wrench", s["policy_wrench"], [f"W_{a}" for a in _SIX])
    measured, reference = s["measured_pose"][:, :3], s["reference_pose"][:, :3]
    scalars("tcp/position/measured", measured, _XYZ)
    scalars("tcp/position/reference", reference, _XYZ)

    for name, pos, color in (("measured", measured, (29, 53, 87)), ("reference", reference, (230, 57, 70))):
        rec.send_columns(f"world/{name}_tcp", indexes=index, columns=rr.Points3D.columns(positions=pos))
        rec.log(f"world/{name}_tcp", rr.Points3D.from_fields(colors=[color], radii=[0.004]), static=True)
        finite = pos[np.isfinite(pos).all(axis=1)]
        rec.log(f"world/path/{name}", rr.LineStrips3D([finite], colors=[color]), static=True)

    wxyz = s["measured_pose"][:, 3:7]
    rec.send_columns(
        "world/tcp",
        indexes=index,
        columns=rr.Transform3D.columns(translation=measured, quaternion=wxyz[:, [1, 2, 3, 0]]),
    )
    sigma = np.asarray(s["safe_sigma"], dtype=np.float64).copy()
    sigma[~np.isfinite(sigma).all(axis=(1, 2))] = np.eye(3)  # no Σ: draw the TCP frame itself
    rec.send_columns("world/tcp/sigma", indexes=index, columns=rr.Transform3D.columns(mat3x3=sigma))
    rec.log("world/tcp/sigma", rr.TransformAxes3D(AXIS_LENGTH_M), static=True)

    for cam, frames in record.frames.items():
        for step, image in zip(record.frame_steps, frames, strict=True):
            rec.set_time(TIMELINE, duration=float(t[min(int(step), len(t) - 1)]))
            rec.log(f"camera/{cam}", rr.Image(image))
    for e in record.log.events:
        rec.set_time(TIMELINE, duration=float(e["time_s"]))
        rec.log("events", rr.TextLog(f"{e['source']} {e['kind']}: {e['detail']}", level="WARN"))
