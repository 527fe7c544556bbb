"""The evaluation protocol and defaults that params.yaml must keep (issue 19): fp32 and state
standardization by default, the base re-planning at RLT's cadence, RLT's final round on
eval_base's seeds and counts, and a tuning seed range apart from every reported one."""

from __future__ import annotations

from pathlib import Path

import pytest

from rlt.config import load_section
from rlt.eval.rollout import eval_seeds
from rlt.eval.vla_eval import EvalBaseConfig
from rlt.rl.online import EVAL_SETTING_BASE, TUNING_RUN_SEEDS, TrainOnlineConfig, WarmupConfig, evaluation_seeds

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


@pytest.fixture(scope="module")
def params():
    return (load_section(PARAMS, "train_online", TrainOnlineConfig), load_section(PARAMS, "eval_base", EvalBaseConfig),
            load_section(PARAMS, "warmup", WarmupConfig))


def test_defaults_are_fp32_and_standardized(params):
    online, _, _ = params
    assert online.rlt.bf16_autocast is False and online.rlt.state_norm == "standardize"
    assert online.eval_seed_set == "report"


def test_base_and_rlt_are_compared_at_the_same_cadence_and_on_the_same_episodes(params):
    online, base, _ = params
    assert base.execute_steps == online.rlt.chunk == online.execute_steps == 10
    # before the handoff the base drives the full task in RLT's episodes and in eval_base's alike
    assert base.approach_execute_steps == online.approach_execute_steps
    assert (online.final_eval_episodes, online.final_eval_episodes_full) == (base.episodes_critical, base.episodes_full)
    for setting, n in (("critical", base.episodes_critical), ("full", base.episodes_full)):
        assert evaluation_seeds(setting, n) == eval_seeds(n, EVAL_SETTING_BASE[setting])  # eval_base's seeds


def test_tuning_seeds_are_apart_from_every_reported_one(params):
    online, base, _ = params
    reported = set(evaluation_seeds("critical", 1000)) | set(evaluation_seeds("full", 1000))
    tuning = set(evaluation_seeds("critical", 1000, "tuning")) | set(evaluation_seeds("full", 1000, "tuning"))
    assert not reported & tuning
    assert not set(online.seeds) & set(TUNING_RUN_SEEDS)
    with pytest.raises(ValueError, match="eval_seed_set"):
        TrainOnlineConfig(eval_seed_set="test")


def test_a_tuning_run_needs_a_tuning_run_seed(tmp_path):
    from rlt.rl.online import train_online

    with pytest.raises(ValueError, match="tuning needs a run seed in 100-199"):
        train_online(TrainOnlineConfig(eval_seed_set="tuning"), "ethernet", 0, None, None, tmp_path / "ck.pt")
