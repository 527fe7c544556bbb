"""Run any policy on a task for seeded evaluation episodes.

A policy is anything with `reset()` and `act(obs) -> 14-D action` (the same protocol for the
teleoperator, the base VLA, RLT and the baselines), so evaluation treats them all alike.
"""

from __future__ import annotations

import time
from typing import Callable, Protocol

import numpy as np

from rlt.envs.base import PHASES, BimanualEnv

EVAL_SEED_OFFSET = 1_000_000  # evaluation seeds never overlap demo/training seeds


class Policy(Protocol):
    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: dict) -> np.ndarray: ...


def eval_seeds(n: int, base: int = 0) -> list[int]:
    return [EVAL_SEED_OFFSET + base + i for i in range(n)]


def run_episode(env: BimanualEnv, policy: Policy, seed: int, setting: str | None = None) -> dict:
    """One episode; returns success, steps, robot seconds, critical-phase seconds, wall seconds."""
    options = {"setting": setting} if setting else None
    obs, info = env.reset(seed=seed, options=options)
    policy.reset(seed=seed)  # the policy's own noise is seeded per episode: reproducible in any order
    t0 = time.perf_counter()
    steps = critical_steps = 0
    furthest = PHASES.index(info["phase"])
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        critical_steps += bool(info["critical_phase"])
        furthest = max(furthest, PHASES.index(info["phase"]))
    return {
        "seed": seed,
        "setting": env.setting,
        "success": bool(info["success"]),
        "failure": bool(info["failure"]),
        # How it ended: "success", "timeout" or the failure's name (dropped, bent_pins, ...), and
        # the furthest phase reached (approach, grasp, transport, critical): where episodes end.
        "outcome": "success" if info["success"] else (info["failure_reason"] or "timeout"),
        "furthest_phase": PHASES[furthest],
        "handed_over": bool(info["critical_phase"]),
        "steps": steps,
        "seconds": steps * env.dt,
        "critical_seconds": critical_steps * env.dt,
        "wall_seconds": time.perf_counter() - t0,
    }


def evaluate(env: BimanualEnv, policy: Policy, seeds: list[int], setting: str | None = None,
             progress: Callable | None = None, **labels) -> list[dict]:
    """Per-episode rows for `seeds`; `labels` (task, method, ...) are added to every row."""
    rows = []
    for i, seed in enumerate(seeds):
        row = run_episode(env, policy, seed, setting)
        rows.append({**labels, "episode": i, "interventions": 0, **row})
        if progress:
            progress(row)
    return rows
