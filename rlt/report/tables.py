"""Markdown tables for reports/README.md, from rlt.eval.aggregate's summary table."""

from __future__ import annotations

import math

import pandas as pd

from rlt.report.figures import ABLATIONS, BASELINES, TASK_ORDER, base_key, label, ratio_text


def _ci(r, k: str, fmt: str) -> str:
    v = r[k]
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:{fmt}} [{r[k + '_lo']:{fmt}}, {r[k + '_hi']:{fmt}}]"


def _row(r) -> str:
    secs = r["mean_success_seconds"]
    secs = "-" if secs is None or (isinstance(secs, float) and math.isnan(secs)) else f"{secs:.2f}"
    return (f"| {r['task']} | {r['setting']} | {label(r['method'])} | {r['seeds']} | {r['episodes']} | "
            f"{_ci(r, 'success_rate', '.2f')} | {_ci(r, 'throughput_per_10min', '.1f')} | {secs} | {r['ci_over']} |")


HEADER = ("| task | setting | method | seeds | episodes | success [95% CI] | throughput /10 min [95% CI] | "
          "mean s per success | CI over |\n|---|---|---|---|---|---|---|---|---|")


def _order(summary: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    s = summary[summary["method"].isin(methods)].copy()
    s["_t"] = s["task"].map({t: i for i, t in enumerate(TASK_ORDER)}).fillna(99)
    s["_m"] = s["method"].map({m: i for i, m in enumerate(methods)})
    return s.sort_values(["setting", "_t", "_m"])


def table(summary: pd.DataFrame, methods: list[str], tasks: list[str] | None = None) -> str:
    s = _order(summary, methods)
    if tasks is not None:
        s = s[s["task"].isin(tasks)]
    if s.empty:
        return "_no runs yet_"
    return "\n".join([HEADER, *(_row(r) for _, r in s.iterrows())])


def main_table(summary: pd.DataFrame) -> str:
    return table(summary, ["base", "base_paired", "rlt"])


def baselines_table(summary: pd.DataFrame) -> str:
    return table(summary, ["base", "base_paired", *BASELINES, "rlt"], tasks=["ethernet"])


def ablations_table(summary: pd.DataFrame) -> str:
    return table(summary, ["base", "base_paired", "rlt", *ABLATIONS], tasks=["ethernet"])


def comparisons(summary: pd.DataFrame) -> str:
    """RLT vs the base VLA on the same evaluation seeds, per task and setting, in words (the same
    rows and ratio as the results_throughput figure)."""
    lines = []
    for (task, setting), g in summary.groupby(["task", "setting"]):
        g = g.set_index("method")
        bk = base_key(g)
        if "rlt" not in g.index or bk is None:
            continue
        r, base = g.loc["rlt"], g.loc[bk]
        same = f"on the same {int(base['episodes'])} seeds" if bk == "base_paired" else \
            f"on all {int(base['episodes'])} base episodes"
        lines.append(f"- {task} / {setting}: RLT success {r['success_rate']:.2f} vs base {base['success_rate']:.2f} "
                     f"{same}; throughput {r['throughput_per_10min']:.1f} vs {base['throughput_per_10min']:.1f} per "
                     f"10 min ({ratio_text(r['throughput_per_10min'], base['throughput_per_10min'])}); "
                     f"{int(r['seeds'])} RLT seeds.")
    return "\n".join(lines) if lines else "_no RLT runs yet_"


def _counts(d: dict) -> str:
    """{"timeout": 16, "hand_under_table": 4} -> "16 timeout, 4 hand_under_table" (most first)."""
    return ", ".join(f"{n} {k}" for k, n in sorted(d.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"


BASE_HEADER = ("| task | setting | re-plans every (approach / critical) | episodes | success | handed over | "
               "furthest phase | episode ends |\n|---|---|---|---|---|---|---|---|")


def base_vla_table(base: dict) -> str:
    """Where the base VLA's eval_base episodes end, per task and setting (rlt.eval.aggregate.base_vla_ends):
    success, how often the critical-phase detector handed over, the furthest phase reached and the
    outcomes; the critical phase again at eval_base's other cadences (`also_execute_steps`)."""
    def row(task, setting, cadence, r):
        return (f"| {task} | {setting} | {cadence} | {r['episodes']} | {r['success_rate']:.2f} | "
                f"{r['handover_rate']:.2f} | {_counts(r['furthest_phase'])} | {_counts(r['outcomes'])} |")

    lines = []
    for task in sorted(base, key=lambda t: (TASK_ORDER.index(t) if t in TASK_ORDER else 99, t)):
        rows = base[task]
        if "critical" in rows:
            lines.append(row(task, "critical", f"- / {rows['critical']['execute_steps']}", rows["critical"]))
            lines += [row(task, "critical", f"- / {c}", a)
                      for c, a in sorted(rows.get("critical_by_cadence", {}).items(), key=lambda kv: int(kv[0]))]
        if "full" in rows:
            r = rows["full"]
            lines.append(row(task, "full", f"{r['approach_execute_steps']} / {r['execute_steps']}", r))
    return "\n".join([BASE_HEADER, *lines]) if lines else "_no eval_base metrics.json_"
