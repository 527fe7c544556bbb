"""Collect every method's evaluation episodes into one table and aggregate it with 95% CIs.

Sources (all on the same fixed evaluation seeds, `rlt.eval.rollout.eval_seeds`):
  * the base VLA:  reports/base/<task>/episodes.parquet (eval_base; one policy, seed 0);
  * online runs:   <runs_root>/<method...>/<task>/<seed>/eval.parquet; the *final* evaluation
                   round of each run (its largest `train_episode`) is that run's result, the
                   earlier rounds are its training curve.

Aggregation: per (task, method, setting) the success rate and throughput (successes per 10 min
of robot time) of each seed, then the mean over seeds with a Student-t 95% interval (clipped to
the metric's range: [0, 1] for success, >= 0 for throughput). A method
with a single seed (the base VLA) gets a percentile-bootstrap interval over its episodes instead
(`ci_over` says which), so every row has an interval and none is pretended to be over seeds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from rlt.eval.metrics import throughput_per_10min

# Columns of the unified per-episode table (`collect_final_episodes`).
EPISODE_COLUMNS = ["task", "method", "seed", "setting", "episode", "env_seed", "success", "failure", "steps",
                   "seconds", "critical_seconds", "interventions"]
# Two-sided 97.5% Student-t quantiles, df = 1..30 (no scipy here); beyond 30 the normal 1.96.
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042]
BOOTSTRAP_RESAMPLES = 2000


def t_quantile_975(df: int) -> float:
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    return _T975[df - 1] if df <= len(_T975) else 1.96


def mean_ci95(values) -> tuple[float, float, float]:
    """(mean, low, high): Student-t 95% interval of the mean; a single value has no interval
    (low = high = the value)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    if v.size == 1:
        return m, m, m
    half = t_quantile_975(v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return m, m - half, m + half


def bootstrap_ci95(success, seconds, seed: int = 0) -> dict[str, tuple[float, float]]:
    """Percentile-bootstrap 95% intervals over episodes for success rate and throughput."""
    s, t = np.asarray(success, dtype=float), np.asarray(seconds, dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(s), size=(BOOTSTRAP_RESAMPLES, len(s)))
    sr = s[idx].mean(1)
    tp = 600.0 * s[idx].sum(1) / np.maximum(t[idx].sum(1), 1e-9)
    return {"success_rate": (float(np.percentile(sr, 2.5)), float(np.percentile(sr, 97.5))),
            "throughput_per_10min": (float(np.percentile(tp, 2.5)), float(np.percentile(tp, 97.5)))}


# --- collecting --------------------------------------------------------------------------------


def load_base_episodes(base_dir: Path | str) -> pd.DataFrame:
    """eval_base rows of every task under `base_dir` in the unified schema (policy seed 0)."""
    frames = []
    for p in sorted(Path(base_dir).glob("*/episodes.parquet")):
        df = pd.read_parquet(p)
        df = df.rename(columns={"seed": "env_seed"})
        df["seed"] = 0
        frames.append(df)
    return _unify(pd.concat(frames, ignore_index=True)) if frames else pd.DataFrame(columns=EPISODE_COLUMNS)


def base_vla_ends(base_dir: Path | str) -> dict:
    """Per task, where the base VLA's eval_base episodes end (its metrics.json): for each setting
    the episodes, success rate, cadences and `rlt.eval.metrics.episode_ends` (outcomes, furthest
    phase, hand-over rate), and the critical phase again at `critical_by_cadence`'s other cadences.
    What the report's base-VLA table shows: upstream of RL, whether the base reaches and finishes
    the critical phase. Tasks without a metrics.json are left out."""
    out = {}
    for p in sorted(Path(base_dir).glob("*/metrics.json")):
        m = json.loads(p.read_text())
        task = m.get("task", p.parent.name)
        if "episode_ends" not in m:
            raise MissingResultsError(f"{p.as_posix()} has no episode_ends (written by an older eval_base: run it again)")
        ends = m["episode_ends"]
        rows = {setting: {"episodes": r["episodes"], "success_rate": r["success_rate"],
                          "execute_steps": m.get("execute_steps"),
                          "approach_execute_steps": m.get("approach_execute_steps", m.get("execute_steps")),
                          **ends.get(setting, {})}
                for setting, r in m.get("settings", {}).items()}
        rows["critical_by_cadence"] = {
            c: {"episodes": r["episodes"], "success_rate": r["success_rate"], **r["ends"]}
            for c, r in m.get("critical_by_cadence", {}).items()}
        out[task] = rows
    return out


def run_eval_files(runs_root: Path | str) -> list[Path]:
    return sorted(Path(runs_root).glob("**/eval.parquet"))


def finished(eval_file: Path) -> bool:
    """A run is finished when its metrics.json (written with eval.parquet at every checkpoint)
    says `done`. Until then it is still training, or was killed: its last round is not its
    result, so it is left out. A run without metrics.json never got as far as a checkpoint."""
    m = eval_file.parent / "metrics.json"
    if not m.exists():
        return False
    try:
        return bool(json.loads(m.read_text()).get("done", False))
    except json.JSONDecodeError:
        return False


@dataclass
class RunScan:
    """The online runs found under some roots: finished ones are results, the others are not."""

    finished: list[Path] = field(default_factory=list)  # run folders whose metrics.json says done
    unfinished: list[Path] = field(default_factory=list)  # still training, killed, or never checkpointed

    def describe_unfinished(self) -> str:
        return ", ".join(p.as_posix() for p in self.unfinished)


def scan_runs(runs_roots: list[Path | str]) -> RunScan:
    """Every run folder (<root>/<method...>/<task>/<seed>/eval.parquet) under `runs_roots`,
    split into finished and unfinished runs; missing roots are skipped."""
    scan = RunScan()
    for root in runs_roots:
        if not Path(root).is_dir():
            continue
        for p in run_eval_files(root):
            (scan.finished if finished(p) else scan.unfinished).append(p.parent)
    return scan


def load_eval_rounds(runs_root: Path | str) -> pd.DataFrame:
    """Every evaluation round of every finished online run under `runs_root` (the training curves)."""
    frames = [pd.read_parquet(p / "eval.parquet") for p in scan_runs([runs_root]).finished]
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def final_rounds(rounds: pd.DataFrame) -> pd.DataFrame:
    """Rows of each run's last evaluation round (largest train_episode per task/method/seed/setting)."""
    if rounds.empty:
        return rounds
    last = rounds.groupby(["task", "method", "seed", "setting"])["train_episode"].transform("max")
    return rounds[rounds["train_episode"] == last]


def collect_final_episodes(base_dir: Path | str, runs_roots: list[Path | str],
                           rounds: list[pd.DataFrame] | None = None) -> pd.DataFrame:
    """One per-episode table: base VLA + the final evaluation round of every online run
    (`rounds`: load_eval_rounds of each root, when the caller has read them already)."""
    parts = [load_base_episodes(base_dir)]
    for r in rounds if rounds is not None else [load_eval_rounds(root) for root in runs_roots]:
        fr = final_rounds(r)
        if len(fr):
            parts.append(_unify(fr))
    parts = [p for p in parts if len(p)]
    if not parts:
        return pd.DataFrame(columns=EPISODE_COLUMNS)
    df = pd.concat(parts, ignore_index=True)
    return df.sort_values(["task", "method", "setting", "seed", "episode"], kind="stable").reset_index(drop=True)


def _unify(df: pd.DataFrame) -> pd.DataFrame:
    missing = [c for c in EPISODE_COLUMNS if c not in df.columns and c not in ("env_seed", "critical_seconds",
                                                                              "interventions", "failure")]
    if missing:
        raise ValueError(f"evaluation rows lack columns {missing}")
    out = df.copy()
    for c, default in (("env_seed", -1), ("critical_seconds", math.nan), ("interventions", 0), ("failure", False)):
        if c not in out.columns:
            out[c] = default
    out = out[EPISODE_COLUMNS]
    out["success"] = out["success"].astype(bool)
    return out


# --- aggregating -------------------------------------------------------------------------------


def per_seed(df: pd.DataFrame) -> pd.DataFrame:
    """Success rate and throughput per (task, method, setting, seed)."""
    rows = []
    for (task, method, setting, seed), g in df.groupby(["task", "method", "setting", "seed"], sort=True):
        rows.append({"task": task, "method": method, "setting": setting, "seed": seed, "episodes": len(g),
                     "success_rate": float(g["success"].mean()),
                     "throughput_per_10min": throughput_per_10min(g["success"], g["seconds"]),
                     "mean_success_seconds": float(g.loc[g["success"], "seconds"].mean()) if g["success"].any() else math.nan})
    return pd.DataFrame(rows)


def aggregate(df: pd.DataFrame) -> pd.DataFrame:
    """Mean and 95% CI of success rate and throughput per (task, method, setting)."""
    seeds = per_seed(df)
    rows = []
    for (task, method, setting), g in seeds.groupby(["task", "method", "setting"], sort=True):
        row = {"task": task, "method": method, "setting": setting, "seeds": len(g), "episodes": int(g["episodes"].sum())}
        if len(g) >= 2:
            row["ci_over"] = "seeds"
            for k in ("success_rate", "throughput_per_10min"):
                row[k], row[f"{k}_lo"], row[f"{k}_hi"] = mean_ci95(g[k])
        else:
            row["ci_over"] = "episodes"
            ep = df[(df.task == task) & (df.method == method) & (df.setting == setting)]
            ci = bootstrap_ci95(ep["success"], ep["seconds"])
            for k in ("success_rate", "throughput_per_10min"):
                row[k] = float(g[k].iloc[0])
                row[f"{k}_lo"], row[f"{k}_hi"] = ci[k]
        # A t interval over 3 seeds can reach past the metric's range: clip it there.
        row["success_rate_lo"], row["success_rate_hi"] = max(row["success_rate_lo"], 0.0), min(row["success_rate_hi"], 1.0)
        row["throughput_per_10min_lo"] = max(row["throughput_per_10min_lo"], 0.0)
        row["mean_success_seconds"] = float(np.nanmean(g["mean_success_seconds"])) if g["mean_success_seconds"].notna().any() else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def paired_base(df: pd.DataFrame) -> pd.DataFrame:
    """The base VLA restricted, per task and setting, to the env seeds the online runs were
    evaluated on (their final rounds use eval_base's first seeds), as method "base_paired"."""
    base = df[df["method"] == "base"]
    other = df[df["method"] != "base"]
    parts = []
    for (task, setting), g in base.groupby(["task", "setting"]):
        used = set(other[(other.task == task) & (other.setting == setting)]["env_seed"])
        if used:
            p = g[g["env_seed"].isin(used)].copy()
            p["method"] = "base_paired"
            parts.append(p)
    return pd.concat(parts, ignore_index=True) if parts else df.iloc[0:0]


def training_curves(rounds: pd.DataFrame) -> pd.DataFrame:
    """Per (task, method, setting, train_episode): minutes of critical-phase data so far and the
    success rate / throughput of that evaluation round, mean over seeds with a Student-t 95%
    interval over seeds (clipped to the metric's range; lo = hi = mean with one seed) and the
    seed count."""
    cols = ["task", "method", "setting", "train_episode", "data_minutes", "success_rate", "success_rate_lo",
            "success_rate_hi", "throughput_per_10min", "throughput_per_10min_lo", "throughput_per_10min_hi", "seeds"]
    if rounds.empty:
        return pd.DataFrame(columns=cols)
    per = []
    for (task, method, setting, seed, ep), g in rounds.groupby(["task", "method", "setting", "seed", "train_episode"]):
        per.append({"task": task, "method": method, "setting": setting, "seed": seed, "train_episode": ep,
                    "data_minutes": float(g["cum_critical_seconds"].iloc[0]) / 60.0,
                    "success_rate": float(g["success"].mean()),
                    "throughput_per_10min": throughput_per_10min(g["success"], g["seconds"])})
    rows = []
    for key, g in pd.DataFrame(per).groupby(["task", "method", "setting", "train_episode"]):
        row = dict(zip(["task", "method", "setting", "train_episode"], key))
        row["data_minutes"] = float(g["data_minutes"].mean())
        for k, hi_max in (("success_rate", 1.0), ("throughput_per_10min", math.inf)):
            m, lo, hi = mean_ci95(g[k])
            row[k], row[f"{k}_lo"], row[f"{k}_hi"] = m, max(lo, 0.0), min(hi, hi_max)
        row["seeds"] = int(g["seed"].nunique())
        rows.append(row)
    return pd.DataFrame(rows, columns=cols)


# --- what evaluate writes ----------------------------------------------------------------------


def summary_nested(summary: pd.DataFrame) -> dict:
    """summary.json: {task: {setting: {method: every column of the summary row}}}, NaN -> null.
    The report's tables are rendered from exactly these cells (tests/test_report.py)."""
    nested: dict = {}
    for r in summary.astype(object).where(summary.notna(), None).to_dict("records"):
        nested.setdefault(r.pop("task"), {}).setdefault(r.pop("setting"), {})[r.pop("method")] = r
    return nested


def headline(summary: pd.DataFrame, digits: int = 3) -> dict:
    """The DVC metrics of the pipeline (reports/metrics/headline.json, what `dvc metrics show`
    and `dvc exp show` print): per task and setting, each method's mean success rate and
    throughput per 10 min, rounded; `base` is the base VLA on the seeds the online runs were
    evaluated on (the paired comparison) where there is one, else on all its episodes."""
    out: dict = {}
    for (task, setting), g in summary.groupby(["task", "setting"], sort=True):
        g = g.set_index("method")
        cell = {}
        for method in g.index:
            if method == "base" and "base_paired" in g.index:
                continue
            r = g.loc[method]
            cell["base" if method == "base_paired" else method] = {
                "success": round(float(r["success_rate"]), digits),
                "throughput": round(float(r["throughput_per_10min"]), digits - 2 if digits > 2 else 1)}
        out.setdefault(task, {})[setting] = cell
    return out


class MissingResultsError(ValueError):
    """evaluate has nothing to aggregate: the message names what is missing and how to make it."""


@dataclass
class Evaluation:
    """What the evaluate stage writes (reports/metrics/)."""

    episodes: pd.DataFrame  # one row per evaluation episode, base_paired rows included
    per_seed: pd.DataFrame
    summary: pd.DataFrame
    curves: pd.DataFrame  # every evaluation round of every finished run
    runs: RunScan  # the runs used (finished) and left out (unfinished)
    base_vla: dict = field(default_factory=dict)  # base_vla_ends: where the base's episodes end


def evaluate(base_dir: Path | str, runs_roots: list[Path | str]) -> Evaluation:
    """Gather the base VLA's evaluation and the final evaluation round of every finished online
    run under `runs_roots`, and aggregate them. Unfinished runs are left out (listed in
    `.runs.unfinished`). Raises MissingResultsError when there is no base-VLA evaluation or no
    finished run at all, naming the folders it searched."""
    if not list(Path(base_dir).glob("*/episodes.parquet")):
        raise MissingResultsError(f"no base-VLA evaluation under {Path(base_dir).as_posix()}/<task>/episodes.parquet "
                                  f"(run the eval_base stage first: dvc repro eval_base)")
    scan = scan_runs(runs_roots)
    if not scan.finished:
        searched = ", ".join(f"{Path(r).as_posix()}/<method...>/<task>/<seed>/" for r in runs_roots)
        extra = f"; unfinished (metrics.json not done): {scan.describe_unfinished()}" if scan.unfinished else ""
        raise MissingResultsError(f"no finished online run (eval.parquet + metrics.json with done: true) under "
                                  f"{searched}{extra}. Run train_online, baselines or ablations first "
                                  f"(dvc repro train_online), or `rlt grid`")
    rounds = [r for r in (load_eval_rounds(root) for root in runs_roots if Path(root).is_dir()) if len(r)]
    episodes = collect_final_episodes(base_dir, runs_roots, rounds)
    episodes = pd.concat([episodes, paired_base(episodes)], ignore_index=True)
    curves = training_curves(pd.concat(rounds, ignore_index=True))
    return Evaluation(episodes, per_seed(episodes), aggregate(episodes), curves, scan, base_vla_ends(base_dir))
