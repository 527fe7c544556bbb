"""evaluate: which runs count (finished ones only), clear errors when there is nothing to
aggregate, and the small DVC metrics file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from rlt.eval.aggregate import MissingResultsError, evaluate, headline, scan_runs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))
sys.path.insert(0, str(ROOT / "tests"))

from test_report import _eval_rows  # noqa: E402


def _base(root: Path) -> None:
    d = root / "reports/base/ethernet"
    d.mkdir(parents=True)
    pd.DataFrame([{"task": "ethernet", "method": "base", "episode": i, "seed": 1_000_000 + i, "setting": "critical",
                   "success": i % 2 == 0, "failure": False, "steps": 300, "seconds": 6.0, "critical_seconds": 6.0,
                   "interventions": 0} for i in range(4)]).to_parquet(d / "episodes.parquet")


def _run(root: Path, method: str, seed: int, done: bool | None, success_shift: int = 0) -> Path:
    sub = {"rlt": "rlt"}.get(method, f"baselines/{method}")
    d = root / "data/runs" / sub / "ethernet" / str(seed)
    d.mkdir(parents=True)
    rows = _eval_rows("ethernet", method, seed)
    pd.DataFrame(rows).to_parquet(d / "eval.parquet")
    if done is not None:
        (d / "metrics.json").write_text(json.dumps({"done": done}))
    return d


ROOTS = ["data/runs/rlt", "data/runs/baselines", "data/runs/ablations"]


def test_no_finished_run_is_an_error_naming_what_is_missing(tmp_path, monkeypatch):
    import evaluate as stage

    _base(tmp_path)
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(stage.main, [])
    assert r.exit_code != 0
    assert "no finished online run" in r.output and "data/runs/rlt/<method...>/<task>/<seed>/" in r.output
    assert "train_online" in r.output
    assert not (tmp_path / "reports/metrics").exists()
    # an unfinished run alone is still nothing to report, and is named
    _run(tmp_path, "rlt", 0, done=False)
    r = CliRunner().invoke(stage.main, [])
    assert r.exit_code != 0 and "data/runs/rlt/ethernet/0" in r.output


def test_unfinished_runs_are_left_out(tmp_path):
    _base(tmp_path)
    _run(tmp_path, "rlt", 0, done=True)
    _run(tmp_path, "rlt", 1, done=False)  # still training: its last round is not its result
    _run(tmp_path, "rlt", 2, done=None)  # killed before its first checkpoint wrote metrics.json
    _run(tmp_path, "dsrl", 0, done=False)
    roots = [tmp_path / r for r in ROOTS]
    scan = scan_runs(roots)
    assert [p.name for p in scan.finished] == ["0"]
    assert sorted(p.relative_to(tmp_path).as_posix() for p in scan.unfinished) == [
        "data/runs/baselines/dsrl/ethernet/0", "data/runs/rlt/ethernet/1", "data/runs/rlt/ethernet/2"]
    ev = evaluate(tmp_path / "reports/base", roots)
    online = ev.episodes[ev.episodes["method"] != "base"]
    assert set(online["method"]) == {"rlt", "base_paired"}
    assert set(online.loc[online["method"] == "rlt", "seed"]) == {0}
    assert set(ev.curves["method"]) == {"rlt"} and (ev.curves["seeds"] == 1).all()
    assert ev.summary.set_index("method").loc["rlt", "seeds"] == 1


def test_missing_base_is_an_error(tmp_path):
    _run(tmp_path, "rlt", 0, done=True)
    with pytest.raises(MissingResultsError, match="eval_base"):
        evaluate(tmp_path / "reports/base", [tmp_path / r for r in ROOTS])


def test_stage_writes_a_small_headline_for_dvc_metrics(tmp_path, monkeypatch):
    import evaluate as stage

    _base(tmp_path)
    for seed in (0, 1):
        _run(tmp_path, "rlt", seed, done=True)
    _run(tmp_path, "dsrl", 0, done=True)
    _run(tmp_path, "dsrl", 1, done=False)
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(stage.main, [])
    assert r.exit_code == 0, r.output
    assert "left out 1 unfinished run(s): data/runs/baselines/dsrl/ethernet/1" in r.output
    m = tmp_path / "reports/metrics"
    head = json.loads((m / "headline.json").read_text())
    summary = json.loads((m / "summary.json").read_text())
    crit = summary["ethernet"]["critical"]
    # base = the paired base; every method's mean success and throughput, rounded
    assert set(head["ethernet"]["critical"]) == {"base", "rlt", "dsrl"}
    assert head["ethernet"]["critical"]["base"]["success"] == round(crit["base_paired"]["success_rate"], 3)
    assert head["ethernet"]["critical"]["rlt"]["throughput"] == round(crit["rlt"]["throughput_per_10min"], 1)
    assert len((m / "headline.json").read_text()) < 2000
    assert headline(pd.read_csv(m / "summary.csv")) == head
