"""The finetune_vla stage's work as a library function (Alg. 1 lines 1-3).

    finetune_vla   base VLA + one task's demos -> task VLA + RL token

It writes both checkpoints atomically (the RL token bound to the fine-tuned VLA by content hash)
and returns a small report dict (losses, sizes, held-out RL-token diagnostics, timings) that the
stage saves under reports/vla/<task>/.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from rlt.rl_token.checkpoint import save_rl_token
from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.rl_token.train import evaluate_rl_token, finetune_with_rl_token
from rlt.utils import set_seed
from rlt.vla.checkpoint import load_vla, save_vla
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes, split_heldout
from rlt.vla.model import VLAConfig
from rlt.vla.recipes import loss_summary
from rlt.vla.train import TrainConfig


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
              **loss_summary(history, "loss_ro"), **loss_summary(history, "loss_vla"),
              "diagnostics": diag, "wall_seconds": round(time.perf_counter() - t0, 1)}
    return report, history
