"""On-disk cache of a frozen RFM's contextual tokens at the RFM rate (stage 2 input, stage 3 context).

Layout of a cache directory::

    index.json                 {"num_samples", "tokens_shape": [S, D], "shards": [{"file", "count"}], ...}
    shard-00000.safetensors    tokens (n, S, D) fp16, mask (n, S) uint8, pooled (n, D) fp16,
                               [latent (n, L, D_a) fp16], dataset/episode/frame (n,) int64

Shards are memory-mapped at read time (``safetensors.safe_open``): a sample is sliced out of the mapped
file on demand, so the whole cache never has to fit in RAM. The directory is written to a temporary
sibling and renamed into place when complete.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from fp2.backend import RFMBackend
from fp2.checkpoint import CheckpointError, atomic_directory
from fp2.training.data import LoadedDataset, collate

INDEX_FILE = "index.json"


def build_token_cache(
    backend: RFMBackend,
    datasets: Sequence[LoadedDataset],
    out: str | os.PathLike[str],
    *,
    stride: int = 25,
    batch_size: int = 16,
    shard_size: int = 512,
    progress: Callable[[int, int], None] | None = None,
    sources: dict[str, Any] | None = None,
) -> Path:
    """Run ``backend.infer`` on every ``stride``-th frame (25 = 2 Hz at 50 fps) and cache its outputs.

    ``sources`` (fingerprints of the adapted backend and datasets) is recorded in the index, so a later
    run can tell whether the cache was built from the same inputs."""
    from fp2.training.data import ChunkDataset

    frames = ChunkDataset(  # the backend's own chunk rides along (the privileged oracle reads it)
        datasets,
        cameras=backend.camera_names,
        chunk_length=backend.chunk_length,
        action_period_s=backend.action_period_s,
        stride=stride,
    )
    target = Path(out)
    with atomic_directory(target) as tmp:
        shards: list[dict[str, Any]] = []
        buffer: dict[str, list[torch.Tensor]] = {}
        shape: list[int] | None = None
        has_latent = None

        def flush() -> None:
            if not buffer:
                return
            tensors = {k: torch.cat(v).contiguous() for k, v in buffer.items()}
            name = f"shard-{len(shards):05d}.safetensors"
            save_file(tensors, str(tmp / name))
            shards.append({"file": name, "count": int(tensors["frame"].shape[0])})
            buffer.clear()

        for start in range(0, len(frames), batch_size):
            ids = list(range(start, min(start + batch_size, len(frames))))
            batch = collate([frames[i] for i in ids])
            out_ = backend.infer(batch)
            if shape is None:
                shape = list(out_.tokens.shape[1:])
                has_latent = out_.has_action_latent
            elif list(out_.tokens.shape[1:]) != shape:
                raise ValueError(
                    f"token cache: backend returned tokens {tuple(out_.tokens.shape)}, expected (*, {shape})"
                )
            mask = out_.token_mask
            pooled = (out_.tokens.float() * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1)
            item = {
                "tokens": out_.tokens.to(torch.float16),
                "mask": mask.to(torch.uint8),
                "pooled": pooled.to(torch.float16),
                "dataset": torch.tensor([frames.index[i][0] for i in ids]),
                "episode": torch.tensor([frames.index[i][1] for i in ids]),
                "frame": torch.tensor([frames.index[i][2] for i in ids]),
            }
            if has_latent:
                item["latent"] = out_.action_latent.to(torch.float16)
            for k, v in item.items():
                buffer.setdefault(k, []).append(v.detach().cpu())
            if sum(t.shape[0] for t in buffer["frame"]) >= shard_size:
                flush()
            if progress is not None:
                progress(ids[-1] + 1, len(frames))
        flush()
        if shape is None:
            raise ValueError("token cache: the datasets have no frames")
        index = {
            "num_samples": sum(s["count"] for s in shards),
            "tokens_shape": shape,
            "has_latent": bool(has_latent),
            "stride": stride,
            "fps": datasets[0].fps,
            "backend": backend.name,
            "datasets": [str(d.root.resolve()) for d in datasets],
            "shards": shards,
            "sources": sources or {},
        }
        (tmp / INDEX_FILE).write_text(json.dumps(index, indent=2) + "\n")
    return target


class TokenCache:
    """Lazy, memory-mapped reader of a cache written by :func:`build_token_cache`."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.root = Path(directory)
        path = self.root / INDEX_FILE
        if not path.is_file():
            raise CheckpointError(f"token cache {self.root}: missing {INDEX_FILE} (run stage 2 first)")
        self.index = json.loads(path.read_text())
        self._handles = [safe_open(str(self.root / s["file"]), framework="pt") for s in self.index["shards"]]
        counts = [s["count"] for s in self.index["shards"]]
        self._starts = np.cumsum([0, *counts])
        # Small per-sample keys are read once; token tensors stay mapped on disk.
        self.dataset = torch.cat([h.get_tensor("dataset") for h in self._handles])
        self.episode = torch.cat([h.get_tensor("episode") for h in self._handles])
        self.frame = torch.cat([h.get_tensor("frame") for h in self._handles])

    def __len__(self) -> int:
        return int(self.index["num_samples"])

    @property
    def tokens_shape(self) -> tuple[int, int]:
        s, d = self.index["tokens_shape"]
        return int(s), int(d)

    @property
    def has_latent(self) -> bool:
        return bool(self.index["has_latent"])

    def _locate(self, i: int) -> tuple[Any, int]:
        if not 0 <= i < len(self):
            raise IndexError(f"token cache index {i} out of range [0, {len(self)})")
        shard = int(np.searchsorted(self._starts, i, side="right") - 1)
        return self._handles[shard], i - int(self._starts[shard])

    def get(self, i: int, key: str) -> torch.Tensor:
        """One sample's ``key`` (tokens (S, D) fp16, mask (S,) bool, pooled (D,), latent (L, D_a))."""
        handle, j = self._locate(i)
        value = handle.get_slice(key)[j : j + 1][0]
        return value.bool() if key == "mask" else value

    def samples_of(self, dataset: int, episode: int) -> list[int]:
        """Cache indices of one episode, in frame order."""
        hits = torch.nonzero((self.dataset == dataset) & (self.episode == episode)).flatten().tolist()
        return sorted(hits, key=lambda i: int(self.frame[i]))


class CachedTokens(torch.utils.data.Dataset):
    """``{"tokens" (S, D) float32, "mask" (S,) bool}`` for a subset of cache indices (stage 2 training)."""

    def __init__(self, cache: TokenCache, indices: Sequence[int]) -> None:
        self.cache = cache
        self.indices = list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        j = self.indices[i]
        return {"tokens": self.cache.get(j, "tokens").float(), "mask": self.cache.get(j, "mask")}
