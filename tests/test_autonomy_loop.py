"""The learned handoff and reward inside online RL (issue 21, part 2), on the tiny VLA of
tests/test_online.py and real MuJoCo: the full-task rollout hands over where the learned handoff
fires (not where info["critical_phase"] says), the learned reward's +1 is what the buffer stores
and ends the episode, the env can keep running past a true success, evaluation still scores with
the privileged success, a learned run refuses a missing or failed model, and the train_autonomy
stage and its params section."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
import yaml
from click.testing import CliRunner
from test_online import TINY_RUN, save_tiny_pair, tiny_run_config

from rlt.autonomy import HandoffDetector, SuccessReward, load_handoff, load_reward
from rlt.autonomy.classifiers import FrameClassifier, Head, classifier_meta, load_classifier
from rlt.autonomy.pipeline import AutonomyConfig, save_models
from rlt.cli import cli
from rlt.envs.registry import make_env
from rlt.report.figures import fig_autonomy
from rlt.rl.online import (
    TrainOnlineConfig,
    load_checkpoint,
    make_rollout,
    params_hash,
    run_config,
    summarize_run,
    train_online,
)
from rlt.runs import RunError, run_rlt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))


class Fires:
    """A stand-in classifier: P = 1 from its `after`-th call on (0 before); it never sees the env."""

    def __init__(self, after: int = 1, name: str = "stub"):
        self.after, self.name, self.calls = after, name, 0

    def prob(self, batch):
        self.calls += 1
        return np.array([1.0 if self.calls >= self.after else 0.0])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiny_vla")
    return (tmp, *save_tiny_pair(tmp))


def rollout(tiny, setting, env, **kw):
    _, vla, tok = tiny
    return make_rollout("ethernet", vla, tok, run_config(tiny_run_config(), tok, 0), setting, env, **kw)


# --- the env -------------------------------------------------------------------------------------


def test_terminate_on_success_false_keeps_a_successful_env_running():
    zero = np.zeros(14, np.float32)
    env = make_env("ethernet", "critical", image_size=32, render=False)
    env.reset(seed=0)
    env.is_success = lambda: True
    assert env.step(zero)[2] is True  # the default: a success ends the episode
    env = make_env("ethernet", "critical", image_size=32, render=False, terminate_on_success=False,
                   critical_time_limit=0.1)  # 5 control steps
    env.reset(seed=0)
    env.is_success = lambda: True
    outs = [env.step(zero) for _ in range(5)]
    assert [o[2] for o in outs] == [False] * 5 and all(o[4]["success"] and o[1] == 1.0 for o in outs)
    assert [o[3] for o in outs] == [False] * 4 + [True]  # the time limit still ends it
    env.reset(seed=0)
    env.is_success, env.is_failure = (lambda: False), (lambda: True)
    assert env.step(zero)[2] is True  # and a failure


# --- the learned handoff -------------------------------------------------------------------------


@pytest.mark.parametrize("critical_from_reset", [True, False])
def test_learned_handoff_switches_where_it_fires_never_where_the_detector_does(tiny, critical_from_reset):
    """The privileged detector says "critical" from the reset (a detector handoff would switch
    at step 0) or never; either way the learned handoff (4 positive re-plans in a row, re-plans
    every 5 steps) hands over at step 15, in every episode (it is reset per episode)."""
    det = HandoffDetector(Fires(1), threshold=0.5, consecutive=4)
    ro = rollout(tiny, "full", {"full_time_limit": 1.0}, execute_steps=5, handoff=det)
    ro.env.in_critical_phase = lambda: critical_from_reset
    for mode in ("warmup", "eval"):
        row = ro.episode(seed=0, setting="full", mode=mode)
        assert row["handoff_step"] == 15 and row["critical_steps"] == row["steps"] - 15 == 50 - 15
        assert row["detector_step"] == (0 if critical_from_reset else None)
    assert ro.buffer.num_steps == 35  # only the RL segment after the learned handoff was stored
    assert det.model.calls == 8  # 4 re-plans per episode: nothing else asked it


# --- the learned reward --------------------------------------------------------------------------


def test_learned_reward_ends_the_episode_and_its_plus_one_is_stored(tiny):
    """The reward model fires at its 3rd look: it looks every stride (2) steps, so at step 6. The
    tiny VLA hovers (no true success): a false success, r = 1 stored for step 6 and 0 before it,
    the episode terminated there."""
    ro = rollout(tiny, "critical", {"critical_time_limit": 1.5}, reward=SuccessReward(Fires(3), 0.5))
    assert ro.env.config.terminate_on_success is False
    stored = []
    add = ro.buffer.add
    ro.buffer.add = lambda x, a, ref, r, intervention=False: (stored.append(r), add(x, a, ref, r, intervention))[1]
    row = ro.episode(seed=0, setting="critical", mode="warmup")
    assert stored == [0.0] * 5 + [1.0] and row["steps"] == row["learned_success_step"] == 6
    assert row["learned_success"] and row["false_success"] and not row["missed_success"] and not row["success"]
    d = ro.buffer.get(slice(0, len(ro.buffer)))
    # transitions at t = 0, 2, 4, each reaching the episode's end (C = 10): terminal, R = gamma^(5 - t)
    assert d["terminal"].tolist() == [1.0, 1.0, 1.0]
    np.testing.assert_allclose(d["reward"], ro.buffer.gamma ** np.array([5.0, 3.0, 1.0]), rtol=1e-6)


def test_a_true_success_ends_only_evaluation_episodes_under_the_learned_reward(tiny):
    """With the env succeeding from the reset and a reward model that never fires, a stored
    episode runs to the time limit with r = 0 everywhere (a missed success); an evaluation
    episode ends at once and scores the privileged success."""
    ro = rollout(tiny, "critical", {"critical_time_limit": 0.4}, reward=SuccessReward(Fires(10**9), 0.5))
    ro.env.is_success = lambda: True
    stored = []
    add = ro.buffer.add
    ro.buffer.add = lambda x, a, ref, r, intervention=False: (stored.append(r), add(x, a, ref, r, intervention))[1]
    row = ro.episode(seed=0, setting="critical", mode="warmup")
    assert row["steps"] == 20 and stored == [0.0] * 20 and row["missed_success"] and not row["learned_success"]
    row = ro.episode(seed=0, setting="critical", mode="eval")
    assert row["steps"] == 1 and row["success"] and "learned_success" not in row


def test_train_online_with_a_learned_reward_collects_its_own_warmup_and_counts_false_successes(tiny, tmp_path):
    _, vla, tok = tiny
    cfg = tiny_run_config(reward="learned", episodes_critical=2, eval_every=2, final_eval_episodes=1,
                          initial_updates=10)
    with pytest.raises(ValueError, match="train_online.reward: learned needs the learned model"):
        train_online(cfg, "ethernet", 0, vla, tok, tmp_path / "a.pt")
    with pytest.raises(ValueError, match="the warmup stage's buffer holds the privileged"):
        train_online(cfg, "ethernet", 0, vla, tok, tmp_path / "a.pt", warmup={}, reward=SuccessReward(Fires(1), 0.5))
    always = SuccessReward(Fires(1), 0.5)  # every look says success: each stored episode ends at step 2
    res = train_online(cfg, "ethernet", 0, vla, tok, tmp_path / "a.pt", reward=always, log=lambda m: None)
    rows = res["rows"]
    assert {r["phase"] for r in rows} == {"warmup", "train"} and all(r["steps"] == 2 for r in rows)
    assert all(r["false_success"] and r["learned_success"] for r in rows)
    s = summarize_run(res)
    assert s["train_false_successes"] == s["train_learned_successes"] == 2 and s["train_missed_successes"] == 0
    assert res["eval_rows"][0]["steps"] == 75  # evaluation: the privileged success only (never), to the limit
    # the learned reward's model enters the params hash
    no_model = params_hash(cfg, "ethernet", 0, vla.checkpoint_hash, tok.checkpoint_hash, None)
    assert load_checkpoint(tmp_path / "a.pt")["params_hash"] == res["summary"]["params_hash"] != no_model


# --- loading and refusing ------------------------------------------------------------------------


def _save(vla, out: Path, handoff_check="ok", reward_check="ok", stride=10):
    from rlt.autonomy import ClassifierConfig

    in_dim = vla.config.d_model + 28
    heads = [FrameClassifier(k, vla, Head(in_dim, 8)) for k in ("handoff", "reward")]
    result = {"task": "ethernet", "checks": {"handoff": handoff_check, "reward": reward_check}, "stride": stride,
              "handoff_config": {"threshold": 0.6, "consecutive": 2}, "reward_config": {"threshold": 0.7}}
    save_models(out, *heads, result, ClassifierConfig(hidden=8))


def test_a_learned_run_refuses_a_missing_or_failed_model_before_any_work(tiny, tmp_path):
    vla_dir, vla, _ = tiny
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"train_online": {**TINY_RUN, "handoff": "learned", "reward": "learned"}}))
    out = tmp_path / "runs"
    kw = {"vla_dir": vla_dir, "out_dir": out, "autonomy_dir": tmp_path / "autonomy", "log": lambda m: None}
    with pytest.raises(RunError, match=r"train_online.handoff: learned: missing learned model .*handoff.pt"):
        run_rlt("ethernet", 0, params, tmp_path, **kw)
    _save(vla, tmp_path / "autonomy" / "ethernet", reward_check="reward model 'reward': precision 0.500 ... below")
    with pytest.raises(RunError, match=r"train_online.reward: learned: .*reward.pt failed its check .*precision 0.500"):
        run_rlt("ethernet", 0, params, tmp_path, **kw)
    assert not out.exists()  # refused before any work
    # a handoff checked at another re-plan cadence than the run's (execute_steps 10 here)
    _save(vla, tmp_path / "autonomy" / "ethernet", stride=5)
    with pytest.raises(RunError, match="checked with a re-plan every 5 steps .* set autonomy.stride: 10"):
        run_rlt("ethernet", 0, params, tmp_path, **kw)
    # a model trained on another VLA is refused too
    other_dir = tmp_path / "other"
    other_dir.mkdir()
    torch.manual_seed(1)
    from test_online import TINY_MODEL

    from rlt.vla.model import make_vla

    _save(make_vla(TINY_MODEL, "cpu"), tmp_path / "autonomy" / "ethernet")
    with pytest.raises(RunError, match="was trained on VLA"):
        run_rlt("ethernet", 0, params, tmp_path, **kw)
    # a passing model loads with the thresholds it was checked at
    _save(vla, tmp_path / "autonomy" / "ethernet")
    models = tmp_path / "autonomy/ethernet"
    h, r = load_handoff(models / "handoff.pt", vla), load_reward(models / "reward.pt", vla)
    assert (h.threshold, h.consecutive, r.threshold) == (0.6, 2, 0.7)
    assert h.model.checkpoint_hash == load_classifier(models / "handoff.pt", vla).checkpoint_hash


# --- the params section and the stage ------------------------------------------------------------


def test_the_autonomy_section_names_a_bad_key(tmp_path):
    with pytest.raises(ValueError, match="train_ful"):
        AutonomyConfig.from_dict({"train_ful": 3})
    with pytest.raises(ValueError, match="stride"):
        AutonomyConfig(stride=0)
    with pytest.raises(ValueError, match="handoff must be one of"):
        TrainOnlineConfig(handoff="learnd")
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    p["autonomy"]["train_ful"] = 3
    p["autonomy"]["handoff"] = {"consecutive": 0}
    p["autonomy"]["tasks"] = ["ethernt"]
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(p))
    r = CliRunner().invoke(cli, ["check", "--params", str(path)])
    assert r.exit_code == 1
    for key in ("autonomy.train_ful: unknown key (did you mean train_full?)", "HandoffConfig.consecutive",
                "autonomy.tasks: unknown task 'ethernt'"):
        assert key in r.output, r.output
    # a learned run on a task without learned models is named before anything runs
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    p["train_online"]["reward"] = "learned"
    path.write_text(yaml.safe_dump(p))
    r = CliRunner().invoke(cli, ["check", "--params", str(path)])
    assert r.exit_code == 1 and "train_online.reward: learned needs the learned models of ['charger'" in r.output


def test_train_autonomy_stage_writes_models_report_and_figure(tiny, tmp_path):
    import train_autonomy as stage

    vla_dir = tiny[0]
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"autonomy": {
        "train_full": 1, "train_critical": 1, "heldout_full": 1, "heldout_critical": 0, "near_miss_train": 1,
        "near_miss_heldout": 1, "stride": 10, "hold_steps": 20, "classifier": {"hidden": 16, "steps": 20}}}))
    r = CliRunner().invoke(stage.main, ["--task", "ethernet", "--params", str(params), "--vla-dir", str(vla_dir),
                                        "--out-dir", str(tmp_path / "models"), "--report-dir", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "rep/ethernet.json").read_text())
    assert set(rep["checks"]) == {"handoff", "reward"} and rep["seconds"]["record"] > 0
    assert rep["episodes"]["heldout"]["total"] == 2 and rep["reward"]["all"]["frames"] > 0
    for k in ("handoff", "reward"):  # the verdict the run reads is the report's
        assert classifier_meta(tmp_path / "models/ethernet" / f"{k}.pt")["check"] == rep["checks"][k]
    fig = fig_autonomy({"ethernet": rep})
    bars = [c for ax in fig.axes for c in ax.containers]
    assert len(fig.axes) == 2 and bars[-1].values == [rep["reward"]["all"]["precision"] or 0.0,
                                                     rep["reward"]["all"]["recall"] or 0.0]
    plt.close(fig)
    # missing VLA: named, nothing written
    r = CliRunner().invoke(stage.main, ["--task", "ethernet", "--params", str(params), "--vla-dir", str(tmp_path),
                                        "--out-dir", str(tmp_path / "m2"), "--report-dir", str(tmp_path / "r2")])
    assert r.exit_code != 0 and "ethernet.pt" in r.output and not (tmp_path / "m2").exists()
