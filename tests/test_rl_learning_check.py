"""benchmarks/rlt_learning_check.py: its arguments and its refusal without a trained VLA (the
check itself is long and needs data/vla/, so it is not run here)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_benchmark


@pytest.fixture(scope="module")
def check():
    return load_benchmark("rlt_learning_check")


def test_defaults_and_overrides(check):
    a = check.parse_args([])
    assert (a.task, a.episodes, a.eval_episodes, a.seed, a.vla_dir) == ("ethernet", 20, 50, 0, "data/vla")
    a = check.parse_args(["--task", "charger", "--episodes", "5", "--eval-episodes", "10", "--seed", "3",
                          "--vla-dir", "/x"])
    assert (a.task, a.episodes, a.eval_episodes, a.seed) == ("charger", 5, 10, 3)
    assert [p.name for p in check.required_inputs(a)] == ["charger.pt", "charger_rl_token.pt"]


@pytest.mark.parametrize("bad", [["--episodes", "0"], ["--eval-episodes", "-1"], ["--episodes", "x"]])
def test_bad_arguments_stop_with_usage(check, bad):
    with pytest.raises(SystemExit) as e:
        check.parse_args(bad)
    assert e.value.code == 2


def test_missing_vla_is_a_clear_error(check, tmp_path):
    with pytest.raises(SystemExit, match=r"missing .*ethernet\.pt.*finetune_vla@ethernet"):
        check.main(["--vla-dir", str(tmp_path)])


def test_paired_bootstrap_sees_a_clear_gain_and_no_gain(check):
    n = 50
    base = {"success": np.r_[np.ones(10), np.zeros(40)], "seconds": np.full(n, 10.0)}
    better = {"success": np.r_[np.ones(40), np.zeros(10)], "seconds": np.full(n, 5.0)}
    ci = check.paired_bootstrap(better, base, 2000)
    assert ci["throughput_diff"][0] > 0 and ci["success_diff"][0] > 0
    same = check.paired_bootstrap(base, base, 2000)
    assert same["throughput_diff"] == (0.0, 0.0)
