"""The learner as plain TD3 on a tiny low-dimensional control task (issue 19).

RLTAgent with C = 1, stride 1, no reference (use_reference_in_actor=False), beta = 0 and an
unbounded TD target is TD3 with a fixed-std Gaussian actor. On a 2-D point-reaching task it must
learn to drive the point to the goal with the default per-feature state standardization; with
the old per-sample LayerNorm over x it cannot, because LayerNorm of a 2-D state keeps only the
sign of px - py (every state maps to about (1, -1) or (-1, 1)): where the point is is erased.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rlt.rl import ChunkReplayBuffer, RLTAgent, RLTConfig

torch.set_num_threads(1)
NO_REF = np.zeros((1, 2), np.float32)


class PointReach:
    """x = (px, py) in [-1, 1]^2, a in [-1, 1]^2, p += 0.1 a; dense reward -|p| (goal at the
    origin); 30 steps, then truncation. Starts uniformly in the box, |p| ~ 0.77 on average."""

    horizon = 30

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def reset(self) -> np.ndarray:
        self.p, self.t = self.rng.uniform(-1, 1, 2), 0
        return self.p.astype(np.float32)

    def step(self, a):
        self.p = np.clip(self.p + 0.1 * np.clip(a, -1, 1), -1, 1)
        self.t += 1
        return self.p.astype(np.float32), -float(np.linalg.norm(self.p)), self.t >= self.horizon


def td3_config(state_norm: str) -> RLTConfig:
    return RLTConfig(state_dim=2, action_dim=2, chunk=1, stride=1, gamma=0.9, hidden_dims=(64, 64),
                     state_norm=state_norm, use_reference_in_actor=False, beta=0.0, reference_dropout=0.0,
                     actor_std=0.2, target_noise_std=0.2, target_noise_clip=0.5, target_min=float("-inf"),
                     target_max=float("inf"), batch_size=128, utd_ratio=1, replay_capacity=10_000,
                     actor_lr=1e-3, critic_lr=1e-3, seed=0)


def final_distance(agent: RLTAgent, env: PointReach, n: int = 20) -> float:
    out = []
    for _ in range(n):
        x, done = env.reset(), False
        while not done:
            x, _, done = env.step(agent.act(x, NO_REF, deterministic=True)[0])
        out.append(float(np.linalg.norm(env.p)))
    return float(np.mean(out))


def train_td3(state_norm: str, episodes: int = 50, warmup_episodes: int = 10) -> float:
    cfg = td3_config(state_norm)
    rng = np.random.default_rng(0)
    env, agent = PointReach(rng), RLTAgent(cfg)
    buf = ChunkReplayBuffer(cfg.replay_capacity, 2, 2, 1, 1, cfg.gamma)
    for ep in range(warmup_episodes + episodes):
        x, done = env.reset(), False
        while not done:
            a = rng.uniform(-1, 1, 2) if ep < warmup_episodes else agent.act(x, NO_REF)[0]
            x_next, r, done = env.step(a)
            buf.add(x, a, NO_REF, r)
            x = x_next
            if ep >= warmup_episodes:
                agent.update(buf.sample(cfg.batch_size, rng))  # UTD 1
        buf.end_episode(x, truncated=True)
        if ep == warmup_episodes - 1 and state_norm == "standardize":  # as train_online: from the warmup data
            d = buf.get(slice(0, len(buf)))
            agent.fit_state_normalization(np.concatenate([d["x"], d["next_x"]]))
    return final_distance(agent, env)


def test_plain_td3_reaches_the_goal_with_state_standardization():
    dist = train_td3("standardize")
    print(f"TD3 (standardize): mean final distance {dist:.3f} (start ~0.77)")
    assert dist < 0.1


@pytest.mark.parametrize("state_norm", ["layer_norm"])
def test_the_old_per_sample_layer_norm_cannot_locate_the_point(state_norm):
    dist = train_td3(state_norm)
    print(f"TD3 ({state_norm}): mean final distance {dist:.3f}")
    assert dist > 0.3
