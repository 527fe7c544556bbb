"""Fine-tuning the VLA while training its RL token (Alg. 1, lines 2-3), as library functions.

    finetune_with_rl_token(vla, rl_token, dataset, cfg)  min_phi,theta L_ro(phi) + alpha * L_vla(theta)
    evaluate_rl_token(vla, rl_token, dataset)            held-out reconstruction diagnostics

The loop is built from the VLA's own training blocks (rlt.vla.train: sampler, lr schedule, grad
clipping, history), so it is deterministic given `cfg.seed` and the initial weights, like pretraining.
"""

from __future__ import annotations

import torch
from tqdm.auto import tqdm

from rlt.rl_token.model import RLToken, rl_token_inputs
from rlt.utils import set_seed
from rlt.vla.dataset import ChunkDataset, collate_chunks
from rlt.vla.model import VLA
from rlt.vla.train import HistoryLogger, TrainConfig, batches, clip_grad, embed_all, lr_factor, param_groups


def finetune_with_rl_token(vla: VLA, rl_token: RLToken, dataset: ChunkDataset, cfg: TrainConfig) -> dict[str, list]:
    """Alg. 1 lines 2-3: minimize L_ro(phi) + alpha * L_vla(theta_vla) on one task's demos.

    L_ro never reaches the VLA (z is detached for it). With alpha = 0 the VLA is frozen: it gets no
    optimizer. With `cfg.finetune_backbone` False only the action expert trains. Whenever the
    backbone is frozen, z is computed once per frame (eval mode) and cached: the same values a
    per-step forward pass would give. The VLA's normalization is kept as pretrained. A goal-conditioned
    VLA (VLAConfig.goal_conditioning) whose backbone trains keeps its goal head trained too: its
    L_vla is the flow loss + `cfg.goal_weight` * the goal loss.
    Returns history {"step", "lr", "loss", "loss_ro", "loss_vla"}.
    """
    frozen = cfg.alpha == 0
    backbone_frozen = frozen or not cfg.finetune_backbone
    goal_trains = vla.config.goal_conditioning and not backbone_frozen
    if goal_trains and not cfg.goal_weight > 0:
        raise ValueError("fine-tuning the backbone of a goal-conditioned VLA moves what its goal head reads: "
                         f"TrainConfig.goal_weight must be > 0, got {cfg.goal_weight!r}")
    set_seed(cfg.seed)
    req = [p.requires_grad for p in vla.parameters()]
    if backbone_frozen:
        (vla if frozen else vla.backbone).requires_grad_(False)
    groups = param_groups(rl_token, cfg.rl_token_lr, cfg.weight_decay)
    if not frozen:
        groups += param_groups(vla, cfg.lr, cfg.weight_decay)  # only parameters that require grad
    opt = torch.optim.AdamW(groups, lr=cfg.rl_token_lr)
    vla.train(not frozen)
    z_cache = embed_all(vla, dataset) if backbone_frozen else None
    rl_token.train()
    log = HistoryLogger(cfg, ("loss", "loss_ro", "loss_vla"))
    bar = tqdm(range(cfg.steps), desc=f"finetune VLA + RL token (alpha={cfg.alpha})", disable=not cfg.progress)
    stream = batches(dataset, cfg, vla.device)
    try:
        for step in bar:
            f = lr_factor(step, cfg)
            for g in opt.param_groups:
                g["lr"] = g["peak_lr"] * f
            idx, batch = next(stream)
            z = z_cache[idx] if z_cache is not None else vla.embed(batch)
            loss_ro = rl_token.loss(rl_token_inputs(vla, z[: cfg.rl_token_batch_size or None], rl_token.config))
            loss_vla = vla.vla_loss(batch, z=z, flow_samples=cfg.flow_samples) if not frozen else torch.zeros(())
            if goal_trains:  # a goal-conditioned VLA's own loss includes its goal head's (VLAConfig.goal_conditioning)
                loss_vla = loss_vla + cfg.goal_weight * vla.goal_loss(batch, z=z)
            loss = loss_ro + cfg.alpha * loss_vla
            opt.zero_grad(set_to_none=True)
            loss.backward()
            clip_grad(rl_token, cfg.grad_clip)
            if not frozen:
                clip_grad(vla, cfg.grad_clip)
            opt.step()
            log.add(step, cfg.rl_token_lr * f, bar, loss=loss.item(), loss_ro=loss_ro.item(), loss_vla=loss_vla.item())
    finally:
        for p, r in zip(vla.parameters(), req):
            p.requires_grad_(r)
    return log.history


@torch.no_grad()
def evaluate_rl_token(vla: VLA, rl_token: RLToken, dataset: ChunkDataset, n: int = 256, seed: int = 0) -> dict[str, float]:
    """`RLToken.diagnostics` on n samples of `dataset` drawn with `seed` (e.g. held-out demos)."""
    gen = torch.Generator().manual_seed(seed)
    idx = torch.randperm(len(dataset), generator=gen)[: min(n, len(dataset))]
    was = vla.training
    vla.eval()
    zs = []
    for chunk in idx.split(64):
        b = collate_chunks([dataset[int(i)] for i in chunk])
        zs.append(rl_token_inputs(vla, vla.embed(b), rl_token.config))
    vla.train(was)
    return rl_token.diagnostics(torch.cat(zs), seed=seed)
