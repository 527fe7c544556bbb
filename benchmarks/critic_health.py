"""Critic health of finished RLT runs: are the Q values inside the range the return can take?

    python benchmarks/critic_health.py data/runs/rlt/*/*/checkpoint.pt data/runs/ablations/*/*/*/checkpoint.pt

The reward is sparse (+1 on success, which ends the episode), so every true Q value lies in
[0, 1]. For each checkpoint this samples replay transitions and prints the mean of
min(Q1, Q2) at the stored actions, at the stored references and at the deterministic actor's
actions, the largest actor value, and how far the actor has moved from the reference (mean
|a - ref| per entry). A critic that ran away shows Q far above 1 and an actor that left the
reference (|a - ref| of ~0.5 instead of ~0.03): that is how the unbounded TD target failed in
5 of 12 runs before `RLTConfig.target_min/target_max` (README, "Online RL with RLT").
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.online import load_checkpoint
from rlt.rl.replay import ChunkReplayBuffer


def critic_health(path: str, n: int = 1024, seed: int = 0) -> dict:
    ck = load_checkpoint(path)
    agent = RLTAgent(RLTConfig.from_dict(ck["agent"]["config"]))
    # Only the networks matter here: checkpoints from before a config key existed load too.
    agent.load_state_dict({**ck["agent"], "config": agent.cfg.to_dict()})
    b = ChunkReplayBuffer.from_state_dict(ck["buffer"]).sample(n, np.random.default_rng(seed))
    with torch.no_grad():
        a = agent.actor(b["x"], b["reference"])
        q = {k: torch.min(*agent.critic(b["x"], act)) for k, act in
             (("data", b["action"]), ("ref", b["reference"]), ("actor", a))}
    return {"q_data": q["data"].mean().item(), "q_ref": q["ref"].mean().item(), "q_actor": q["actor"].mean().item(),
            "q_actor_max": q["actor"].max().item(), "abs_a_minus_ref": (a - b["reference"]).abs().mean().item()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--samples", type=int, default=1024)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"{'checkpoint':60s} {'Q(data)':>9s} {'Q(ref)':>9s} {'Q(actor)':>9s} {'max':>9s} {'|a-ref|':>8s}")
    for p in args.checkpoints:
        h = critic_health(p, args.samples)
        print(f"{p:60s} {h['q_data']:9.3f} {h['q_ref']:9.3f} {h['q_actor']:9.3f} {h['q_actor_max']:9.2f} "
              f"{h['abs_a_minus_ref']:8.3f}")


if __name__ == "__main__":
    main()
