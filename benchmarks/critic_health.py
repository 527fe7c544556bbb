"""Critic health of RLT runs from their checkpoints: Q(x, a) on the replay data against the
Monte-Carlo discounted return of the same transitions, and the share of TD targets the [0, 1]
bound clipped (rlt/rl/health.py; train_online writes the same numbers into each run's
metrics.json under `critic_health` at every checkpoint).

    python benchmarks/critic_health.py data/runs/rlt/*/*/checkpoint.pt data/runs/ablations/*/*/*/checkpoint.pt

The reward is sparse (+1 on success, which ends the episode), so every true Q value lies in
[0, 1]. Per checkpoint: mean min(Q1, Q2) at the stored actions of terminated episodes, their mean
discounted return and the mean difference (optimism), the correlation of Q with the return, Q at
the deterministic actor's actions, how far the actor has moved from the reference (mean |a - ref|
per entry), and the share of TD targets the bound clips now and clipped over the run. A critic
that sits at the clamp, or whose Q is far from the return on its own data, is a finding.
"""

from __future__ import annotations

import argparse

import torch

from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.health import critic_health
from rlt.rl.online import load_checkpoint
from rlt.rl.replay import ChunkReplayBuffer


def checkpoint_health(path: str, n: int = 4096, seed: int = 0) -> dict:
    ck = load_checkpoint(path)
    agent = RLTAgent(RLTConfig.from_dict(ck["agent"]["config"]))
    agent.load_state_dict(ck["agent"])
    return critic_health(agent, ChunkReplayBuffer.from_state_dict(ck["buffer"]), n, seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--samples", type=int, default=4096)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cols = ["q_data", "mc_return", "q_minus_mc", "q_mc_corr", "q_actor", "abs_a_minus_ref",
            "target_clipped_frac_now", "target_clipped_frac_run"]
    print(f"{'checkpoint':60s} " + " ".join(f"{c[:10]:>10s}" for c in cols) + "      n")
    for p in args.checkpoints:
        h = checkpoint_health(p, args.samples)
        print(f"{p:60s} " + " ".join(f"{h[c]:10.3f}" for c in cols) + f" {h['n_transitions']:6d}")


if __name__ == "__main__":
    main()
