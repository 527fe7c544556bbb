"""Aggregate metrics over per-episode rows (paper Sec. V-B).

throughput_per_10min = successes per 10 minutes of robot time, robot time being the summed
duration of the evaluated episodes (resets excluded, as in the paper).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

EPISODE_COLUMNS = ("task", "method", "seed", "setting", "episode", "success", "steps", "seconds", "interventions")


def throughput_per_10min(success, seconds) -> float:
    """Successful completions per 600 s of robot time."""
    total = float(np.sum(seconds))
    return 600.0 * float(np.sum(success)) / total if total > 0 else 0.0


def summarize(df: pd.DataFrame, by=("task", "method", "setting")) -> pd.DataFrame:
    """Success rate, throughput and mean steps (all episodes and successful ones) per group."""
    missing = [c for c in (*by, "success", "steps", "seconds") if c not in df.columns]
    if missing:
        raise ValueError(f"episode table is missing columns {missing}")
    rows = []
    for key, g in df.groupby(list(by), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        succ = g["success"].astype(bool)
        rows.append({
            **dict(zip(by, key)),
            "episodes": len(g),
            "success_rate": float(succ.mean()),
            "throughput_per_10min": throughput_per_10min(succ, g["seconds"]),
            "mean_steps": float(g["steps"].mean()),
            "mean_success_seconds": float(g.loc[succ, "seconds"].mean()) if succ.any() else float("nan"),
        })
    return pd.DataFrame(rows)


def episode_ends(df: pd.DataFrame, by=("setting",)) -> dict:
    """Where and how episodes end, per group: counts of each outcome ("success", "timeout" or a
    failure's name), of the furthest phase reached (approach, grasp, transport, critical), and
    the share of episodes in which the critical-phase detector handed over."""
    missing = [c for c in (*by, "outcome", "furthest_phase", "handed_over") if c not in df.columns]
    if missing:
        raise ValueError(f"episode table is missing columns {missing} (rows from rlt.eval.rollout)")
    out = {}
    for key, g in df.groupby(list(by), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        out["/".join(map(str, key))] = {
            "outcomes": {k: int(v) for k, v in g["outcome"].value_counts().sort_index().items()},
            "furthest_phase": {k: int(v) for k, v in g["furthest_phase"].value_counts().sort_index().items()},
            "handover_rate": float(g["handed_over"].astype(bool).mean()),
        }
    return out
