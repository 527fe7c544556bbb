"""When the simulated operator takes over during online RL (paper Sec. IV "Rollout": a human
"may optionally intervene ... for the duration of the intervention").

The rule, evaluated at every chunk boundary of a *training* episode's RL segment (never in
warmup or evaluation):

    progress p = a privileged per-task scalar, higher is closer to success (metres-like units);
    the operator takes over when
      - no progress: p has not exceeded the best p of this takeover-free stretch by
        `min_progress` for `patience_chunks` consecutive chunks, or
      - going wrong: p fell more than `max_regress` below that best (plug pulled back out,
        tip pushed away from the slot);
    it then drives for `takeover_chunks` chunks (its executed actions replace the reference in
    the stored transitions, see ChunkReplayBuffer.add), within a budget of
    `max_steps_per_episode` operator steps per episode; afterwards progress tracking restarts
    from the state it leaves behind.

This is RLinf's "an expert takes over after 3 chunks without measurable progress" plus a
"clearly failing" trigger, with a per-episode budget so that RL, not the operator, still
collects most of the data. Takeovers are counted per episode (`interventions`, and
`intervention_steps`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class InterventionConfig:
    enabled: bool = True  # False: the operator never takes over (ablations, baselines without HITL)
    patience_chunks: int = 6  # chunks without `min_progress` of progress before a takeover
    min_progress: float = 0.001  # progress (m) that resets the patience counter
    max_regress: float = 0.01  # a drop of progress (m) below the stretch's best this large = going wrong
    takeover_chunks: int = 3  # chunks the operator drives per takeover
    max_steps_per_episode: int = 120  # operator budget per episode: a takeover chunk starts only while
    #   steps are left (a started chunk completes, so the overshoot is < one chunk)

    def __post_init__(self):
        for k in ("patience_chunks", "takeover_chunks"):
            if getattr(self, k) < 1:
                raise ValueError(f"interventions.{k} must be >= 1, got {getattr(self, k)!r}")
        if self.max_steps_per_episode < 0:
            raise ValueError(f"interventions.max_steps_per_episode must be >= 0, got {self.max_steps_per_episode!r}")
        for k in ("min_progress", "max_regress"):
            if not getattr(self, k) > 0:
                raise ValueError(f"interventions.{k} must be > 0, got {getattr(self, k)!r}")


def _lateral(ts: dict, *keys: str) -> float:
    return float(math.sqrt(sum(ts.get(k, 0.0) ** 2 for k in keys)))


def task_progress(task: str, task_state: dict) -> float:
    """Privileged progress of `task` from env.task_state(), higher = closer to success; NaN if the
    task has no progress measure (then only the budgeted no-progress rule never fires)."""
    ts = task_state or {}
    if task in ("ethernet", "charger"):
        # inserting deeper, or centring the tip over the port/slots
        return float(ts.get("tip_depth", math.nan)) - _lateral(ts, "tip_x", "tip_y")
    if task == "zip_tie":
        threaded = float(ts.get("threaded", 0.0))
        return threaded if threaded > 0 else -_lateral(ts, "tip_x", "tip_y", "tip_z")
    if task == "screw":
        if "depth" not in ts:
            return math.nan
        return float(ts["depth"]) - float(ts.get("tip_lateral", 0.0)) - abs(float(ts.get("tip_height", 0.0)))
    return math.nan


class InterventionRule:
    """Per-episode state of the takeover rule; `at_chunk_boundary` says who drives the next chunk."""

    def __init__(self, task: str, config: InterventionConfig):
        self.task, self.cfg = task, config
        self.reset()

    def reset(self) -> None:
        self.best = -math.inf
        self.stale_chunks = 0
        self.takeover_left = 0  # chunks left in the current takeover
        self.num_interventions = 0
        self.steps_used = 0

    @property
    def budget_left(self) -> int:
        return self.cfg.max_steps_per_episode - self.steps_used

    def at_chunk_boundary(self, task_state: dict) -> bool:
        """True if the operator drives the chunk starting now."""
        cfg = self.cfg
        if not cfg.enabled:
            return False
        p = task_progress(self.task, task_state)
        if self.takeover_left > 0:
            self.takeover_left -= 1
            if self.takeover_left > 0 and self.budget_left > 0:
                return True
            self.takeover_left = 0
            self.best, self.stale_chunks = -math.inf, 0  # restart tracking from where it handed back
        if not np.isfinite(p):
            return False
        if p > self.best + cfg.min_progress or self.best == -math.inf:
            self.best, self.stale_chunks = max(p, self.best), 0
            return False
        self.stale_chunks += 1
        if (self.stale_chunks >= cfg.patience_chunks or self.best - p > cfg.max_regress) and self.budget_left > 0:
            self.takeover_left = cfg.takeover_chunks
            self.num_interventions += 1
            return True
        return False

    def count_step(self) -> None:
        """One operator step executed (budget accounting)."""
        self.steps_used += 1
