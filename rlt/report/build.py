"""The report stage's work as a library function: read the evaluate stage's tables, draw every
figure (rlt.report.figures), write reports/README.md (rlt.report.readme).

    build_report(metrics_dir, report_dir, demos_dir=..., demos_report_dir=...)

Inputs: <metrics_dir>/summary.json (every table cell), episodes.parquet (the speed figure's
per-episode durations), curves.csv (the learning curves), base_vla.json (where the base VLA's
episodes end; a metrics dir from before it existed gets a line saying so); the teleoperator's per-episode
critical-phase durations from <demos_dir>/<task>/meta/episodes.jsonl when the demos are there,
else only the teleop medians of <demos_report_dir>/<task>.json (the generate_demos reports); the
train_autonomy stage's <report_dir>/autonomy/<task>.json when there (figure autonomy.png).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from rlt.report.figures import FIGURES, fig_autonomy
from rlt.report.readme import render_readme

REQUIRED = ("summary.json", "episodes.parquet", "curves.csv")


def summary_from_json(nested: dict) -> pd.DataFrame:
    """summary.json ({task: {setting: {method: row}}}) back to the summary table (None -> NaN)."""
    rows = [{"task": t, "setting": s, "method": m, **r} for t, by_s in nested.items() for s, by_m in by_s.items()
            for m, r in by_m.items()]
    return pd.DataFrame(rows).astype({"seeds": int, "episodes": int}) if rows else pd.DataFrame(
        columns=["task", "setting", "method"])


def teleop_durations(demos_dir: Path | str) -> pd.DataFrame:
    """Critical-phase seconds of the teleoperator's successful critical-phase demos, per task."""
    rows = []
    for meta in sorted(Path(demos_dir).glob("*/meta/episodes.jsonl")):
        task = meta.parent.parent.name
        for line in meta.read_text().splitlines():
            e = json.loads(line)
            if e.get("setting") == "critical" and e.get("success"):
                rows.append({"task": task, "source": "teleop", "critical_seconds": float(e["critical_seconds"])})
    return pd.DataFrame(rows, columns=["task", "source", "critical_seconds"])


def policy_durations(episodes: pd.DataFrame) -> pd.DataFrame:
    """Critical-phase seconds of successful critical-setting evaluation episodes, base and RLT
    (the base VLA on all its evaluation episodes: a distribution, not a paired ratio)."""
    e = episodes[(episodes["setting"] == "critical") & episodes["success"] & episodes["method"].isin(["base", "rlt"])]
    return pd.DataFrame({"task": e["task"], "source": e["method"], "critical_seconds": e["seconds"]})


def teleop_stats(demos_report_dir: Path | str) -> dict[str, dict]:
    """Per task, the teleop statistics of the critical-phase setting (generate_demos reports)."""
    out = {}
    for p in sorted(Path(demos_report_dir).glob("*.json")):
        d = json.loads(p.read_text())
        crit = d.get("settings", {}).get("critical") if isinstance(d.get("settings"), dict) else None
        if "task" in d and crit:
            out[d["task"]] = crit
    return out


def load_tables(metrics_dir: Path | str, demos_dir: Path | str, demos_report_dir: Path | str) -> dict:
    """The figures' inputs (FIGURES' `t`): summary, curves, durations, teleop_stats."""
    m = Path(metrics_dir)
    missing = [str(m / f) for f in REQUIRED if not (m / f).exists()]
    if missing:
        raise FileNotFoundError(f"missing input {', '.join(missing)} (run the evaluate stage first: dvc repro evaluate)")
    episodes = pd.read_parquet(m / "episodes.parquet")
    base_vla = json.loads((m / "base_vla.json").read_text()) if (m / "base_vla.json").exists() else None
    return {"summary": summary_from_json(json.loads((m / "summary.json").read_text())),
            "base_vla": base_vla,
            "curves": pd.read_csv(m / "curves.csv"),
            "durations": pd.concat([teleop_durations(demos_dir), policy_durations(episodes)], ignore_index=True),
            "teleop_stats": teleop_stats(demos_report_dir)}


def _atomic_savefig(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def build_report(metrics_dir: Path | str = "reports/metrics", report_dir: Path | str = "reports", *,
                 demos_dir: Path | str = "data/demos", demos_report_dir: Path | str = "reports/demos",
                 autonomy_dir: Path | str | None = None, note: str | None = None, log=print) -> list[Path]:
    """Write <report_dir>/figures/<name>.png for every figure and <report_dir>/README.md;
    returns the paths written. `note` is printed at the top of the README (e.g. which version
    of the tasks these results come from). Where <autonomy_dir> (default <report_dir>/autonomy)
    holds train_autonomy reports, also figures/autonomy.png."""
    import matplotlib.pyplot as plt

    tables = load_tables(metrics_dir, demos_dir, demos_report_dir)
    report = Path(report_dir)
    fig_dir = report / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = dict(FIGURES)
    autonomy = {p.stem: json.loads(p.read_text())
                for p in sorted(Path(report / "autonomy" if autonomy_dir is None else autonomy_dir).glob("*.json"))}
    if autonomy:
        figures["autonomy"] = lambda t: fig_autonomy(autonomy)
    written = []
    for name, make in figures.items():
        fig = make(tables)
        _atomic_savefig(fig, fig_dir / f"{name}.png")
        plt.close(fig)
        written.append(fig_dir / f"{name}.png")
        log(f"report: {fig_dir / name}.png")
    s = tables["summary"]
    notes = [f"- {r.task} / {r.method}: {r.seeds} seed(s), {r.episodes} final evaluation episodes ({r.setting})"
             for r in s.sort_values(["task", "method", "setting"]).itertuples()
             if r.method not in ("base", "base_paired")]
    text = render_readme(s, report, fig_dir, report / "videos", notes, tasks_dir=report / "tasks", note=note,
                         base_vla=tables["base_vla"],
                         teleop_per_episode=bool((tables["durations"]["source"] == "teleop").any()))
    tmp = report / ".README.md.tmp"
    tmp.write_text(text)
    os.replace(tmp, report / "README.md")
    written.append(report / "README.md")
    log(f"report: {report / 'README.md'}")
    return written
