"""The paper's figures, each a pure function from DataFrames to a matplotlib Figure.

Inputs are the tables of rlt.eval.aggregate: `summary` (aggregate(): one row per task x method x
setting with success_rate / throughput_per_10min and their _lo/_hi 95% bounds), `curves`
(training_curves(): one row per evaluation round, optionally with _lo/_hi bounds over seeds) and
`durations` (one row per successful critical-phase episode: task, source in {teleop, base, rlt},
critical_seconds). Missing methods or tasks are simply not drawn, so the figures grow as methods
land; an empty input gives a figure that says "no data".

Conventions every figure keeps:
  * wherever RLT (or any online method) is compared with the base VLA, the base bar/line is the
    base VLA on the *same evaluation seeds* (summary method "base_paired"); a ratio printed on a
    figure uses that same row, so bars and text always share one base;
  * every bar carries its value as text, so a zero is drawn (a flat mark on the axis) and labelled;
  * an interval that would squash the other methods is clipped at the axis top, with an arrow and
    its true upper end written beside it.
"""

from __future__ import annotations

import math
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

TASK_ORDER = ["ethernet", "charger", "screw", "zip_tie"]
METHOD_LABELS = {
    "base": "Base VLA", "base_paired": "Base VLA (same seeds)", "rlt": "RLT (ours)",
    "hil_serl": "HIL-SERL", "pld": "PLD", "dsrl": "DSRL", "dagger": "DAgger",
    "rlt_no_rl_token": "w/o RL token", "rlt_no_chunk": "w/o chunk", "rlt_no_bc": "w/o BC (beta=0)",
    "rlt_no_pass_through": "w/o pass-through", "teleop": "Teleop demos",
}
BASELINES = ["hil_serl", "pld", "dsrl", "dagger"]
ABLATIONS = ["rlt_no_rl_token", "rlt_no_chunk", "rlt_no_bc", "rlt_no_pass_through"]
# The paper's speed figure: teleop green, RL yellow.
COLORS = {"base": "#7f7f7f", "base_paired": "#7f7f7f", "rlt": "#d62728", "hil_serl": "#1f77b4", "pld": "#9467bd",
          "dsrl": "#2ca02c", "dagger": "#ff7f0e", "rlt_no_rl_token": "#17becf", "rlt_no_chunk": "#8c564b",
          "rlt_no_bc": "#e377c2", "rlt_no_pass_through": "#bcbd22", "teleop": "#2ca02c"}
SPEED_COLORS = {"teleop": "#2ca02c", "base": "#7f7f7f", "rlt": "#e6b800"}
SETTING_TITLES = {"critical": "Critical phase", "full": "Full task"}
# The axis top of a clipped panel: this many times the tallest bar.
CLIP_HEADROOM = 1.35


def label(m: str) -> str:
    """The paper's name of a method key."""
    return METHOD_LABELS.get(m, m)


_label = label  # the tables module's name for it


def tasks_in(df: pd.DataFrame) -> list[str]:
    """Tasks of `df` in the paper's order (unknown tasks last, in order of appearance)."""
    present = list(dict.fromkeys(df["task"])) if len(df) else []
    return [t for t in TASK_ORDER if t in present] + [t for t in present if t not in TASK_ORDER]


_tasks = tasks_in


def _empty(ax, what: str):
    ax.text(0.5, 0.5, f"no data ({what})", ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([]), ax.set_yticks([])


def _rows(summary: pd.DataFrame, task: str, setting: str) -> pd.DataFrame:
    if summary.empty:
        return summary
    return summary[(summary["task"] == task) & (summary["setting"] == setting)].set_index("method")


def base_key(rows: pd.DataFrame) -> str | None:
    """The base row to compare online methods with: the paired one (same seeds) when it exists."""
    return "base_paired" if "base_paired" in rows.index else "base" if "base" in rows.index else None


def ratio_text(value: float, base: float) -> str:
    """`value / base` as the figures and the README print it."""
    if value == 0 and base == 0:
        return "n/a (both 0)"
    if base == 0:
        return "inf (base 0)"
    return f"{value / base:.2f}x"


def _draw_bars(ax, xs, rows: pd.DataFrame, methods: list[str], metric: str, width: float, fmt: str,
               top: float | None, legend_label: str | None = None, hatch: str | None = None):
    """One bar per (x, method) with its 95% CI, its value written on it, a zero drawn as a flat
    mark, and any whisker above `top` clipped there with an arrow and its true end."""
    vals = [float(rows.loc[m, metric]) for m in methods]
    lo = [max(v - float(rows.loc[m, f"{metric}_lo"]), 0.0) for v, m in zip(vals, methods)]
    hi_true = [float(rows.loc[m, f"{metric}_hi"]) for m in methods]
    hi = [(min(h, top) if top is not None else h) - v for h, v in zip(hi_true, vals)]
    colors = [COLORS.get(m, "#444444") for m in methods]
    c = ax.bar(xs, vals, width, yerr=[lo, np.maximum(hi, 0.0)], capsize=3, color=colors, hatch=hatch,
               edgecolor="black" if hatch else None, linewidth=0.5 if hatch else None,
               label=legend_label if legend_label is not None else "_nolegend_")
    c.methods = list(methods)  # which method each bar is (tests read it back)
    ymax = top if top is not None else max([*hi_true, *vals, 1e-9])
    for x, v, h, m, col in zip(xs, vals, hi_true, methods, colors):
        if v == 0:
            ax.plot([x - width / 2, x + width / 2], [0, 0], color=col, lw=3, solid_capstyle="butt", zorder=3)
        # beside the whisker, so the value and the interval never overlap
        ax.text(x + 0.04, min(v, ymax) + 0.015 * ymax, format(v, fmt), ha="left", va="bottom", fontsize=7)
        if top is not None and h > top:
            ax.annotate(f"CI to {h:{fmt}}", xy=(x, top), xytext=(x + width * 0.6, top * 0.93), fontsize=7,
                        ha="left", va="top", arrowprops={"arrowstyle": "->", "lw": 0.8})
    return c


def _paired_bars(ax, summary: pd.DataFrame, setting: str, metric: str, fmt: str, ratio: bool):
    """Per task: the base VLA (on RLT's seeds where RLT ran) and RLT, side by side; with `ratio`,
    RLT / base of those same two rows over each pair."""
    tasks = [t for t in tasks_in(summary) if len(_rows(summary, t, setting))]
    width = 0.38
    legend_done: set[str] = set()
    ticks, ratios = [], []
    for j, task in enumerate(tasks):
        rows = _rows(summary, task, setting)
        bk = base_key(rows)
        name = task.replace("_", " ")
        if "rlt" in rows.index and bk is not None:
            for m, dx in ((bk, -width / 2), ("rlt", width / 2)):
                lab = label(m) if m not in legend_done else None
                legend_done.add(m)
                _draw_bars(ax, [j + dx], rows, [m], metric, width, fmt, None, legend_label=lab)
            ratios.append((j, float(rows.loc[["rlt", bk], f"{metric}_hi"].max()),
                           ratio_text(float(rows.loc["rlt", metric]), float(rows.loc[bk, metric]))))
        elif bk is not None:
            lab = f"{label(bk)}, no RLT run" if "no_rlt" not in legend_done else None
            legend_done.add("no_rlt")
            _draw_bars(ax, [j], rows, [bk], metric, width, fmt, None, legend_label=lab, hatch="//")
            name += "\n(no RLT run)"
        ticks.append(name)
    if ratio and ratios:
        ymax = max(max(r[1] for r in ratios), 1e-9)
        for j, top, text in ratios:
            ax.text(j, max(top, 0.1 * ymax) + 0.05 * ymax, text, ha="center", va="bottom", fontsize=8,
                    fontweight="bold")
    ax.set_xticks(range(len(tasks)), ticks)
    ax.set_xlim(-0.6, len(tasks) - 0.4)
    return tasks


def fig_throughput(summary: pd.DataFrame) -> plt.Figure:
    """Fig. "results_throughput": critical-phase throughput per task, base VLA (same evaluation
    seeds) vs RLT, with the RLT/base ratio of those same two bars over each pair."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    s = summary[summary["setting"] == "critical"] if len(summary) else summary
    if s.empty:
        _empty(ax, "critical-phase summary")
        return fig
    _paired_bars(ax, s, "critical", "throughput_per_10min", ".1f", ratio=True)
    ax.set_ylabel("successes / 10 min (95% CI)")
    ax.set_title("Critical-phase throughput; RLT / base on the same seeds")
    ax.set_ylim(0, ax.get_ylim()[1] * 1.12)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def fig_success(summary: pd.DataFrame) -> plt.Figure:
    """Fig. "results_success": success rate per task, critical phase and full task (the base VLA
    on RLT's seeds; hatched: tasks with no RLT run in that setting, base on all its episodes)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, setting in zip(axes, ("critical", "full")):
        s = summary[summary["setting"] == setting] if len(summary) else summary
        if s.empty:
            _empty(ax, setting)
            continue
        _paired_bars(ax, s, setting, "success_rate", ".2f", ratio=False)
        ax.set_title(SETTING_TITLES[setting])
        ax.set_ylim(0, 1.12)
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_ylabel("success rate (95% CI)")
    fig.tight_layout()
    return fig


def fig_baselines(summary: pd.DataFrame, task: str = "ethernet") -> plt.Figure:
    """Fig. "baseline_comparison": throughput and success of every method on one task, each
    online method's ratio to the base VLA on the same seeds under its throughput bar. The
    throughput axis ends at CLIP_HEADROOM x the tallest bar: a longer interval is clipped there
    and its upper end written beside the arrow."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.9))
    rows = _rows(summary, task, "critical")
    bk = base_key(rows) if len(rows) else None
    methods = [m for m in [bk, *BASELINES, "rlt"] if m is not None and m in rows.index] if len(rows) else []
    if not methods:
        for ax in axes:
            _empty(ax, task)
        return fig
    xs = list(range(len(methods)))
    for ax, metric, ylabel, fmt in zip(axes, ("throughput_per_10min", "success_rate"),
                                       ("successes / 10 min (95% CI)", "success rate (95% CI)"), (".1f", ".2f")):
        if metric == "success_rate":
            top = 1.0
        else:
            top = CLIP_HEADROOM * max(max(float(rows.loc[m, metric]) for m in methods), 1e-9)
        _draw_bars(ax, xs, rows, methods, metric, 0.7, fmt, top)
        names = [label(m).replace(" (", "\n(") for m in methods]
        if metric == "throughput_per_10min" and bk is not None:
            b = float(rows.loc[bk, metric])
            names = [n if m == bk else f"{n}\n{ratio_text(float(rows.loc[m, metric]), b)}"
                     for n, m in zip(names, methods)]
        ax.set_xticks(xs, names, rotation=0, fontsize=7.5)
        ax.set_ylim(0, top * 1.12)
        ax.set_ylabel(ylabel)
    axes[0].set_title(f"{task}: critical-phase throughput (x: vs {label(bk)})", fontsize=10)
    axes[1].set_title(f"{task}: critical-phase success", fontsize=10)
    fig.tight_layout()
    return fig


def _curve_panel(ax, curves: pd.DataFrame, summary: pd.DataFrame, task: str, setting: str, metric: str,
                 methods: list[str] | None) -> bool:
    """Each method a series (mean over seeds, 95% band over seeds where there are several) and
    the base VLA on the same seeds as a dashed line; False if there is nothing to draw."""
    c = curves[(curves["task"] == task) & (curves["setting"] == setting)] if len(curves) else curves
    present = list(dict.fromkeys(c["method"])) if len(c) else []
    order = methods if methods is not None else ["rlt", *ABLATIONS, *BASELINES]
    order = [m for m in order if m in present] + ([m for m in present if m not in order] if methods is None else [])
    drawn = False
    for m in order:
        g = c[c["method"] == m].sort_values("data_minutes")
        if g.empty:
            continue
        seeds = int(g["seeds"].max())
        ax.plot(g["data_minutes"], g[metric], marker="o", ms=3, label=f"{label(m)} ({seeds} seed{'s' * (seeds > 1)})",
                color=COLORS.get(m), lw=2.2 if m == "rlt" else 1.3, zorder=3 if m == "rlt" else 2)
        if f"{metric}_lo" in g.columns and seeds > 1 and g[f"{metric}_lo"].notna().all():
            ax.fill_between(g["data_minutes"], g[f"{metric}_lo"], g[f"{metric}_hi"], color=COLORS.get(m), alpha=0.12,
                            lw=0)
        drawn = True
    rows = _rows(summary, task, setting) if len(summary) else summary
    bk = base_key(rows) if len(rows) else None
    if bk is not None:
        ax.axhline(float(rows.loc[bk, metric]), ls="--", color=COLORS["base"], label=label(bk))
        drawn = True
    return drawn


def _curve_fig(curves: pd.DataFrame, summary: pd.DataFrame, metric: str, ylabel: str, title: str,
               task: str, methods: list[str]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8.5, 3.8))
    if not _curve_panel(ax, curves, summary, task, "critical", metric, methods):
        _empty(ax, task)
        return fig
    ax.set_xlabel("minutes of critical-phase data (warmup included)")
    ax.set_ylabel(ylabel)
    if metric == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    else:
        ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def fig_ablation_throughput(curves: pd.DataFrame, summary: pd.DataFrame, task: str = "ethernet") -> plt.Figure:
    """Fig. "ablation_throughput": throughput at evaluation rounds vs minutes of data, RLT and its ablations."""
    return _curve_fig(curves, summary, "throughput_per_10min", "successes / 10 min",
                      f"{task}: throughput during training", task, ["rlt", *ABLATIONS])


def fig_success_training(curves: pd.DataFrame, summary: pd.DataFrame, task: str = "ethernet") -> plt.Figure:
    """The paper's "Success rate evaluation during training for the Ethernet task": success at
    evaluation rounds, RLT and its ablations."""
    return _curve_fig(curves, summary, "success_rate", "success rate", f"{task}: success during training", task,
                      ["rlt", *ABLATIONS])


def fig_learning_curves(curves: pd.DataFrame, summary: pd.DataFrame, metric: str = "success_rate") -> plt.Figure:
    """Per-task learning curves: one panel per task (a second row for the full-task setting where
    a run trained there), each method a series, the base VLA on the same seeds dashed."""
    settings = [s for s in ("critical", "full") if len(curves) and (curves["setting"] == s).any()]
    tasks = tasks_in(curves) if len(curves) else []
    if not tasks:
        fig, ax = plt.subplots(figsize=(6, 3))
        _empty(ax, "learning curves")
        return fig
    fig, axes = plt.subplots(len(settings), len(tasks), figsize=(3.6 * len(tasks), 3.1 * len(settings)),
                             squeeze=False, sharey=metric == "success_rate")
    ylabel = "success rate" if metric == "success_rate" else "successes / 10 min"
    for i, setting in enumerate(settings):
        for j, task in enumerate(tasks):
            ax = axes[i, j]
            if not _curve_panel(ax, curves, summary, task, setting, metric, None) or \
                    not ((curves["task"] == task) & (curves["setting"] == setting)).any():
                ax.text(0.5, 0.5, f"no {setting} runs", ha="center", va="center", transform=ax.transAxes, fontsize=8)
            ax.set_title(f"{task.replace('_', ' ')} ({setting})", fontsize=9)
            if i == len(settings) - 1:
                ax.set_xlabel("minutes of critical-phase data", fontsize=8)
        axes[i, 0].set_ylabel(ylabel)
    for ax in axes.flat:
        ax.set_ylim(*((-0.02, 1.02) if metric == "success_rate" else (0, max(ax.get_ylim()[1], 1.0))))
    # one legend for all panels: a method keeps its colour everywhere (seed counts may differ by task)
    seen: dict[str, object] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(re.sub(r" \(\d+ seeds?\)$", "", lab), h)
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=min(len(seen), 6), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06 + 0.03 * (len(seen) > 6), 1, 1))
    return fig


def _speed_panel(ax, durations: pd.DataFrame, task: str, teleop_stats: dict | None, legend_below: bool = False) -> bool:
    d = durations[durations["task"] == task] if len(durations) else durations
    data = {s: d.loc[d["source"] == s, "critical_seconds"].to_numpy(float) for s in ("teleop", "base", "rlt")}
    if not any(len(v) for v in data.values()) and not teleop_stats:
        return False
    allv = np.concatenate([v for v in data.values() if len(v)] or [np.zeros(1)])
    hi = max(float(allv.max()), float((teleop_stats or {}).get("median_critical_seconds") or 0.0), 1.0)
    bins = np.linspace(0.0, math.ceil(hi * 2) / 2, max(8, min(40, int(math.ceil(hi * 2)) + 1)))
    names = {"teleop": "Teleop demos", "base": "Base VLA", "rlt": "RLT (ours)"}
    for s in ("teleop", "base", "rlt"):
        v = data[s]
        if not len(v):
            continue
        col = SPEED_COLORS[s]
        ax.hist(v, bins=bins, color=col, alpha=0.35, label=f"{names[s]} (n={len(v)}, median {np.median(v):.2f} s)")
        ax.hist(v, bins=bins, color=col, histtype="step", lw=1.6)
        ax.axvline(float(np.median(v)), color=col, ls="--", lw=1.2)
    if not len(data["teleop"]) and teleop_stats and teleop_stats.get("median_critical_seconds") is not None:
        ax.axvline(float(teleop_stats["median_critical_seconds"]), color=SPEED_COLORS["teleop"], ls=":", lw=2,
                   label=f"Teleop median {teleop_stats['median_critical_seconds']:.2f} s "
                         f"({teleop_stats.get('episodes', '?')} episodes)")
    if len(data["teleop"]) and len(data["rlt"]):
        faster = float(np.mean(data["rlt"] < data["teleop"].min()))
        ax.text(0.98, 0.55, f"{faster:.0%} of RLT successes faster\nthan every teleop demo", transform=ax.transAxes,
                ha="right", va="top", fontsize=7)
    ax.set_xlabel("critical-phase seconds (successful episodes)")
    ax.set_ylabel("episodes")
    if legend_below:
        ax.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.22), frameon=False)
    else:
        ax.legend(fontsize=7)
    return True


def fig_speed(durations: pd.DataFrame, teleop_stats: dict | None = None, task: str = "ethernet") -> plt.Figure:
    """Fig. "speed": the distribution of critical-phase durations on one task (the paper's is
    Ethernet) for the teleoperator's demos, the base VLA and RLT, as overlaid histograms with
    dashed medians. `teleop_stats` (the generate_demos report of `task`) gives the teleop median
    when the per-episode demo durations are not available."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    if not _speed_panel(ax, durations, task, teleop_stats):
        _empty(ax, f"{task} durations")
        return fig
    ax.set_title(f"Speed on {task}: critical-phase duration of successes")
    fig.tight_layout()
    return fig


def fig_speed_by_task(durations: pd.DataFrame, teleop_stats: dict | None = None) -> plt.Figure:
    """fig_speed's histograms for every task, one panel each."""
    teleop_stats = teleop_stats or {}
    tasks = [t for t in TASK_ORDER if (len(durations) and (durations["task"] == t).any()) or t in teleop_stats]
    tasks += [t for t in (tasks_in(durations) if len(durations) else []) if t not in tasks]
    fig, axes = plt.subplots(1, max(len(tasks), 1), figsize=(4.2 * max(len(tasks), 1), 4.4), squeeze=False)
    if not tasks:
        _empty(axes[0, 0], "durations")
        return fig
    for ax, task in zip(axes[0], tasks):
        if not _speed_panel(ax, durations, task, teleop_stats.get(task), legend_below=True):
            _empty(ax, task)
        ax.set_title(task.replace("_", " "))
    fig.tight_layout()
    return fig


def fig_tasks(stills: dict[str, dict[str, np.ndarray]], instructions: dict[str, str] | None = None) -> plt.Figure:
    """The tasks (paper Fig. tasks): one row per task, its cameras at the critical-phase reset."""
    tasks = [t for t in TASK_ORDER if t in stills] + [t for t in stills if t not in TASK_ORDER]
    cams = list(next(iter(stills.values())).keys()) if stills else []
    fig, axes = plt.subplots(max(len(tasks), 1), max(len(cams), 1), figsize=(2.6 * max(len(cams), 1),
                             2.6 * max(len(tasks), 1)), squeeze=False)
    if not tasks:
        _empty(axes[0, 0], "task stills")
        return fig
    for i, task in enumerate(tasks):
        for j, cam in enumerate(cams):
            ax = axes[i, j]
            ax.imshow(stills[task][cam])
            ax.set_xticks([]), ax.set_yticks([])
            if i == 0:
                ax.set_title(cam.replace("_", " "), fontsize=9)
        text = task.replace("_", " ")
        if instructions and instructions.get(task):
            text += f'\n"{instructions[task]}"'
        axes[i, 0].set_ylabel(text, fontsize=8)
    fig.tight_layout()
    return fig


def fig_autonomy(reports: dict[str, dict]) -> plt.Figure:
    """The learned handoff and reward on held-out episodes (issue 21), one column per task, from the
    train_autonomy stage's reports/autonomy/<task>.json: top, the handoff's timing error against the
    privileged detector (control steps, negative = early) per held-out full-task episode; bottom,
    the reward's frame-level precision and recall against the floors its check applies (dashed).
    Each panel's title carries its check's verdict."""
    tasks = [t for t in TASK_ORDER if t in reports] + [t for t in reports if t not in TASK_ORDER]
    fig, axes = plt.subplots(2, max(1, len(tasks)), figsize=(3.6 * max(1, len(tasks)), 5.6), squeeze=False)
    if not tasks:
        for ax in axes[:, 0]:
            _empty(ax, "no reports/autonomy/<task>.json")
        return fig
    for i, task in enumerate(tasks):
        r, top, bottom = reports[task], axes[0, i], axes[1, i]
        verdict = {k: "ok" if v == "ok" else "refused" for k, v in r["checks"].items()}
        h = r["handoff"]["all"]
        err = [row["error_steps"] for row in r["handoff"]["rows"] if row["error_steps"] is not None]
        if err:
            top.hist(err, bins=min(20, max(5, len(set(err)))), color="#1f77b4", edgecolor="white")
            top.axvline(0, color="black", lw=0.8)
            top.axvline(float(np.median(err)), color="#d62728", ls="--", lw=1, label=f"median {np.median(err):g}")
            top.legend(fontsize=7)
        else:
            _empty(top, "no timing error")
        never = h["episodes"] - h["fired"]
        top.set_title(f"{task.replace('_', ' ')}: handoff ({verdict['handoff']})\n{h['episodes']} held-out episodes, "
                      f"{never} never fired", fontsize=8)
        top.set_xlabel("fire step - detector step (control steps)", fontsize=8)
        top.set_ylabel("episodes", fontsize=8)
        w, cfg = r["reward"]["all"], r["reward_config"]
        vals = [w["precision"] or 0.0, w["recall"] or 0.0]
        floors = [cfg["min_precision"], cfg["min_recall"]]
        bars = bottom.bar([0, 1], vals, 0.6, color=["#2ca02c", "#9467bd"])
        bars.values = vals  # tests read them back
        for x, v, f in zip((0, 1), vals, floors):
            bottom.plot([x - 0.4, x + 0.4], [f, f], color="black", ls="--", lw=1)
            bottom.text(x, max(v - 0.03, 0.02), f"{v:.2f}", ha="center", va="top" if v > 0.05 else "bottom",
                        fontsize=8, color="white" if v > 0.05 else "black")
            bottom.text(x - 0.38, f + 0.01, f"floor {f:g}", ha="left", va="bottom", fontsize=6)
        bottom.set_xticks([0, 1], ["precision", "recall"])
        bottom.set_ylim(0, 1.1)
        premature = (f"\nbefore the true success in {w['premature_success_episodes']} of {w['successful_episodes']} "
                     "successful" if "premature_success_episodes" in w else "")
        bottom.set_title(f"reward ({verdict['reward']}): {w['fp']} false / {w['tp']} true success frames\n"
                         f"fires in {w['false_success_episodes']} of {w['failed_episodes']} failed episodes"
                         f"{premature}", fontsize=7)
    fig.tight_layout()
    return fig


FIGURES = {
    "results_throughput": lambda t: fig_throughput(t["summary"]),
    "results_success": lambda t: fig_success(t["summary"]),
    "baseline_comparison": lambda t: fig_baselines(t["summary"]),
    "ablation_throughput": lambda t: fig_ablation_throughput(t["curves"], t["summary"]),
    "success_during_training": lambda t: fig_success_training(t["curves"], t["summary"]),
    "learning_curves_success": lambda t: fig_learning_curves(t["curves"], t["summary"], "success_rate"),
    "learning_curves_throughput": lambda t: fig_learning_curves(t["curves"], t["summary"], "throughput_per_10min"),
    "speed": lambda t: fig_speed(t["durations"], (t.get("teleop_stats") or {}).get("ethernet")),
    "speed_by_task": lambda t: fig_speed_by_task(t["durations"], t.get("teleop_stats")),
}
