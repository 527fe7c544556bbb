"""The VLA stages end to end on a tiny config: demos -> pretrain -> finetune + RL token -> eval."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from rlt.rl_token.checkpoint import CheckpointMismatchError, load_rl_token, load_vla_and_rl_token
from rlt.vla.checkpoint import load_vla

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))

TINY_MODEL = {"image_size": 32, "d_model": 32, "n_layers": 1, "n_heads": 2, "expert_d_model": 32,
              "expert_layers": 1, "expert_heads": 2, "stem_channels": 8, "num_flow_steps": 2}
PARAMS = {
    "generate_demos": {"tasks": ["ethernet"], "seed": 0, "image_size": 32, "episodes_critical": 2,
                       "episodes_full": 0, "stats_episodes": 1},
    "pretrain_vla": {"tasks": ["ethernet"], "model": TINY_MODEL, "threads": 1,
                     "train": {"steps": 4, "batch_size": 4, "log_every": 2, "progress": False, "goal_weight": 1.0},
                     "perception": {"steps": 2, "resets_critical": 4, "grasp_views": 2, "batch_size": 4,
                                    "keep_batch": 2}},
    "finetune_vla": {"rl_token": {"width": 32, "token_dim": 16, "n_heads": 2, "enc_layers": 1, "dec_layers": 1},
                     "train": {"steps": 3, "batch_size": 4, "log_every": 1, "progress": False},
                     "heldout_frac": 0.5, "diagnostics_samples": 8, "threads": 1},
    "eval_base": {"episodes_critical": 2, "episodes_full": 0, "execute_steps": 10, "also_execute_steps": [25], "workers": 1},
}


def invoke(main, args):
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    import finetune_vla
    import generate_demos
    import pretrain_vla

    tmp = tmp_path_factory.mktemp("vla_pipeline")
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump(PARAMS))
    p = ["--params", str(params)]
    invoke(generate_demos.main, ["--task", "ethernet", *p, "--out-dir", str(tmp / "demos"),
                                 "--report-dir", str(tmp / "rep"), "--no-progress"])
    invoke(pretrain_vla.main, [*p, "--demos", str(tmp / "demos"), "--out-dir", str(tmp / "vla" / "base"),
                               "--report-dir", str(tmp / "rep" / "pretrain")])
    invoke(finetune_vla.main, ["--task", "ethernet", *p, "--base-dir", str(tmp / "vla" / "base"),  # the generalist
                               "--demos", str(tmp / "demos"), "--out-dir", str(tmp / "vla"),
                               "--report-dir", str(tmp / "rep")])
    return tmp, params


def test_pretrain_and_finetune_write_checkpoints_and_reports(pipeline):
    tmp, _ = pipeline
    pre = json.loads((tmp / "rep" / "pretrain" / "generalist.json").read_text())
    # perception pretraining ran first (resets and grasp views), and its views stayed in the goal loss
    assert pre["perception_views"] == 6 and pre["perception_steps"] == 2 and pre["perception_keep_batch"] == 2
    base = tmp / "vla" / "base" / "generalist.pt"
    assert pre["steps"] == 4 and pre["frames"] > 0 and pre["vla_hash"] == load_vla(base).checkpoint_hash
    assert pre["base"] == "generalist" and pre["tasks"] == ["ethernet"]
    assert (tmp / "rep" / "pretrain" / "generalist_loss.csv").read_text().startswith("step,")
    m = json.loads((tmp / "rep" / "ethernet" / "metrics.json").read_text())
    assert m["base_vla_hash"] == pre["vla_hash"] and m["heldout_episodes"] == 1
    for k in ("no_ctx/loss_true", "no_ctx/loss_zero", "no_ctx/loss_shuffled"):
        assert k in m["diagnostics"]
    vla, tok = load_vla_and_rl_token(tmp / "vla" / "ethernet.pt", tmp / "vla" / "ethernet_rl_token.pt")
    assert tok.vla_hash == vla.checkpoint_hash == m["vla_hash"]
    # The RL token refuses the base VLA: it was trained against the fine-tuned one.
    with pytest.raises(CheckpointMismatchError):
        load_rl_token(tmp / "vla" / "ethernet_rl_token.pt", vla=load_vla(base))


def test_checkpoint_round_trip_is_bit_identical(pipeline):
    """The reloaded weights hash to what the finetune stage recorded for the in-memory model."""
    from rlt.vla.checkpoint import vla_hash

    tmp, _ = pipeline
    recorded = json.loads((tmp / "rep" / "ethernet" / "metrics.json").read_text())["vla_hash"]
    assert vla_hash(load_vla(tmp / "vla" / "ethernet.pt", "cpu")) == recorded


def test_eval_base_writes_episode_rows(pipeline):
    import eval_base

    tmp, params = pipeline
    invoke(eval_base.main, ["--task", "ethernet", "--params", str(params), "--vla-dir", str(tmp / "vla"),
                            "--report-dir", str(tmp / "base")])
    df = pd.read_parquet(tmp / "base" / "ethernet" / "episodes.parquet")
    assert len(df) == 2 and set(df["setting"]) == {"critical"} and (df["method"] == "base").all()
    assert {"success", "steps", "seconds", "seed"} <= set(df.columns)
    m = json.loads((tmp / "base" / "ethernet" / "metrics.json").read_text())
    assert m["settings"]["critical"]["episodes"] == 2
    assert sum(m["episode_ends"]["critical"]["outcomes"].values()) == 2  # where the episodes ended
    assert {"outcome", "furthest_phase", "handed_over"} <= set(df.columns)
    again = m["critical_by_cadence"]["25"]  # the same seeds at another cadence, apart from the rows
    assert again["episodes"] == 2 and sum(again["ends"]["outcomes"].values()) == 2


def test_eval_base_refuses_to_repeat_its_own_cadence():
    from rlt.eval.vla_eval import EvalBaseConfig

    with pytest.raises(ValueError, match="also_execute_steps must not repeat execute_steps=10"):
        EvalBaseConfig(execute_steps=10, also_execute_steps=[2, 10])
    with pytest.raises(ValueError, match="also_execute_steps must be ints"):
        EvalBaseConfig(also_execute_steps=[0])


@pytest.mark.parametrize("workers", [1, 2])
def test_evaluate_vla_reports_progress_per_episode_from_any_worker(pipeline, workers):
    from rlt.eval.vla_eval import evaluate_vla

    tmp, _ = pipeline
    seen = []
    rows = evaluate_vla(str(tmp / "vla" / "ethernet.pt"), "ethernet", "critical", 3, workers=workers,
                        progress=seen.append)
    assert sorted(r["seed"] for r in seen) == [r["seed"] for r in rows] and len(rows) == 3


def test_a_task_with_its_own_base_is_fine_tuned_from_it(pipeline, tmp_path):
    """pretrain_vla.bases with a task name: that task's own base VLA (its demos alone), and
    finetune_vla starts the task from it, not from the generalist; a base not in the list is refused."""
    import finetune_vla
    import pretrain_vla

    tmp, params = pipeline
    own = yaml.safe_load(params.read_text())
    own["pretrain_vla"]["bases"] = ["generalist", "ethernet"]
    own["pretrain_vla"]["perception"] = {}
    own["finetune_vla"]["train"]["steps"] = 1
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(own))
    p = ["--params", str(path), "--demos", str(tmp / "demos")]
    invoke(pretrain_vla.main, [*p, "--base", "ethernet", "--out-dir", str(tmp_path / "base"),
                               "--report-dir", str(tmp_path / "rep")])
    pre = json.loads((tmp_path / "rep" / "ethernet.json").read_text())
    assert pre["base"] == "ethernet" and pre["tasks"] == ["ethernet"]
    invoke(finetune_vla.main, ["--task", "ethernet", *p, "--base-dir", str(tmp_path / "base"),
                               "--out-dir", str(tmp_path / "vla"), "--report-dir", str(tmp_path / "rep")])
    assert json.loads((tmp_path / "rep" / "ethernet" / "metrics.json").read_text())["base_vla_hash"] == pre["vla_hash"]
    bad = CliRunner().invoke(pretrain_vla.main, [*p, "--base", "screw", "--out-dir", str(tmp_path / "x")])
    assert bad.exit_code != 0 and "not in pretrain_vla.bases" in bad.output and not (tmp_path / "x").exists()
    own["pretrain_vla"]["bases"] = ["ethernet"]  # no generalist, no charger base
    own["pretrain_vla"]["tasks"] = ["ethernet", "charger"]
    path.write_text(yaml.safe_dump(own))
    bad = CliRunner().invoke(finetune_vla.main, ["--task", "charger", *p, "--base-dir", str(tmp_path / "base"),
                                                 "--out-dir", str(tmp_path / "y")])
    assert bad.exit_code != 0 and "no base for 'charger'" in bad.output and not (tmp_path / "y").exists()


def test_pretrain_stops_on_params_typo_before_work(tmp_path):
    import pretrain_vla

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"pretrain_vla": {"train": {"stpes": 3}}}))
    result = CliRunner().invoke(pretrain_vla.main, ["--params", str(params), "--demos", str(tmp_path / "none"),
                                                    "--out-dir", str(tmp_path / "base")])
    assert result.exit_code != 0 and "stpes" in result.output
    assert not (tmp_path / "base").exists()


def test_pretrain_names_missing_demos(tmp_path):
    import pretrain_vla

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"pretrain_vla": {"tasks": ["ethernet"]}}))
    result = CliRunner().invoke(pretrain_vla.main, ["--params", str(params), "--demos", str(tmp_path / "none"),
                                                    "--out-dir", str(tmp_path / "base")])
    assert result.exit_code != 0 and "missing input" in result.output and "ethernet" in result.output


def test_phase_cadence_replans_at_the_approach_cadence_until_the_detector_fires_then_at_C():
    from types import SimpleNamespace

    from rlt.eval.vla_eval import PhaseCadence
    from rlt.vla.policy import VLAPolicy

    class Counted(VLAPolicy):  # VLAPolicy's own re-planning rule; the chunk itself does not matter
        def reference_chunk(self, obs, instruction, noise=None):
            self.replans.append(obs)
            return np.zeros((50, 14), np.float32)

    stub = SimpleNamespace(config=SimpleNamespace(chunk_size=50, action_dim=14))
    stub.eval = lambda: stub
    env, base = SimpleNamespace(critical_latched=False), Counted(stub, execute_steps=10)
    policy = PhaseCadence(base, base, env, approach=3)
    for episode in range(2):
        policy.reset()
        base.replans = []
        for t in range(31):
            env.critical_latched = t >= 10  # the detector fires at step 10 (mid-chunk) and stays latched
            policy.act(t)
        assert base.replans == [0, 3, 6, 9, 10, 20, 30]  # a fresh chunk at the handoff, then every C
