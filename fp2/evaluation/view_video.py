"""One rollout as an mp4: its camera frames on the left, the force-vs-band plot with a moving time cursor on
the right (one video frame per kept camera frame, at the rate they were kept)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fp2.evaluation.view_record import RecordError, ViewRecord

CAMERA_PX = 128  # each camera is scaled (nearest, by a whole factor) to about this height
CURSOR_RGB = (230, 57, 70)


def write_view_mp4(record: ViewRecord, out: str | os.PathLike[str]) -> Path:
    """Write ``out``; the frame rate is the record's (``info["fps"]``, else 10)."""
    from fp2_plugins.mujoco.video import write_mp4

    if not record.frames or len(record.frame_steps) == 0:
        raise RecordError(f"{record.title}: the record has no camera frames (record it with --view-trials)")
    cams = np.concatenate([_upscale(v) for v in record.frames.values()], axis=1)  # (N, ΣH, W, 3)
    plot, cursor_x, rows = _force_plot(record, height=cams.shape[1])
    span = max(len(record.log) - 1, 1)  # τ = step / (T − 1), as the plot's x axis
    frames = []
    for image, step in zip(cams, record.frame_steps, strict=True):
        panel = plot.copy()
        x = cursor_x(min(float(step) / span, 1.0))
        panel[rows[0] : rows[1], max(x - 1, 0) : x + 1] = CURSOR_RGB
        frames.append(np.concatenate([image, panel], axis=1))
    return write_mp4(frames, out, fps=int(record.info.get("fps", 10)))


def _upscale(frames: np.ndarray) -> np.ndarray:
    k = max(1, round(CAMERA_PX / max(frames.shape[1], 1)))
    return frames.repeat(k, axis=1).repeat(k, axis=2)


def _force_plot(record: ViewRecord, height: int):
    """The static plot as (height, width, 3) uint8, a map τ → pixel column, and the axes' pixel rows."""
    from fp2.evaluation.plots import draw_force_band, pyplot

    plt = pyplot()
    dpi = 100
    fig, ax = plt.subplots(figsize=(1.5 * height / dpi, height / dpi), dpi=dpi)
    if record.band_n is not None:
        draw_force_band(ax, record.band_n)
    force = np.linalg.norm(np.nan_to_num(record.log.steps["measured_wrench_tcp"][:, :3]), axis=1)
    ax.plot(np.linspace(0, 1, len(force)), force, color="#1d3557", lw=1.2, label="rollout |f|")
    ax.set_xlim(0, 1)
    ax.set_xlabel("normalised time τ", fontsize=7)
    ax.set_ylabel("|f| (N)", fontsize=7)
    ax.set_title(record.title, fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    (x0, y0), (x1, y1) = ax.bbox.get_points()  # display pixels, origin bottom-left
    plt.close(fig)
    h = image.shape[0]
    rows = (int(h - y1), int(h - y0))
    if h != height:  # figsize × dpi may round a pixel off
        image = np.pad(image[:height], ((0, max(height - h, 0)), (0, 0), (0, 0)), constant_values=255)
    return image, lambda tau: round(x0 + tau * (x1 - x0)), rows
