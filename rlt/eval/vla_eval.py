"""Evaluate a VLA checkpoint as a closed-loop policy (the base policy of every experiment).

Episodes are independent, so they are spread over worker processes (one torch thread and one
MuJoCo renderer each): on this 2-core machine two workers halve the wall time. Every episode
is seeded (env reset and the policy's flow noise), so rows are identical for any worker count.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from dataclasses import dataclass
from typing import Callable

from rlt.envs.registry import make_env
from rlt.eval.rollout import evaluate
from rlt.rl.online import EVAL_SETTING_BASE, evaluation_seeds, replans_next, with_images

SETTING_SEED_BASE = EVAL_SETTING_BASE  # one place for the evaluation seeds: rlt.rl.online.evaluation_seeds


@dataclass
class EvalBaseConfig:
    """`eval_base` section of params.yaml."""

    episodes_critical: int = 50  # evaluation episodes from the critical-phase reset (paper: 50)
    episodes_full: int = 20  # evaluation episodes from the full-task (home) reset
    execute_steps: int = 10  # chunk prefix executed open loop before re-planning: 10 = RLT's C, the
    #   cadence of RLT's reference, so the base and RLT are compared at the same re-planning rate
    #   (issue 19: at 20 the base was handicapped; zip tie 0.08 at 20 vs 0.18 at 10 over 50 seeds)
    approach_execute_steps: int | None = None  # the cadence before the critical-phase detector fires
    #   (full task: approach, grasp, transport), where the base drives in RLT's episodes too
    #   (train_online.approach_execute_steps); None = execute_steps. See PhaseCadence.
    # The base at its best too: its critical-phase episodes again at each of these cadences (same
    # seeds), summarized apart in metrics.json ("critical_by_cadence"); the episode rows and the
    # comparison with RLT stay at execute_steps. Re-planning every 2 steps instead of 10 seated more
    # plugs on single-task Ethernet (docs/findings.md, issue 18, 2026-12-21, night).
    also_execute_steps: tuple[int, ...] = ()
    workers: int = 2  # parallel evaluation processes

    def __post_init__(self):
        self.also_execute_steps = tuple(self.also_execute_steps)
        bad = [c for c in self.also_execute_steps if not (isinstance(c, int) and 1 <= c <= 50)]
        if bad:
            raise ValueError(f"also_execute_steps must be ints in [1, 50], got {bad}")
        if self.execute_steps in self.also_execute_steps:  # the episode rows are those episodes already
            raise ValueError(f"also_execute_steps must not repeat execute_steps={self.execute_steps}")
        if self.episodes_critical < 0 or self.episodes_full < 0:
            raise ValueError("episodes_critical and episodes_full must be >= 0")
        if not 1 <= self.execute_steps <= 50:
            raise ValueError(f"execute_steps must be in [1, 50], got {self.execute_steps}")
        if self.approach_execute_steps is not None and not 1 <= self.approach_execute_steps <= 50:
            raise ValueError(f"approach_execute_steps must be None or in [1, 50], got {self.approach_execute_steps}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")

    def episodes(self, setting: str) -> int:
        return self.episodes_critical if setting == "critical" else self.episodes_full


class RenderOnReplan:
    """The VLA reads the cameras only when it re-plans, so render just then. Rendering is most
    of a step (benchmarks/env_speed.py, ethernet: 10.8 ms rendered vs 0.75 ms unrendered) and
    does not touch the physics, so the episode rows are unchanged."""

    def __init__(self, policy, env):
        self.policy, self.env = policy, env

    def reset(self, seed=None):
        self.policy.reset(seed)

    def act(self, obs):
        return self.policy.act(with_images(self.env, obs) if replans_next(self.policy) else obs)


class PhaseCadence:
    """The base VLA's re-planning cadence by phase: every `approach` steps until the critical-phase
    detector fires, then every `policy.execute_steps` as it was made (RLT's C). Reaching and grasping a part asks for closed
    loop: at 10 steps an open-loop prefix moves the hand further than the jaws' capture radius, and
    even a clone of the operator that sees the exact state rarely hands over (docs/findings.md,
    2026-12-21). Before the handoff the base VLA drives in RLT's episodes too, so this does not
    favour either side. At the handoff it re-plans, as RLT computes its reference there.
    `actor` is what acts (e.g. RenderOnReplan around `policy`)."""

    def __init__(self, actor, policy, env, approach: int):
        self.actor, self.policy, self.env = actor, policy, env
        self.approach, self.critical = approach, policy.execute_steps
        self.was_critical = False

    def reset(self, seed=None):
        self.actor.reset(seed)
        self.was_critical = False

    def act(self, obs):
        critical = bool(self.env.critical_latched)
        self.policy.execute_steps = self.critical if critical else self.approach
        if critical and not self.was_critical:
            self.policy.reset()  # the handoff: a fresh chunk from here (the flow noise runs on)
        self.was_critical = critical
        return self.actor.act(obs)


def base_actor(policy, env, approach_execute_steps: int | None = None):
    """The base VLA `policy` as evaluation runs it in `env`: cameras rendered only at re-plans
    (RenderOnReplan), and with an `approach_execute_steps` other than its own cadence, that
    cadence until the critical-phase detector fires (PhaseCadence)."""
    actor = RenderOnReplan(policy, env)
    if approach_execute_steps not in (None, policy.execute_steps):
        actor = PhaseCadence(actor, policy, env, approach_execute_steps)
    return actor


class _Callback:
    """In-process stand-in for the workers' queue: `put` calls the progress callback."""

    def __init__(self, fn):
        self.put = fn


def _worker(args) -> list[dict]:
    vla_path, task, setting, seeds, execute_steps, approach_execute_steps, noise_scale, labels, done = args
    import torch

    from rlt.vla.checkpoint import load_vla
    from rlt.vla.policy import VLAPolicy

    torch.set_num_threads(1)
    vla = load_vla(vla_path, device="cpu")
    env = make_env(task, setting, image_size=vla.config.image_size, render=False)
    base = VLAPolicy(vla, execute_steps=execute_steps, instruction=env.instruction, noise_scale=noise_scale)
    policy = base_actor(base, env, approach_execute_steps)
    with torch.no_grad():
        rows = evaluate(env, policy, seeds, progress=done.put if done is not None else None, **labels)
    env.close()
    return rows


def evaluate_vla(vla_path: str, task: str, setting: str, n_episodes: int, execute_steps: int = 10,
                 workers: int = 2, method: str = "base", progress: Callable[[dict], None] | None = None,
                 noise_scale: float = 1.0, seed_set: str = "report",
                 approach_execute_steps: int | None = None) -> list[dict]:
    """Per-episode rows of the VLA at `vla_path` on `n_episodes` fixed evaluation seeds;
    `progress(row)` is called as each episode ends (from this process, whichever worker ran it).
    `noise_scale` is the policy's flow-noise temperature (VLAPolicy). `seed_set` "report" gives
    eval_base's seeds (the ones RLT's final round uses too), "tuning" the range no reported number
    uses (for choosing a recipe). `approach_execute_steps` (None: `execute_steps`) is the cadence
    before the critical-phase detector fires (PhaseCadence)."""
    seeds = evaluation_seeds(setting, n_episodes, seed_set)
    labels = {"task": task, "method": method, "setting": setting}
    shards = [seeds[i::workers] for i in range(workers) if seeds[i::workers]]
    if len(shards) <= 1:
        done = _Callback(progress) if progress else None
        parts = [_worker((str(vla_path), task, setting, s, execute_steps, approach_execute_steps, noise_scale, labels, done))
                 for s in shards]
    else:
        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager, ctx.Pool(len(shards)) as pool:
            done = manager.Queue() if progress else None
            jobs = [(str(vla_path), task, setting, s, execute_steps, approach_execute_steps, noise_scale, labels, done)
                    for s in shards]
            result = pool.map_async(_worker, jobs)
            while progress and not result.ready():
                try:
                    progress(done.get(timeout=0.5))
                except queue.Empty:
                    pass
            parts = result.get()
            while progress and not done.empty():
                progress(done.get())
    rows = sorted((r for p in parts for r in p), key=lambda r: r["seed"])
    for i, r in enumerate(rows):
        r["episode"] = i
    return rows
