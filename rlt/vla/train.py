"""The VLA's training loop and its building blocks, as library functions.

    pretrain(vla, dataset, cfg)    multi-task L_vla (all tasks' demos)

Fine-tuning with the RL token (Alg. 1 lines 2-3) is `rlt.rl_token.train.finetune_with_rl_token`,
built from the same blocks (`batches`, `param_groups`, `lr_factor`, `clip_grad`, `HistoryLogger`,
`embed_all`), so both loops share one sampler and one lr schedule. Both are deterministic given
`cfg.seed` and the initial weights (data order, flow noise, flow time and context dropout all come
from seeded generators). The learning-rate schedule (linear warmup,
then cosine to `min_lr_ratio * lr`) is sized to exactly `cfg.steps`: the last step runs at the
minimum lr (a peer's RL token was under-trained by a schedule sized for more steps than were run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping

import numpy as np
import torch
from tqdm.auto import tqdm

from rlt.utils import config_from_dict, set_seed
from rlt.vla.dataset import ChunkDataset, collate_chunks, normalization_stats
from rlt.vla.model import ROTATION_DIMS, VLA


@dataclass
class TrainConfig:
    steps: int = 2000  # optimizer steps (paper: 2000-10000 for fine-tuning + RL token)
    batch_size: int = 32  # samples per step
    lr: float = 3e-4  # peak lr of the VLA parameters
    rl_token_lr: float = 3e-4  # peak lr of the RL-token parameters (finetune only)
    weight_decay: float = 0.01  # AdamW decay on Linear/Conv weights only (not norms, biases, embeddings)
    warmup_frac: float = 0.05  # fraction of `steps` with linear lr warmup
    min_lr_ratio: float = 0.1  # cosine decays to min_lr_ratio * peak lr at the last step
    grad_clip: float = 1.0  # max grad norm, applied per module (VLA and RL token separately); 0 = off
    alpha: float = 1.0  # finetune only: weight of L_vla; 0 freezes the VLA (no VLA gradients at all)
    # finetune only: False trains the action expert alone on a frozen backbone, whose embeddings z
    # are then computed once per frame and cached (a step costs the expert and the RL token only)
    finetune_backbone: bool = True
    # finetune only: frames of each batch that L_ro is computed on (0 = all); the RL token is about
    # as costly per frame as the backbone, and its loss never reaches the VLA
    rl_token_batch_size: int = 0
    flow_samples: int = 1  # (noise, t) draws per frame per backbone pass (see VLA.vla_loss)
    # weight of the auxiliary goal loss (VLA.goal_loss) beside L_vla; 0 = off. The fine-tune uses it
    # only for a goal-conditioned VLA whose backbone trains (its head is part of how it acts), else
    # Alg. 1 is L_ro + alpha * L_vla.
    goal_weight: float = 0.0
    # pretrain only: weight of the rotation dims (both arms' rx, ry, rz) in L_vla, the others 1; 1 =
    # the plain flow loss. The expert fit the plug's rotation last and from proprio (docs/findings.md,
    # issue 18); 5x did not make it read the cameras (2026-12-20): kept for the measurement.
    rotation_weight: float = 1.0
    # pretrain only: the VLA it returns holds an exponential moving average of its weights with this
    # decay (0 = off, the last step's weights), the average flow and diffusion policies act with
    # (openpi's TrainConfig default: 0.99; Diffusion Policy). The decay ramps up ((1 + step) / (10 + step),
    # capped) so the average does not start from the random initial weights. Off by default: at
    # 0.999 it did no better than the last step on single-task Ethernet (docs/findings.md, 2026-12-21,
    # night), where the cosine schedule already ends at a tenth of the peak lr.
    ema_decay: float = 0.0
    seed: int = 0  # seeds data order and all training noise
    log_every: int = 50  # history row every this many steps (and at the last step)
    progress: bool = True  # show a tqdm progress bar

    def __post_init__(self):
        for name in ("steps", "batch_size", "log_every", "flow_samples"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
                raise ValueError(f"TrainConfig.{name} must be a positive int, got {v!r}")
        for name in ("lr", "rl_token_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrainConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name, lo, hi in (("warmup_frac", 0.0, 1.0), ("min_lr_ratio", 0.0, 1.0), ("ema_decay", 0.0, 1.0)):
            v = getattr(self, name)
            if not lo <= v < hi:
                raise ValueError(f"TrainConfig.{name} must be in [{lo}, {hi}), got {v!r}")
        if not (isinstance(self.rl_token_batch_size, int) and 0 <= self.rl_token_batch_size <= self.batch_size):
            raise ValueError(f"TrainConfig.rl_token_batch_size must be an int in [0, batch_size={self.batch_size}], "
                             f"got {self.rl_token_batch_size!r}")
        if not self.rotation_weight > 0:
            raise ValueError(f"TrainConfig.rotation_weight must be > 0, got {self.rotation_weight!r}")
        for name in ("weight_decay", "grad_clip", "alpha", "goal_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.seed, int):
            raise ValueError(f"TrainConfig.seed must be an int, got {self.seed!r}")
        if not isinstance(self.finetune_backbone, bool):
            raise ValueError(f"TrainConfig.finetune_backbone must be a bool, got {self.finetune_backbone!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TrainConfig":
        return config_from_dict(cls, d)


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Multiplier of the peak lr at optimizer step `step` in [0, cfg.steps)."""
    warm = max(1, round(cfg.warmup_frac * cfg.steps)) if cfg.warmup_frac > 0 else 0
    if step < warm:
        return (step + 1) / warm
    progress = (step - warm) / max(1, cfg.steps - 1 - warm)
    return cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def param_groups(module: torch.nn.Module, lr: float, weight_decay: float, exclude=()) -> list[dict]:
    """AdamW groups of `module`'s trainable parameters, less `exclude`: decay on Linear/Conv weights
    only; each group records its `peak_lr` for the schedule."""
    skip = {id(p) for p in exclude}
    params = [p for p in module.parameters() if p.requires_grad and id(p) not in skip]
    ids = {id(m.weight) for m in module.modules() if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d))}
    decay = [p for p in params if id(p) in ids]
    return [{"params": decay, "weight_decay": weight_decay, "peak_lr": lr},
            {"params": [p for p in params if id(p) not in ids], "weight_decay": 0.0, "peak_lr": lr}]


def sample_indices(n: int, cfg: TrainConfig) -> Iterator[torch.Tensor]:
    """`cfg.steps` batches of indices into `n` samples, without replacement within each pass over
    them, seeded by `cfg.seed`."""
    gen = torch.Generator().manual_seed(cfg.seed)
    order = torch.empty(0, dtype=torch.long)
    need = cfg.steps * cfg.batch_size
    while len(order) < need:
        order = torch.cat([order, torch.randperm(n, generator=gen)])
    for s in range(cfg.steps):
        yield order[s * cfg.batch_size : (s + 1) * cfg.batch_size]


def batches(dataset: ChunkDataset, cfg: TrainConfig, device) -> Iterator[tuple[torch.Tensor, dict[str, Any]]]:
    """`cfg.steps` (frame indices, batch) pairs (`sample_indices` over the dataset's frames)."""
    for idx in sample_indices(len(dataset), cfg):
        b = collate_chunks([dataset[int(i)] for i in idx])
        yield idx, {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in b.items()}


@torch.no_grad()
def embed_all(vla: VLA, dataset: ChunkDataset, chunk: int = 64) -> torch.Tensor:
    """z of every frame of `dataset` (N, M, d), in eval mode: the cache of a frozen backbone."""
    was = vla.training
    vla.eval()
    zs = [vla.embed(collate_chunks([dataset[i] for i in range(s, min(s + chunk, len(dataset)))]))
          for s in range(0, len(dataset), chunk)]
    vla.train(was)
    return torch.cat(zs)


def clip_grad(module: torch.nn.Module, max_norm: float) -> float:
    """Clip `module`'s gradient norm to `max_norm` (0 = no clipping); returns the norm before clipping."""
    params = [p for p in module.parameters() if p.grad is not None]
    if not params:
        return 0.0
    if max_norm > 0:
        return float(torch.nn.utils.clip_grad_norm_(params, max_norm))
    return float(torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in params])))


class WeightEMA:
    """Exponential moving average of a module's floating-point parameters (buffers are not averaged:
    the VLA's are its normalization statistics and constants, set before training)."""

    def __init__(self, module: torch.nn.Module, decay: float):
        self.decay = decay
        self.avg = {n: p.detach().clone() for n, p in module.named_parameters() if p.is_floating_point()}

    @torch.no_grad()
    def update(self, module: torch.nn.Module, step: int):
        d = min(self.decay, (1 + step) / (10 + step))
        for n, p in module.named_parameters():
            if n in self.avg:
                self.avg[n].lerp_(p.detach(), 1.0 - d)

    @torch.no_grad()
    def copy_to(self, module: torch.nn.Module):
        for n, p in module.named_parameters():
            if n in self.avg:
                p.copy_(self.avg[n])


class HistoryLogger:
    """Loss history: the mean of each key over every `cfg.log_every` steps (and the last step)."""

    def __init__(self, cfg: TrainConfig, keys: tuple[str, ...]):
        self.cfg, self.keys = cfg, keys
        self.history: dict[str, list] = {"step": [], "lr": [], **{k: [] for k in keys}}
        self.acc = {k: [] for k in keys}

    def add(self, step: int, lr: float, bar, **vals):
        for k, v in vals.items():
            self.acc[k].append(v)
        if (step + 1) % self.cfg.log_every == 0 or step + 1 == self.cfg.steps:
            self.history["step"].append(step + 1)
            self.history["lr"].append(lr)
            for k in self.keys:
                self.history[k].append(float(np.mean(self.acc[k])))
                self.acc[k] = []
            bar.set_postfix({k: f"{self.history[k][-1]:.4g}" for k in self.keys})


def pretrain(vla: VLA, dataset: ChunkDataset, cfg: TrainConfig, fit_normalization: bool = True,
             goal_batches: Iterator[dict[str, Any]] | None = None,
             raw_weights: dict[str, torch.Tensor] | None = None) -> dict[str, list]:
    """Train the VLA on L_vla (flow matching) over `dataset` (all tasks' demos, language-conditioned).

    `fit_normalization` sets the VLA's proprio/action statistics from the dataset first.
    With `cfg.goal_weight` > 0 the goal head learns the operator's goal offsets too (VLA.goal_loss);
    `cfg.rotation_weight` weights the rotation dims of L_vla. `goal_batches` (e.g.
    `rlt.vla.perception.view_batches`) adds, each step, the goal loss on one more batch that has no
    actions (perception views), with the same weight: the backbone keeps reading what only those
    views show while it learns to act.
    Returns history {"step", "lr", "loss", "goal_loss", "grad_norm"} (means over each logging window).
    """
    if goal_batches is not None and not cfg.goal_weight > 0:
        raise ValueError(f"pretrain: goal_batches need TrainConfig.goal_weight > 0, got {cfg.goal_weight!r}")
    if vla.config.goal_conditioning and not cfg.goal_weight > 0:
        raise ValueError("VLAConfig.goal_conditioning needs the goal head trained: TrainConfig.goal_weight must be > 0, "
                         f"got {cfg.goal_weight!r}")
    set_seed(cfg.seed)
    if fit_normalization:
        vla.set_normalization(**normalization_stats(dataset.episodes))
    vla.train()
    opt = torch.optim.AdamW(param_groups(vla, cfg.lr, cfg.weight_decay), lr=cfg.lr)
    log = HistoryLogger(cfg, ("loss", "goal_loss", "grad_norm"))
    bar = tqdm(range(cfg.steps), desc="pretrain VLA", disable=not cfg.progress)
    stream = batches(dataset, cfg, vla.device)
    dim_weights = None
    if cfg.rotation_weight != 1.0:
        dim_weights = torch.ones(vla.config.action_dim)
        dim_weights[list(ROTATION_DIMS)] = cfg.rotation_weight
    ema = WeightEMA(vla, cfg.ema_decay) if cfg.ema_decay > 0 else None
    for step in bar:
        f = lr_factor(step, cfg)
        for g in opt.param_groups:
            g["lr"] = g["peak_lr"] * f
        batch = next(stream)[1]
        z = vla.embed(batch)
        loss = vla.vla_loss(batch, z=z, flow_samples=cfg.flow_samples, dim_weights=dim_weights)
        goal = vla.goal_loss(batch, z=z) if cfg.goal_weight > 0 else torch.zeros(())
        if goal_batches is not None:
            goal = goal + vla.goal_loss(next(goal_batches))
        opt.zero_grad(set_to_none=True)
        (loss + cfg.goal_weight * goal).backward()
        gn = clip_grad(vla, cfg.grad_clip)
        opt.step()
        if ema is not None:
            ema.update(vla, step)
        log.add(step, cfg.lr * f, bar, loss=loss.item(), goal_loss=goal.item(), grad_norm=gn)
    if ema is not None:
        if raw_weights is not None:
            raw_weights.update({k: v.detach().clone() for k, v in vla.state_dict().items()})
        ema.copy_to(vla)
    return log.history
