"""``TrainConfig`` (one stage's optimiser schedule) and each stage's default, importable without torch,
so ``fp2 <stage> --help`` shows the numbers the stage will use."""

from __future__ import annotations

from dataclasses import dataclass

from fp2.config import require_range


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 1000
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 0.0
    grad_clip_norm: float = 1.0
    warmup_steps: int = 0
    seed: int = 0
    checkpoint_every: int = 200  # steps between resume checkpoints (0 = never)
    log_every: int = 10

    def __post_init__(self) -> None:
        require_range(self, steps=(1, None), batch_size=(1, None), lr=(0.0, None), log_every=(1, None))
        require_range(self, warmup_steps=(0, None), checkpoint_every=(0, None), weight_decay=(0, None))


PRETRAIN_TRAIN = TrainConfig(steps=2000, batch_size=32, lr=1e-3, warmup_steps=100)  # stage 0 (toy, sim)
ADAPT_TRAIN = TrainConfig(steps=600, batch_size=32, lr=1e-3)  # stage 1
COMPRESSOR_TRAIN = TrainConfig(steps=800, batch_size=32, lr=1e-3, warmup_steps=50)  # stage 2
FORCE_POLICY_TRAIN = TrainConfig(steps=1500, batch_size=64, lr=1e-3, warmup_steps=50)  # stage 3
