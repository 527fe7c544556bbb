"""The VLA stages' work as library functions: pretrain on all tasks, fine-tune + RL token per task.

    pretrain_vla   all tasks' demos -> base VLA                  (multi-task, language-conditioned)
    finetune_vla   base VLA + one task's demos -> task VLA + RL token  (Alg. 1 lines 1-3)

Both write their checkpoints atomically and return a small report dict (losses, sizes, timings)
that the stages save under reports/vla/.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.utils import num_params, set_seed
from rlt.vla.checkpoint import load_vla, save_rl_token, save_vla
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes, split_heldout
from rlt.vla.model import VLA, VLAConfig
from rlt.vla.train import TrainConfig, evaluate_rl_token, finetune_with_rl_token, pretrain

TASK_NAMES = ("ethernet", "charger", "screw", "zip_tie")


@dataclass
class PretrainConfig:
    """`pretrain_vla` section of params.yaml."""

    tasks: tuple[str, ...] = TASK_NAMES  # demos of these tasks form the multi-task pretraining set
    model: VLAConfig = field(default_factory=VLAConfig)  # architecture (fixed for fine-tuning)
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=1500))
    threads: int = 2  # torch CPU threads

    def __post_init__(self):
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if unknown or not self.tasks:
            raise ValueError(f"tasks: unknown or empty {list(self.tasks)}; known: {list(TASK_NAMES)}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")


@dataclass
class FinetuneConfig:
    """`finetune_vla` section of params.yaml."""

    rl_token: dict = field(default_factory=dict)  # RLTokenConfig overrides (input sizes come from the VLA)
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=600, alpha=1.0))
    heldout_frac: float = 0.1  # demo episodes held out for the RL-token diagnostics
    diagnostics_samples: int = 512  # held-out frames used for the diagnostics
    threads: int = 2

    def __post_init__(self):
        RLTokenConfig.for_vla(VLAConfig(), **self.rl_token)  # unknown keys / bad values fail at load
        if not 0.0 <= self.heldout_frac < 1.0:
            raise ValueError(f"heldout_frac must be in [0, 1), got {self.heldout_frac}")
        if self.diagnostics_samples < 1 or self.threads < 1:
            raise ValueError("diagnostics_samples and threads must be >= 1")


def _loss_summary(history: dict, key: str) -> dict:
    vals = history.get(key, [])
    return {f"{key}_first": vals[0] if vals else None, f"{key}_final": vals[-1] if vals else None}


def run_pretrain(cfg: PretrainConfig, demo_root: Path | str, out_path: Path | str) -> tuple[dict, dict]:
    """Pretrain one generalist VLA on all `cfg.tasks` demos; returns (report, history)."""
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    episodes = [ep for task in cfg.tasks for ep in load_training_episodes(Path(demo_root) / task)]
    dataset = ChunkDataset(episodes, chunk_size=cfg.model.chunk_size)
    set_seed(cfg.train.seed)
    vla = VLA(cfg.model)
    t_load = time.perf_counter() - t0
    history = pretrain(vla, dataset, cfg.train)
    h = save_vla(vla, out_path, meta={"stage": "pretrain_vla", "tasks": list(cfg.tasks)})
    report = {"vla_hash": h, "tasks": list(cfg.tasks), "episodes": len(episodes), "frames": len(dataset),
              "params": num_params(vla), "steps": cfg.train.steps, **_loss_summary(history, "loss"),
              "load_seconds": round(t_load, 1), "wall_seconds": round(time.perf_counter() - t0, 1)}
    return report, history


def run_finetune(cfg: FinetuneConfig, task: str, base_path: Path | str, demo_root: Path | str,
                 vla_out: Path | str, token_out: Path | str) -> tuple[dict, dict]:
    """Fine-tune the base VLA on one task while training its RL token (L_ro + alpha L_vla).

    Returns (report, history); the report holds the held-out RL-token diagnostics (reconstruction
    with the true token vs a zeroed and a shuffled token).
    """
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    vla = load_vla(base_path)
    episodes = load_training_episodes(Path(demo_root) / task)
    train_eps, held_eps = split_heldout(episodes, cfg.heldout_frac, seed=cfg.train.seed)
    train_ds = ChunkDataset(train_eps, chunk_size=vla.config.chunk_size)
    set_seed(cfg.train.seed)
    rl_token = RLToken(RLTokenConfig.for_vla(vla.config, **cfg.rl_token)).to(vla.device)
    history = finetune_with_rl_token(vla, rl_token, train_ds, cfg.train)
    diag = {}
    if held_eps:
        held_ds = ChunkDataset(held_eps, chunk_size=vla.config.chunk_size)
        diag = evaluate_rl_token(vla, rl_token, held_ds, n=cfg.diagnostics_samples, seed=cfg.train.seed)
    vla_h = save_vla(vla, vla_out, meta={"stage": "finetune_vla", "task": task, "base_vla": vla.checkpoint_hash})
    tok_h = save_rl_token(rl_token, token_out, vla_h, meta={"stage": "finetune_vla", "task": task})
    report = {"task": task, "vla_hash": vla_h, "rl_token_hash": tok_h, "base_vla_hash": vla.checkpoint_hash,
              "train_episodes": len(train_eps), "heldout_episodes": len(held_eps), "frames": len(train_ds),
              "alpha": cfg.train.alpha, "steps": cfg.train.steps, "rl_token_config": asdict(rl_token.config),
              **_loss_summary(history, "loss_ro"), **_loss_summary(history, "loss_vla"),
              "diagnostics": diag, "wall_seconds": round(time.perf_counter() - t0, 1)}
    return report, history
