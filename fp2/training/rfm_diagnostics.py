"""Held-out chunk errors of a trained RFM: how far its chunk lands from the demonstrated one.

The figure that decides whether a foundation policy can reach the interaction at all: position error (mm)
and orientation error (deg) between the predicted and the demonstrated TCP target at chunk steps 1, H/2
and H, on episodes the model never trained on. Stages 0 and 1 write it into their summaries.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from fp2.backend import RFMBackend
from fp2.training.data import ChunkDataset, collate


def chunk_errors(
    backend: RFMBackend, data: ChunkDataset, *, max_samples: int = 512, batch_size: int = 64, seed: int = 0
) -> dict[str, Any]:
    """Median and 90th-percentile TCP errors at chunk steps 1, H/2, H over up to ``max_samples`` frames.

    Returns ``{"samples": N, "step_1": {"pos_mm_median", "pos_mm_p90", "rot_deg_median"}, "step_H/2": …,
    "step_H": …}``; padded chunk steps (past an episode's end) are excluded.
    """
    if len(data) == 0:
        return {"samples": 0}
    g = torch.Generator().manual_seed(seed)
    idx = torch.randperm(len(data), generator=g)[:max_samples].tolist()
    h = backend.chunk_length
    steps = {"step_1": 0, "step_H/2": max(h // 2 - 1, 0), "step_H": h - 1}
    pos_err: list[torch.Tensor] = []
    rot_err: list[torch.Tensor] = []
    valid: list[torch.Tensor] = []
    for start in range(0, len(idx), batch_size):
        batch = collate([data[i] for i in idx[start : start + batch_size]])
        out = backend.infer(batch)
        pred, target = out.actions[..., :7].float().cpu(), batch["action"][..., :7].float()
        pos_err.append((pred[..., :3] - target[..., :3]).norm(dim=-1) * 1000.0)
        dot = (pred[..., 3:7] * target[..., 3:7]).sum(-1).abs()
        dot = dot / (pred[..., 3:7].norm(dim=-1) * target[..., 3:7].norm(dim=-1)).clamp_min(1e-12)
        rot_err.append(2.0 * torch.acos(dot.clamp(max=1.0)) * 180.0 / math.pi)
        valid.append(~batch["action_is_pad"].bool())
    pos, rot, ok = torch.cat(pos_err), torch.cat(rot_err), torch.cat(valid)
    report: dict[str, Any] = {"samples": len(idx)}
    for name, k in steps.items():
        p, r = pos[ok[:, k], k], rot[ok[:, k], k]
        if p.numel() == 0:
            continue
        report[name] = {
            "pos_mm_median": round(float(p.median()), 2),
            "pos_mm_p90": round(float(torch.quantile(p, 0.9)), 2),
            "rot_deg_median": round(float(r.median()), 2),
        }
    return report


def format_chunk_errors(report: dict[str, Any]) -> str:
    """One line: ``held-out chunk error (N frames): step 1 1.2 mm / 0.3°, step H/2 …``."""
    parts = [
        f"{name.replace('_', ' ')} {v['pos_mm_median']:.1f} mm (p90 {v['pos_mm_p90']:.1f})"
        f" / {v['rot_deg_median']:.1f}°"
        for name, v in report.items()
        if isinstance(v, dict)
    ]
    return f"held-out chunk error ({report.get('samples', 0)} frames): " + ", ".join(parts)
