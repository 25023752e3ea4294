"""Render an expert episode of a task to mp4 (``fp2 video``), side by side global | wrist camera."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_mp4(frames: Sequence[np.ndarray], out: str | os.PathLike[str], fps: int = 50) -> Path:
    """H.264 mp4 from uint8 (H, W, 3) frames via PyAV (installed with lerobot)."""
    import av

    if not frames:
        raise ValueError("write_mp4: no frames")
    from fp2.atomic_io import remove_stale_temporaries

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, path.name)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")  # an interrupted render never leaves half a file
    h, w = frames[0].shape[:2]
    with av.open(str(tmp), mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = w - w % 2, h - h % 2
        stream.pix_fmt = "yuv420p"
        for frame in frames:
            img = np.ascontiguousarray(frame[: stream.height, : stream.width])
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    os.replace(tmp, path)
    return path


def render_expert_video(
    task: str,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    variant: str | None = None,
    overrides: Sequence[str] = (),
    image_size: int = 256,
) -> dict[str, object]:
    from fp2_plugins.mujoco.rollouts import run_expert
    from fp2_plugins.mujoco.tasks import make_task_env

    env = make_task_env(task, overrides, variant, render_images=True, image_size=image_size)
    frames: list[np.ndarray] = []
    try:
        episode = run_expert(
            env,
            seed,
            on_step=lambda rec: frames.append(
                np.concatenate(
                    [rec.observation["pixels"]["global"], rec.observation["pixels"]["wrist"]], axis=1
                )
            ),
        )
    finally:
        env.close()
    write_mp4(frames, out)
    return {"task": task, "seed": seed, "success": episode.success, "frames": len(frames), "out": str(out)}
