"""`RLTAgent`: the chunked TD3-style actor-critic of Sec. IV-B (Eq. 3-5, Alg. 1 lines 13-17).

One `update(batch)` = one critic update; every `critic_updates_per_actor_update`-th call also
does one actor update; the target critics move by Polyak averaging after every critic update.

    critic:  Q_hat = R + gamma^n (1 - terminal) min_i Q'_i(x', a'),  a' ~ pi(x', ref')
             (clamped to [target_min, target_max], the range of the sparse return)
             L_Q = sum_i mean (Q_i(x, a) - Q_hat)^2
    actor:   a ~ pi(x, dropout(ref)),  L_pi = mean[-Q_1(x, a) + beta * ||a - ref||^2]

ref' is the stored reference chunk at x' and enters the target actor undropped (at inference
the reference is always present). Reference dropout zeroes the whole reference chunk of a
random `reference_dropout` fraction of the actor batch; the BC term always uses the true one.

State normalization (`RLTConfig.state_norm`, default "standardize"): per-feature statistics of x
set once by `fit_state_normalization` from the warmup data, frozen for the run, saved with the
networks. Precision: fp32 unless bf16 autocast is requested and the CPU runs it natively
(rlt/rl/precision.py). Critic health: every TD target counts whether the [target_min,
target_max] bound clipped it (`td_stats`), a result of the run (rlt/rl/health.py).
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch
from torch import nn

from rlt.rl.config import RLTConfig
from rlt.rl.networks import Actor, StandardizedState, TwinCritic
from rlt.rl.precision import resolve_bf16


@contextlib.contextmanager
def frozen(module: nn.Module):
    """No parameter grads for `module` inside (the actor loss backpropagates through the critic
    to the actions only; computing critic weight grads there would be wasted work)."""
    flags = [p.requires_grad for p in module.parameters()]
    for p in module.parameters():
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, f in zip(module.parameters(), flags):
            p.requires_grad_(f)


def drop_reference(reference: torch.Tensor, p: float, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Reference-action dropout: zero the whole chunk of each sample with probability p.
    Returns (reference with dropped rows zeroed, boolean mask of dropped rows)."""
    dropped = torch.rand(reference.shape[0], generator=generator) < p
    return reference * (~dropped).to(reference.dtype).view(-1, *([1] * (reference.dim() - 1))), dropped


def bc_distance(action: torch.Tensor, reference: torch.Tensor, reduction: str) -> torch.Tensor:
    """||a - ref||^2 per sample for (B, C, D) chunks, normalized as RLTConfig.bc_reduction says."""
    sq = (action - reference).pow(2)
    if reduction == "step_mean":
        return sq.sum(-1).mean(-1)
    if reduction == "sum":
        return sq.flatten(1).sum(-1)
    return sq.flatten(1).mean(-1)


def check_finite(agent: str, name: str, value: torch.Tensor, step: int):
    """A NaN/inf loss or gradient stops training with a message naming it (the caller keeps the
    last good checkpoint)."""
    if not torch.isfinite(value).all():
        raise FloatingPointError(f"{agent}: {name} is {value.detach().float().cpu().numpy()} at critic "
                                 f"update {step}; stop and resume from the last good checkpoint")


def guarded_step(agent: str, name: str, loss: torch.Tensor, net: nn.Module, opt, grad_clip: float,
                 step: int) -> torch.Tensor:
    """One optimizer step with grad-norm clipping; a non-finite loss or grad norm stops before the
    weights change. Returns the (pre-clip) grad norm. Shared by RLT and the SAC baselines."""
    check_finite(agent, f"{name} loss", loss, step)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    # foreach: one multi-tensor norm and scale instead of a loop over the tensors; the same
    # values bit for bit (tested), ~5 % of a bf16 critic update less
    grad_norm = nn.utils.clip_grad_norm_(net.parameters(), grad_clip, foreach=True)
    check_finite(agent, f"{name} grad norm", grad_norm, step)
    opt.step()
    return grad_norm


def multi_tensor_adam(params, lr: float) -> torch.optim.Adam:
    """Adam on its multi-tensor (foreach) path, which torch picks by default only for CUDA
    tensors: on CPU the default per-tensor Python loop was ~15 % of an update in the profiler
    once bf16 autocast halved the matmul time. Bit-identical to the loop (tested)."""
    return torch.optim.Adam(params, lr=lr, foreach=True)


def set_adam_kernel(opt: torch.optim.Adam, fused: bool) -> None:
    """Switch an Adam between the multi-tensor path (bit-identical to the loop) and torch's fused
    CPU kernel: 6-14 % cheaper per bf16 critic update here, equal only up to rounding. The async learner
    processes use fused (their runs are timing-dependent anyway); the synchronous loop never does,
    so the same seed keeps giving the same result. The state (step, moments) is the same for both."""
    for g in opt.param_groups:
        g["fused"], g["foreach"] = (True, False) if fused else (None, True)


class RLTAgent(StandardizedState):
    def __init__(self, cfg: RLTConfig):
        self.cfg = cfg
        net_kw = dict(state_norm=cfg.state_norm, hidden_layer_norm=cfg.hidden_layer_norm)
        # Network init draws from a private stream so the seed alone fixes the weights.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.actor = Actor(cfg.state_dim, cfg.action_dim, cfg.chunk, cfg.hidden_dims, cfg.actor_std,
                               use_reference=cfg.use_reference_in_actor, **net_kw)
            self.critic = TwinCritic(cfg.state_dim, cfg.action_dim, cfg.chunk, cfg.hidden_dims, **net_kw)
        self.critic_target = TwinCritic(cfg.state_dim, cfg.action_dim, cfg.chunk, cfg.hidden_dims, **net_kw)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.actor_opt = multi_tensor_adam(self.actor.parameters(), cfg.actor_lr)
        self.critic_opt = multi_tensor_adam(self.critic.parameters(), cfg.critic_lr)
        # Separate streams: rollout sampling must not shift the learner's noise (async loops).
        self.update_gen = torch.Generator().manual_seed(cfg.seed + 1)
        self.act_gen = torch.Generator().manual_seed(cfg.seed + 2)
        self.num_critic_updates = 0
        self.num_actor_updates = 0
        self.fused_adam = False  # see set_adam_kernel; only the async learner processes set it
        self.bf16 = resolve_bf16(cfg.bf16_autocast)  # what runs, not what was asked (fp32 fallback)
        # TD targets computed, and how many the bound clipped from below / above
        self.td_stats = {"targets": 0, "clipped_low": 0, "clipped_high": 0}

    def use_fused_adam(self, fused: bool = True) -> None:
        self.fused_adam = fused
        for opt in (self.actor_opt, self.critic_opt):
            set_adam_kernel(opt, fused)

    def _autocast(self):
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16)

    # --- acting ------------------------------------------------------------------------------

    @torch.no_grad()
    def act(self, x, reference_chunk, deterministic: bool = False) -> np.ndarray:
        """Action chunk (C, action_dim) in [-1, 1] for RL state x and the VLA's reference chunk
        (C, action_dim); batched inputs (B, state_dim), (B, C, action_dim) give (B, C, action_dim).
        deterministic=True returns the mean (evaluation)."""
        x_t = torch.as_tensor(np.asarray(x, np.float32))
        ref_t = torch.as_tensor(np.asarray(reference_chunk, np.float32))
        single = x_t.dim() == 1
        if single:
            x_t, ref_t = x_t[None], ref_t[None]
        if ref_t.shape[1:] != (self.cfg.chunk, self.cfg.action_dim):
            raise ValueError(f"act: reference_chunk must be (C={self.cfg.chunk}, {self.cfg.action_dim}), "
                             f"got {tuple(ref_t.shape[1:])}")
        with self._autocast():
            if deterministic:
                a = self.actor(x_t, ref_t)
            else:
                a = self.actor.sample(x_t, ref_t, self.act_gen)
        a = a.float().clamp(-1.0, 1.0).numpy()
        return a[0] if single else a

    # --- learning ----------------------------------------------------------------------------

    def updates_owed(self, transitions_since_learning_start: int) -> int:
        """Critic updates still due under the update-to-data ratio: utd_ratio per chunk
        transition stored since learning began, minus those done (never negative)."""
        return max(0, self.cfg.utd_ratio * transitions_since_learning_start - self.num_critic_updates)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One critic update with its Polyak step, then an actor update every
        `critic_updates_per_actor_update` calls, on the same batch. Returns scalar diagnostics."""
        if not self.state_normalization_fitted:
            # An owner that never fitted the statistics (the DSRL baseline, tests) gets them from
            # its first batch, i.e. from the data learning starts on; online RLT fits them from
            # the whole warmup buffer before its first update.
            self.fit_state_normalization(torch.cat([batch["x"], batch["next_x"]]))
        info = self.update_critic(batch)
        if self.actor_update_due():
            info.update(self.update_actor(batch))
        info["num_critic_updates"] = self.num_critic_updates
        info["num_actor_updates"] = self.num_actor_updates
        return info

    def update_critic(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One critic update, then the Polyak step of the target critics (the split learner
        runs these in one process and `update_actor` in another)."""
        info = self._update_critic(batch)
        self.num_critic_updates += 1
        self._polyak()
        return info

    def update_actor(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        info = self._update_actor(batch)
        self.num_actor_updates += 1
        return info

    def actor_update_due(self) -> bool:
        """Whether the critic updates so far owe the actor another update (2:1 by default)."""
        return self.num_actor_updates < self.num_critic_updates // self.cfg.critic_updates_per_actor_update

    def _update_critic(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        target = b["td_target"] if "td_target" in b else self.td_target(b)
        with self._autocast():
            q1, q2 = self.critic(b["x"], b["action"])
        q1, q2 = q1.float(), q2.float()
        loss = (q1 - target).pow(2).mean() + (q2 - target).pow(2).mean()
        grad_norm = self._step("critic", loss, self.critic, self.critic_opt)
        return {"critic/loss": loss.item(), "critic/q1": q1.mean().item(), "critic/target": target.mean().item(),
                "critic/grad_norm": grad_norm.item()}

    @torch.no_grad()
    def td_target(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """The critics' regression target (B,): the chunk's in-chunk return plus gamma^n times the
        smaller target critic at (x', a'), a' the actor's sample at x' with TD3's clipped smoothing
        noise, clamped to [target_min, target_max]. A batch may bring it precomputed as
        "td_target" (the split learner's actor process does that)."""
        cfg = self.cfg
        with self._autocast():
            next_a = self.actor.sample(b["next_x"], b["next_reference"], self.update_gen,
                                       noise_std=cfg.target_noise_std, noise_clip=cfg.target_noise_clip)
            tq1, tq2 = self.critic_target(b["next_x"], next_a)
        bootstrap = b["discount"] * (1.0 - b["terminal"])  # gamma^n, 0 after termination
        raw = b["reward"] + bootstrap * torch.min(tq1, tq2).float()
        # how often the bound acts is a result: a critic that sits at the clamp has not learned the return
        self.td_stats["targets"] += raw.numel()
        self.td_stats["clipped_low"] += int((raw < cfg.target_min).sum())
        self.td_stats["clipped_high"] += int((raw > cfg.target_max).sum())
        return raw.clamp(cfg.target_min, cfg.target_max)

    def _step(self, name: str, loss: torch.Tensor, net: nn.Module, opt) -> torch.Tensor:
        return guarded_step("RLTAgent", name, loss, net, opt, self.cfg.grad_clip, self.num_critic_updates)

    def _update_actor(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.cfg
        ref_in, dropped = drop_reference(b["reference"], cfg.reference_dropout, self.update_gen)
        with self._autocast(), frozen(self.critic):
            a = self.actor.sample(b["x"], ref_in, self.update_gen)
            q = self.critic.q1(b["x"], a).float()
        bc = bc_distance(a.float(), b["reference"], cfg.bc_reduction)
        loss = (-q + cfg.beta * bc).mean()
        grad_norm = self._step("actor", loss, self.actor, self.actor_opt)
        return {"actor/loss": loss.item(), "actor/q": q.mean().item(), "actor/bc": bc.mean().item(),
                "actor/grad_norm": grad_norm.item(), "actor/ref_dropped_frac": dropped.float().mean().item()}

    @torch.no_grad()
    def _polyak(self):
        # One multi-tensor lerp instead of a Python loop over the 12 tensors (same values).
        torch._foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()), self.cfg.tau)
        for b, tb in zip(self.critic.buffers(), self.critic_target.buffers()):
            tb.copy_(b)

    # --- checkpointing -----------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Networks, optimizers, RNG streams and counters: enough to resume bit-identically."""
        return {
            "config": self.cfg.to_dict(),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "update_gen": self.update_gen.get_state(),
            "act_gen": self.act_gen.get_state(),
            "num_critic_updates": self.num_critic_updates,
            "num_actor_updates": self.num_actor_updates,
            "td_stats": dict(self.td_stats),
        }

    def load_state_dict(self, state: dict):
        saved, mine = state["config"], self.cfg.to_dict()
        diff = {k: (saved.get(k), v) for k, v in mine.items() if saved.get(k) != v}
        if diff:
            raise ValueError(f"RLTAgent.load_state_dict: config mismatch (saved, this): {diff}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.use_fused_adam(self.fused_adam)  # the saved param groups carry the saver's kernel choice
        self.update_gen.set_state(state["update_gen"])
        self.act_gen.set_state(state["act_gen"])
        self.num_critic_updates = int(state["num_critic_updates"])
        self.num_actor_updates = int(state["num_actor_updates"])
        self.td_stats = dict(state.get("td_stats", {"targets": 0, "clipped_low": 0, "clipped_high": 0}))

