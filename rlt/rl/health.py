"""Critic health of an RLT run, as a result (issue 19): does Q(x, a) on the replay data match the
discounted return those transitions actually got, and how often did the [target_min,
target_max] bound on the TD target act?

With a sparse +1 at success every true value lies in [0, 1], so the bound cannot be wrong, but
a critic that leans on it has not learned the return: a run whose targets are mostly clipped, or
whose Q on the data is far from the Monte-Carlo return, is a finding to report, not a success.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from rlt.rl.agent import RLTAgent
from rlt.rl.replay import ChunkReplayBuffer


@torch.no_grad()
def critic_health(agent: RLTAgent, buf: ChunkReplayBuffer, n: int = 4096, seed: int = 0) -> dict:
    """Critic diagnostics on up to `n` stored transitions of *terminated* episodes (there the
    Monte-Carlo return is the true return of the data; truncated episodes only bound it from below):

        q_data            mean min(Q1, Q2)(x, a) at the stored (executed) action chunks
        mc_return         mean discounted return sum_k gamma^k r_{t+k} of the same transitions
        q_minus_mc        mean of their difference (> 0: the critic is optimistic on its data)
        q_mc_corr         correlation of Q with the return over those transitions
        q_actor           mean min(Q1, Q2) at the deterministic actor's chunk for the same x
        abs_a_minus_ref   mean |actor - reference| per entry: how far the actor left the reference
        target_clipped_frac_now   share of these transitions' TD targets the bound clips now
        target_clipped_frac_run   share of all TD targets of the run the bound clipped
            (low / high parts as *_low, *_high); n_transitions: how many were used.
    NaN where there is nothing to measure (no terminated episode yet, no update yet)."""
    d = buf.get(slice(0, len(buf)))
    idx = np.flatnonzero(d["mc_complete"] == 1.0) if len(buf) else np.array([], np.int64)
    st = agent.td_stats
    total = st["targets"]
    out = {"n_transitions": int(min(len(idx), n)),
           "target_clipped_frac_run": (st["clipped_low"] + st["clipped_high"]) / total if total else math.nan,
           "target_clipped_frac_run_low": st["clipped_low"] / total if total else math.nan,
           "target_clipped_frac_run_high": st["clipped_high"] / total if total else math.nan,
           "td_targets_run": int(total)}
    nan_keys = ("q_data", "mc_return", "q_minus_mc", "q_mc_corr", "q_actor", "abs_a_minus_ref",
                "target_clipped_frac_now")
    if len(idx) == 0:
        return out | {k: math.nan for k in nan_keys}
    if len(idx) > n:
        idx = np.sort(np.random.default_rng(seed).choice(idx, n, replace=False))
    b = {k: torch.from_numpy(v[idx]) for k, v in d.items()}
    cfg = agent.cfg
    with agent._autocast():
        q = torch.min(*agent.critic(b["x"], b["action"])).float()
        a = agent.actor(b["x"], b["reference"]).float()
        q_actor = torch.min(*agent.critic(b["x"], a)).float()
        next_a = agent.actor(b["next_x"], b["next_reference"])  # the target's mean action, no noise
        tq = torch.min(*agent.critic_target(b["next_x"], next_a)).float()
    raw = b["reward"] + b["discount"] * (1.0 - b["terminal"]) * tq
    mc = b["mc_return"].float()
    qn, mcn = q.numpy().astype(np.float64), mc.numpy().astype(np.float64)
    corr = float(np.corrcoef(qn, mcn)[0, 1]) if len(idx) > 1 and qn.std() > 0 and mcn.std() > 0 else math.nan
    return out | {
        "q_data": float(qn.mean()), "mc_return": float(mcn.mean()), "q_minus_mc": float((qn - mcn).mean()),
        "q_mc_corr": corr, "q_actor": q_actor.mean().item(),
        "abs_a_minus_ref": (a - b["reference"]).abs().mean().item(),
        "target_clipped_frac_now": ((raw < cfg.target_min) | (raw > cfg.target_max)).float().mean().item(),
    }
