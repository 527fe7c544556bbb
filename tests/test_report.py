"""evaluate / report: aggregation against hand-computed values, every figure from a synthetic
table with the real schema, and clear failures on missing inputs."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from rlt.eval.aggregate import (aggregate, collect_final_episodes, mean_ci95, paired_base, per_seed,
                                training_curves)
from rlt.eval.metrics import throughput_per_10min
from rlt.report.figures import FIGURES

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))


def test_throughput_hand_computed():
    # 2 successes in 10 + 20 + 30 = 60 s of robot time -> 20 per 10 min
    assert throughput_per_10min([True, False, True], [10.0, 20.0, 30.0]) == pytest.approx(20.0)
    assert throughput_per_10min([], []) == 0.0


def test_mean_ci95_hand_computed():
    m, lo, hi = mean_ci95([0.7, 0.6, 0.6])
    # mean 0.6333, sample sd 0.057735, se 0.033333, t(0.975, df=2) = 4.303 -> half-width 0.14343
    assert m == pytest.approx(0.633333, abs=1e-5)
    assert hi - m == pytest.approx(4.303 * 0.057735 / math.sqrt(3), abs=1e-5)
    assert m - lo == pytest.approx(hi - m)
    assert mean_ci95([0.5]) == (0.5, 0.5, 0.5)


def _eval_rows(task, method, seed, rounds=(5, 10), n=4, rng=None):
    rng = rng or np.random.default_rng(seed)
    rows = []
    for r_i, te in enumerate(rounds):
        for i in range(n):
            ok = bool(rng.random() < 0.3 + 0.2 * r_i)
            secs = float(rng.uniform(2, 6)) if ok else 12.0
            rows.append({"task": task, "method": method, "seed": seed, "setting": "critical", "episode": i,
                         "phase": "eval", "success": ok, "failure": False, "steps": int(secs * 50), "seconds": secs,
                         "critical_steps": int(secs * 50), "critical_seconds": secs, "interventions": 0,
                         "intervention_steps": 0, "wall_seconds": 1.0, "env_seed": 1_000_000 + i,
                         "train_episode": te, "cum_robot_seconds": 60.0 * te, "cum_critical_seconds": 30.0 * te,
                         "critic_updates": 100 * te, "cum_wall_seconds": 10.0 * te})
    return rows


@pytest.fixture()
def results(tmp_path):
    base = tmp_path / "reports" / "base" / "ethernet"
    base.mkdir(parents=True)
    # eval_base's schema: `seed` is the env seed there
    pd.DataFrame([{"task": "ethernet", "method": "base", "episode": i, "interventions": 0, "seed": 1_000_000 + i,
                   "setting": "critical", "success": i % 3 == 0, "failure": False, "steps": 300, "seconds": 6.0,
                   "critical_seconds": 6.0, "wall_seconds": 1.0} for i in range(6)]).to_parquet(base / "episodes.parquet")
    ends = {"outcomes": {"success": 2, "timeout": 3, "bent_pins": 1}, "furthest_phase": {"critical": 6}, "handover_rate": 1.0}
    (base / "metrics.json").write_text(json.dumps({
        "task": "ethernet", "execute_steps": 10, "approach_execute_steps": 2,
        "settings": {"critical": {"episodes": 6, "success_rate": 2 / 6}},
        "episode_ends": {"critical": ends},
        "critical_by_cadence": {"2": {"episodes": 6, "success_rate": 0.5,
                                      "ends": {**ends, "outcomes": {"success": 3, "timeout": 3}}}}}))
    runs = tmp_path / "data" / "runs"
    for method, root in (("rlt", runs / "rlt"), ("rlt_no_bc", runs / "ablations" / "rlt_no_bc"),
                         ("dsrl", runs / "baselines" / "dsrl")):
        for seed in (0, 1):
            d = root / "ethernet" / str(seed)
            d.mkdir(parents=True)
            pd.DataFrame(_eval_rows("ethernet", method, seed)).to_parquet(d / "eval.parquet")
            (d / "metrics.json").write_text(json.dumps({"done": True}))
    return tmp_path


def test_collect_and_aggregate(results):
    roots = [results / "data/runs/rlt", results / "data/runs/ablations", results / "data/runs/baselines"]
    ep = collect_final_episodes(results / "reports/base", roots)
    # base: 6 rows; each online run contributes only its final round (train_episode 10): 4 rows x 2 seeds
    assert (ep["method"] == "base").sum() == 6
    assert (ep["method"] == "rlt").sum() == 8
    ep = pd.concat([ep, paired_base(ep)], ignore_index=True)
    assert (ep["method"] == "base_paired").sum() == 4  # the 4 env seeds the runs were evaluated on
    s = aggregate(ep).set_index("method")
    assert s.loc["base", "ci_over"] == "episodes" and s.loc["rlt", "ci_over"] == "seeds"
    ps = per_seed(ep)
    rlt = ps[ps.method == "rlt"]
    m, lo, hi = mean_ci95(rlt["throughput_per_10min"])
    assert s.loc["rlt", "throughput_per_10min"] == pytest.approx(m)
    # the t interval, its low end clipped at 0 (throughput cannot be negative)
    assert (s.loc["rlt", "throughput_per_10min_lo"], s.loc["rlt", "throughput_per_10min_hi"]) == pytest.approx((max(lo, 0.0), hi))
    assert 0.0 <= s.loc["rlt", "success_rate_lo"] <= s.loc["rlt", "success_rate_hi"] <= 1.0
    assert s.loc["base", "success_rate"] == pytest.approx(2 / 6)


def test_every_figure_renders_from_synthetic_tables(results):
    """Every figure draws from full tables and says "no data" on empty ones (what it draws is
    checked in tests/test_figures.py)."""
    roots = [results / "data/runs/rlt", results / "data/runs/ablations", results / "data/runs/baselines"]
    ep = collect_final_episodes(results / "reports/base", roots)
    rounds = pd.concat([pd.read_parquet(p) for p in sorted((results / "data/runs").glob("**/eval.parquet"))])
    curves = training_curves(rounds)
    assert set(curves["train_episode"]) == {5, 10} and (curves["seeds"] == 2).all()
    assert curves["data_minutes"].tolist()[:2] == pytest.approx([2.5, 5.0])
    # the band over seeds is the t interval of the per-seed values, clipped to [0, 1]
    r = curves[(curves.method == "rlt") & (curves.train_episode == 10)].iloc[0]
    per = [rounds[(rounds.method == "rlt") & (rounds.seed == s) & (rounds.train_episode == 10)]["success"].mean()
           for s in (0, 1)]
    m, lo, hi = mean_ci95(per)
    assert (r["success_rate"], r["success_rate_lo"], r["success_rate_hi"]) == pytest.approx((m, max(lo, 0), min(hi, 1)))
    durations = pd.DataFrame({"task": ["ethernet"] * 3, "source": ["teleop", "base", "rlt"],
                              "critical_seconds": [3.0, 6.0, 4.0]})
    tables = {"summary": aggregate(pd.concat([ep, paired_base(ep)])), "curves": curves, "durations": durations}
    empty = {"summary": pd.DataFrame(columns=["task", "method", "setting"]), "curves": curves.iloc[0:0],
             "durations": durations.iloc[0:0]}
    for name, make in FIGURES.items():
        fig = make(tables)  # the synthetic tables have no full-task rows: that panel alone is empty
        blank = [any(t.get_text().startswith("no data") for t in ax.texts) for ax in fig.axes]
        assert not all(blank) and sum(blank) <= 1, name
        plt.close(fig)
        fig = make(empty)
        assert any(t.get_text().startswith("no data") for ax in fig.axes for t in ax.texts), name
        plt.close(fig)


def _table_rows(markdown: str) -> list[list[str]]:
    """The body rows of every results table in the README (cells stripped)."""
    rows = []
    for line in markdown.splitlines():
        if line.startswith("| ") and not line.startswith("| task |") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) == 9:
                rows.append(cells)
    return rows


def assert_tables_equal_summary_json(readme: str, summary: dict) -> int:
    """Every cell of every results table equals summary.json's value, formatted as the table
    does; every summary.json row of the tables' tasks/methods appears. Returns the rows checked."""
    from rlt.report.figures import METHOD_LABELS

    by_label = {v: k for k, v in METHOD_LABELS.items()}
    rows = _table_rows(readme)
    assert rows, "no table rows in the README"

    def ci(r, k, fmt):
        return "-" if r[k] is None else f"{r[k]:{fmt}} [{r[k + '_lo']:{fmt}}, {r[k + '_hi']:{fmt}}]"

    for task, setting, method, seeds, episodes, succ, thr, secs, ci_over in rows:
        r = summary[task][setting][by_label[method]]
        assert int(seeds) == r["seeds"] and int(episodes) == r["episodes"], (task, setting, method)
        assert succ == ci(r, "success_rate", ".2f"), (task, setting, method)
        assert thr == ci(r, "throughput_per_10min", ".1f"), (task, setting, method)
        assert secs == ("-" if r["mean_success_seconds"] is None else f"{r['mean_success_seconds']:.2f}")
        assert ci_over == r["ci_over"]
    in_tables = {(t, s, by_label[m]) for t, s, m, *_ in rows}
    rlt_methods = {"base", "base_paired", "rlt"}
    for task, by_s in summary.items():
        for setting, by_m in by_s.items():
            for method in by_m:
                if method in rlt_methods:  # the main table has every task's base and RLT rows
                    assert (task, setting, method) in in_tables, (task, setting, method)
    return len(rows)


def test_evaluate_and_report_stages(results, monkeypatch):
    import evaluate
    import report

    monkeypatch.chdir(results)
    runner = CliRunner()
    # report before evaluate: the missing table is named, nothing is written
    r = runner.invoke(report.main, [])
    assert r.exit_code != 0 and "reports/metrics/episodes.parquet" in r.output
    assert not (results / "reports/README.md").exists()
    r = runner.invoke(evaluate.main, [])
    assert r.exit_code == 0, r.output
    summary = json.loads((results / "reports/metrics/summary.json").read_text())
    assert set(summary["ethernet"]["critical"]) == {"base", "base_paired", "rlt", "rlt_no_bc", "dsrl"}
    r = runner.invoke(report.main, ["--demos-dir", str(results / "no_demos")])
    assert r.exit_code == 0, r.output
    assert {p.stem for p in (results / "reports/figures").glob("*.png")} == set(FIGURES)
    text = (results / "reports/README.md").read_text()
    assert "RLT (ours)" in text and "What differs from the paper" in text
    # where the base's episodes end, at eval_base's cadence and at its other one
    assert json.loads((results / "reports/metrics/base_vla.json").read_text())["ethernet"]["critical_by_cadence"]["2"]["success_rate"] == 0.5
    assert "| ethernet | critical | - / 10 | 6 | 0.33 | 1.00 | 6 critical | 3 timeout, 2 success, 1 bent_pins |" in text
    assert "| ethernet | critical | - / 2 | 6 | 0.50 | 1.00 | 6 critical | 3 success, 3 timeout |" in text
    assert "placeholder" not in text.lower()
    # the report's tables are summary.json, cell by cell
    assert assert_tables_equal_summary_json(text, summary) >= 5
    # and its ratio sentence uses the paired base, as the figure does
    s = summary["ethernet"]["critical"]
    ratio = s["rlt"]["throughput_per_10min"] / s["base_paired"]["throughput_per_10min"]
    assert f"({ratio:.2f}x)" in text


def test_committed_report_tables_equal_committed_summary_json():
    """reports/README.md as committed shows exactly reports/metrics/summary.json."""
    readme, summary = ROOT / "reports/README.md", ROOT / "reports/metrics/summary.json"
    if not readme.exists() or not summary.exists():
        pytest.skip("no committed report")
    assert assert_tables_equal_summary_json(readme.read_text(), json.loads(summary.read_text())) > 0
    assert "placeholder" not in readme.read_text().lower()


def test_base_vla_ends_needs_episode_ends(tmp_path):
    from rlt.eval.aggregate import MissingResultsError, base_vla_ends

    (tmp_path / "screw").mkdir()
    (tmp_path / "screw" / "metrics.json").write_text(json.dumps({"task": "screw", "settings": {}}))
    with pytest.raises(MissingResultsError, match="screw/metrics.json has no episode_ends"):
        base_vla_ends(tmp_path)


def test_evaluate_without_base_fails_clearly(tmp_path, monkeypatch):
    import evaluate

    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(evaluate.main, [])
    assert r.exit_code != 0 and "eval_base" in r.output


def test_report_draws_the_autonomy_figure_when_train_autonomy_reports_exist(results, monkeypatch):
    """reports/autonomy/<task>.json (stage train_autonomy) -> figures/autonomy.png and its README section."""
    import evaluate
    import report

    monkeypatch.chdir(results)
    assert CliRunner().invoke(evaluate.main, []).exit_code == 0
    rows = [{"error_steps": e} for e in (8, 9, 10, 12, None)]
    rep = {"task": "ethernet", "checks": {"handoff": "ok", "reward": "reward model 'reward': precision 0.870 ..."},
           "handoff": {"all": {"episodes": 5, "fired": 4}, "rows": rows},
           "reward": {"all": {"precision": 0.87, "recall": 0.76, "fp": 10, "tp": 69, "false_success_episodes": 1,
                              "failed_episodes": 4}},
           "reward_config": {"threshold": 0.5, "min_precision": 0.9, "min_recall": 0.5}}
    (results / "reports/autonomy").mkdir(parents=True)
    (results / "reports/autonomy/ethernet.json").write_text(json.dumps(rep))
    r = CliRunner().invoke(report.main, ["--demos-dir", str(results / "no_demos")])
    assert r.exit_code == 0, r.output
    assert (results / "reports/figures/autonomy.png").exists()
    assert "![autonomy](figures/autonomy.png)" in (results / "reports/README.md").read_text()
    from rlt.report.figures import fig_autonomy

    fig = fig_autonomy({"ethernet": rep})
    titles = " ".join(ax.get_title() for ax in fig.axes)
    assert "handoff (ok)" in titles and "reward (refused)" in titles and "1 never fired" in titles
    plt.close(fig)
