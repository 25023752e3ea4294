"""Stage 3: train π_F on labels recovered from the demos, with the RFM and ψ frozen.

Samples are built at 50 Hz as they would be at run time: the context is ψ's ``z`` of the *latest* RFM
call (the cache holds one call every ``rfm_stride`` frames; a call's output becomes usable
``latency_frames`` after its observation), the wrench and proprio histories are the last H measured
frames (the first frame repeated before the episode start), and the targets are the recovered
(Σ, S, Ŵ) of that frame (lead-the-switch shifted). Labels written by ``fp2 labels --dataset`` beside
the dataset are used when present; otherwise they are recovered here with the task's label config.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fp2.compressor import load_compressor
from fp2.config import ConfigError, require_range
from fp2.datasets import DatasetError, require_wrench
from fp2.fingerprint import datasets_fingerprints, tree_fingerprint
from fp2.force_policy import (
    ForcePolicy,
    ForcePolicyInputs,
    ForcePolicyTargets,
    compute_normalization_stats,
    force_policy_loss,
    make_force_policy_config,
    save_force_policy,
)
from fp2.force_policy.config import FORCE_POLICY_VARIANTS
from fp2.labels.dataset import LABEL_SOURCES
from fp2.training.data import LoadedDataset, load_dataset, split_episodes
from fp2.training.loop import TrainConfig, clear_resume, train
from fp2.training.token_cache import TokenCache
from fp2.training.train_config import FORCE_POLICY_TRAIN

STAGE3_FILE = "fp2_stage3.json"  # π_F's provenance: variant, its ψ and fingerprints (read by fp2 eval)


@dataclass(frozen=True)
class ForcePolicyStageConfig:
    variant: str = "fp2"
    history_steps: int = 25  # 0.5 s at 50 Hz
    latency_frames: int = 5  # 0.1 s: RFM + ψ output usable this many frames after its observation
    held_out_fraction: float = 0.2
    label_task: str | None = None  # label config preset; None = infer from the dataset's instruction
    # "recovered": from the measured wrench (stored labels when the dataset has them); "expert": a sim
    # dataset's own expert.* commands (fp2.labels.expert: a diagnostic, real demos have none)
    label_source: str = "recovered"
    regen_horizon: int = 16
    train: TrainConfig = FORCE_POLICY_TRAIN

    def __post_init__(self) -> None:
        require_range(self, held_out_fraction=(0.0, 1.0), history_steps=(1, None), latency_frames=(0, None))
        if self.label_source not in LABEL_SOURCES:
            raise ConfigError(f"label_source={self.label_source!r}: expected one of {LABEL_SOURCES}")
        if self.variant not in FORCE_POLICY_VARIANTS:
            raise ConfigError(
                f"--variant {self.variant}: unknown force-policy variant; "
                f"valid: {sorted(FORCE_POLICY_VARIANTS)}"
            )


@dataclass(frozen=True)
class _EpisodeData:
    wrench: np.ndarray  # (T, 6)
    proprio: np.ndarray  # (T, 8)
    actions: np.ndarray  # (T, 8)
    frame: np.ndarray  # (T, 3, 3) target Σ
    mask: np.ndarray  # (T, 6)
    target_wrench: np.ndarray  # (T, 6)
    rfm_steps: np.ndarray  # (K,) cache indices of this episode's RFM calls, frame order
    rfm_frames: np.ndarray  # (K,) their frames
    image_offset: int


def _label_config(task: str | None, instruction: str) -> Any:
    from fp2.labels import LabelConfig, label_config_for
    from fp2.plugins import get_plugin_manager

    if task is not None:
        return label_config_for(task)
    for registered in get_plugin_manager().list("task"):  # a dataset from elsewhere: match its instruction
        if instruction == registered.spec.instruction:
            return label_config_for(registered.spec.name, default=LabelConfig())
    return LabelConfig()


def _episode_labels(root: Path, episodes: list, task: str | None, source: str = "recovered") -> list[Any]:
    """``source="expert"``: the sim expert's commands (:mod:`fp2.labels.expert`). Otherwise stored labels
    when the dataset has them (the ``fp2_labels/`` side-car, else ``label.*`` features written by
    ``fp2 labels --out``), else recovered here."""
    from fp2.datasets import dataset_task
    from fp2.labels import labels_dir, load_labels
    from fp2.labels.evaluate import recover_episode
    from fp2.labels.features import read_label_features

    if source == "expert":  # the episodes already hold every float feature, expert.* among them
        from fp2.labels.expert import expert_labels

        task = task or dataset_task(root)
        return [expert_labels(ep, _label_config(task, ep.task)) for ep in episodes]
    stored = load_labels(root) if labels_dir(root).exists() else read_label_features(root)
    if stored is not None:
        return [stored[ep.episode_index] for ep in episodes]
    task = task or dataset_task(root)
    return [recover_episode(ep, _label_config(task, ep.task), lead=True) for ep in episodes]


class ForcePolicySamples(torch.utils.data.Dataset):
    """One sample per (episode, frame): inputs of the chosen variant + targets."""

    def __init__(
        self,
        episodes: list[_EpisodeData],
        episode_ids: Sequence[int],
        *,
        z: torch.Tensor,
        cache: TokenCache,
        config: ForcePolicyStageConfig,
        policy_config: Any,
        wrist: torch.Tensor | None,
    ) -> None:
        self.episodes = episodes
        self.index = [(e, t) for e in sorted(set(episode_ids)) for t in range(len(episodes[e].wrench))]
        self.z, self.cache, self.config, self.pc, self.wrist = z, cache, config, policy_config, wrist

    def __len__(self) -> int:
        return len(self.index)

    def rfm_call(self, ep: _EpisodeData, t: int) -> int:
        usable = np.flatnonzero(ep.rfm_frames + self.config.latency_frames <= t)
        return int(ep.rfm_steps[usable[-1] if usable.size else 0])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = self.index[i]
        ep = self.episodes[e]
        h = self.config.history_steps
        window = np.clip(np.arange(t - h + 1, t + 1), 0, None)
        k = self.rfm_call(ep, t)
        item = {
            "wrench_hist": torch.from_numpy(ep.wrench[window]),
            "proprio_hist": torch.from_numpy(ep.proprio[window]),
            "frame": torch.from_numpy(ep.frame[t]).float(),
            "mask": torch.from_numpy(ep.mask[t]).float(),
            "wrench": torch.from_numpy(ep.target_wrench[t]).float(),
        }
        if self.pc.context == "z":
            item["z"] = self.z[k]
        elif self.pc.context == "avgpool":
            item["context_tokens"] = self.cache.get(k, "pooled").float()[None]
        elif self.pc.context == "action_latent":
            item["action_latent"] = self.cache.get(k, "latent").float()
        if self.pc.use_wrist_image and self.wrist is not None:
            item["wrist_image"] = self.wrist[ep.image_offset + t].float() / 255.0
        if self.pc.regen_horizon:
            future = np.clip(np.arange(t + 1, t + 1 + self.pc.regen_horizon), None, len(ep.actions) - 1)
            item["regen_actions"] = torch.from_numpy(ep.actions[future])
        return item


def _inputs(batch: dict[str, torch.Tensor], config: Any) -> ForcePolicyInputs:
    tokens = batch.get("context_tokens")
    image = batch.get("wrist_image")
    if image is not None and tuple(image.shape[-2:]) != tuple(config.image_size):
        image = torch.nn.functional.interpolate(
            image, size=tuple(config.image_size), mode="bilinear", align_corners=False
        )
    return ForcePolicyInputs(
        wrench_hist=batch["wrench_hist"],
        proprio_hist=batch["proprio_hist"],
        z=batch.get("z"),
        context_tokens=tokens,
        context_mask=None if tokens is None else torch.ones(tokens.shape[:2], dtype=torch.bool),
        action_latent=batch.get("action_latent"),
        wrist_image=image,
    )


def _targets(batch: dict[str, torch.Tensor]) -> ForcePolicyTargets:
    return ForcePolicyTargets(
        frame=batch["frame"],
        mask=batch["mask"],
        wrench=batch["wrench"],
        regen_actions=batch.get("regen_actions"),
    )


def train_force_policy_stage(
    compressor_dir: str | os.PathLike[str],
    datasets: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    config: ForcePolicyStageConfig = ForcePolicyStageConfig(),
    show_progress: bool = True,
) -> dict[str, Any]:
    stage2 = Path(compressor_dir)
    cache = TokenCache(stage2 / "token_cache")
    cached = [Path(p) for p in cache.index["datasets"]]
    given = [Path(p).resolve() for p in datasets]
    if given != cached:
        raise DatasetError(
            f"--dataset {[str(p) for p in given]} differs from the datasets stage 2 cached "
            f"{[str(p) for p in cached]} in {cache.root}"
        )
    fingerprints = datasets_fingerprints(given)
    then = cache.index.get("sources", {}).get("datasets")
    for root, now_fp, then_fp in zip(given, fingerprints, then or [None] * len(given), strict=True):
        if now_fp != then_fp:
            raise DatasetError(
                f"--dataset {root}: its content (fingerprint {now_fp}) is not what stage 2 cached from "
                f"this path (fingerprint {then_fp}, {cache.root}); re-run `fp2 train compressor` on it"
            )
    compressor_fp = tree_fingerprint(stage2 / "compressor")
    compressor = load_compressor(stage2 / "compressor").eval()
    with torch.no_grad():
        z = torch.cat(
            [
                compressor(
                    torch.stack([cache.get(j, "tokens").float() for j in range(s, min(s + 64, len(cache)))]),
                    torch.stack([cache.get(j, "mask") for j in range(s, min(s + 64, len(cache)))]),
                )
                for s in range(0, len(cache), 64)
            ]
        )
    _, d_tokens = cache.tokens_shape
    dims: dict[str, Any] = {
        "z_dim": int(z.shape[1]),
        "context_dim": d_tokens,
        "history_steps": config.history_steps,
    }
    if config.variant.split("+")[0] == "latent_wp":
        if not cache.has_latent:
            raise ValueError(
                f"variant {config.variant!r} needs the RFM's action latent; this backend exposes none"
            )
        dims["context_dim"] = int(cache.get(0, "latent").shape[-1])
    if config.variant.endswith("+regen"):
        dims["regen_horizon"] = config.regen_horizon
    policy_config = make_force_policy_config(config.variant, **dims)
    loaded: list[LoadedDataset] = []
    episodes: list[_EpisodeData] = []
    wrist_frames: list[torch.Tensor] = []
    offset = 0
    for d, root in enumerate(given):
        ld = load_dataset(
            root,
            ("wrist",) if policy_config.use_wrist_image else (),
            with_images=policy_config.use_wrist_image,
        )
        require_wrench(ld.episodes)
        loaded.append(ld)
        labels = _episode_labels(root, ld.episodes, config.label_task, config.label_source)
        for e, (ep, lab) in enumerate(zip(ld.episodes, labels, strict=True)):
            steps = cache.samples_of(d, e)
            if not steps:
                raise ValueError(
                    f"dataset {root} episode {ep.episode_index}: no cached RFM steps (re-run stage 2)"
                )
            episodes.append(
                _EpisodeData(
                    wrench=ep["observation.wrench"].astype(np.float32),
                    proprio=ep["observation.state"].astype(np.float32),
                    actions=ep["action"].astype(np.float32),
                    frame=lab.frame.astype(np.float32),
                    mask=lab.mask.astype(np.float32),
                    target_wrench=lab.wrench.astype(np.float32),
                    rfm_steps=np.asarray(steps),
                    rfm_frames=cache.frame[steps].numpy(),
                    image_offset=offset,
                )
            )
        if policy_config.use_wrist_image:
            wrist_frames.append(ld.images["wrist"])
            offset += len(ld.images["wrist"])
    wrist = torch.cat(wrist_frames) if wrist_frames else None
    # Split by episode (global episode numbering over all datasets).
    train_pairs, held_pairs = split_episodes([len(episodes)], config.held_out_fraction, config.train.seed)
    train_eps = [e for _, e in train_pairs]
    held_eps = [e for _, e in held_pairs] or train_eps
    common = {"z": z, "cache": cache, "config": config, "policy_config": policy_config, "wrist": wrist}
    train_set = ForcePolicySamples(episodes, train_eps, **common)
    held_set = ForcePolicySamples(episodes, held_eps, **common)
    torch.manual_seed(config.train.seed)
    policy = ForcePolicy(policy_config)
    norm_idx = torch.randperm(len(train_set), generator=torch.Generator().manual_seed(0))[:4096].tolist()
    norm_items = [train_set[i] for i in norm_idx]
    policy.set_normalization(
        compute_normalization_stats(
            torch.stack([x["wrench_hist"] for x in norm_items]),
            torch.stack([x["proprio_hist"] for x in norm_items]),
        )
    )

    def loss_fn(m: torch.nn.Module, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        loss, metrics = force_policy_loss(m(_inputs(batch, policy_config)), _targets(batch), policy_config)
        return loss, {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0}

    result = train(
        policy,
        loss_fn,
        train_set,
        config.train,
        out_dir=out,
        description=f"stage 3: π_F ({config.variant})",
        show_progress=show_progress,
        resume_key={
            "stage": "force_policy",
            "variant": config.variant,
            "history_steps": config.history_steps,
            "latency_frames": config.latency_frames,
            "compressor": compressor_fp,
            "datasets": fingerprints,
        },
    )
    held = evaluate_force_policy(policy, held_set, policy_config)
    report = {
        "stage": "force_policy",
        "variant": config.variant,
        "compressor": str(stage2.resolve()),
        "datasets": [str(p) for p in given],
        "train_samples": len(train_set),
        "held_out_samples": len(held_set),
        "held_out": held,
        "final_train_loss": result.final_loss,
        "steps": result.steps,
    }
    meta = {
        "variant": config.variant,
        "compressor": str((stage2 / "compressor").resolve()),
        "compressor_fingerprint": compressor_fp,
        "dataset_fingerprints": fingerprints,
        "history_steps": config.history_steps,
        "latency_frames": config.latency_frames,
        "rfm_stride": int(cache.index["stride"]),
    }
    save_force_policy(out, policy)
    (Path(out) / STAGE3_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    (Path(out) / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    clear_resume(out)
    return report


def evaluate_force_policy(policy: ForcePolicy, data: ForcePolicySamples, config: Any) -> dict[str, Any]:
    """Held-out loss, S accuracy (vs the majority-pattern rate), Σ angle, Ŵ error, and whether π_F uses force:
    on contact steps, zeroing the wrench history must change its S/Ŵ predictions."""
    from fp2.training.data import collate

    policy.eval()
    sums: dict[str, float] = {}
    n = 0
    patterns: dict[tuple, int] = {}
    flips, dprob, dwrench, contact_n = 0.0, 0.0, 0.0, 0
    with torch.no_grad():
        for start in range(0, len(data), 256):
            batch = collate([data[i] for i in range(start, min(start + 256, len(data)))])
            inputs = _inputs(batch, config)
            out = policy(inputs)
            _, metrics = force_policy_loss(out, _targets(batch), config)
            b = batch["mask"].shape[0]
            for k, v in metrics.items():
                if np.ndim(v) == 0:
                    sums[k] = sums.get(k, 0.0) + float(v) * b
            n += b
            for row in batch["mask"].round().int().tolist():
                patterns[tuple(row)] = patterns.get(tuple(row), 0) + 1
            contact = batch["mask"].sum(1) > 0
            if contact.any():
                zeroed = ForcePolicyInputs(
                    **{**inputs.__dict__, "wrench_hist": torch.zeros_like(batch["wrench_hist"])}
                )
                out0 = policy(zeroed)
                p, p0 = torch.sigmoid(out.mask_logits[contact]), torch.sigmoid(out0.mask_logits[contact])
                flips += float(((p >= 0.5) != (p0 >= 0.5)).any(1).float().sum())
                dprob += float((p - p0).abs().mean(1).sum())
                dwrench += float(
                    (out.desired_wrench()[contact] - out0.desired_wrench()[contact])[:, :3].norm(dim=1).sum()
                )
                contact_n += int(contact.sum())
    result = {k: v / max(n, 1) for k, v in sums.items()}
    result["majority_pattern_rate"] = max(patterns.values()) / max(n, 1) if patterns else float("nan")
    result["contact_steps"] = contact_n
    result["zero_wrench_mask_flip_rate"] = flips / max(contact_n, 1)
    result["zero_wrench_mask_prob_change"] = dprob / max(contact_n, 1)
    result["zero_wrench_force_change_n"] = dwrench / max(contact_n, 1)
    return result
