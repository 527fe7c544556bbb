"""Online RLT (rlt/rl/online.py, rlt/rl/interventions.py) and its stages, on a tiny VLA + RL
token with real MuJoCo (Ethernet, short time limits).

The tiny VLA is untrained; its action normalization (grippers closed, tiny std) makes it a
policy that holds the plug and hovers, so episodes run to the time limit and the operator's
no-progress rule fires: the loop, interventions, checkpoints and handoff are all exercised.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from click.testing import CliRunner

from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.online import (RunInterrupted, TrainOnlineConfig, evaluation_seeds, load_checkpoint, make_rollout,
                           run_config, train_online, with_images)
from rlt.rl.replay import ChunkReplayBuffer
from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.rl_token.checkpoint import load_vla_and_rl_token, save_rl_token
from rlt.vla.checkpoint import save_vla
from rlt.vla.model import make_vla
from rlt.vla.policy import obs_to_batch

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))

TINY_MODEL = {"image_size": 32, "d_model": 32, "n_layers": 1, "n_heads": 2, "expert_d_model": 32,
              "expert_layers": 1, "expert_heads": 2, "stem_channels": 8, "num_flow_steps": 2}
TINY_TOKEN = {"width": 32, "token_dim": 16, "n_heads": 2, "enc_layers": 1, "dec_layers": 1}
TINY_RLT = {"hidden_dims": [32, 32], "batch_size": 32, "beta": 5.0, "utd_ratio": 1, "replay_capacity": 5000,
            "warmup_steps": 60}
TINY_RUN = {"rlt": TINY_RLT, "episodes_critical": 4, "initial_updates": 200, "eval_every": 2, "eval_episodes": 1,
            "final_eval_episodes": 2, "final_eval_episodes_full": 1, "checkpoint_every": 2,
            "interventions": {"patience_chunks": 2, "takeover_chunks": 2, "max_steps_per_episode": 25},
            "env": {"critical_time_limit": 1.5}}
WALL = ["wall_seconds", "cum_wall_seconds"]


def tiny_run_config(**overrides) -> TrainOnlineConfig:
    from rlt.config import from_dict

    d = {**TINY_RUN, **overrides}
    return from_dict(TrainOnlineConfig, d, where="test")


def save_tiny_pair(tmp: Path):
    """A tiny (VLA, RL token) pair saved under `tmp` as ethernet's and loaded back with its hashes
    (grippers closed, tiny std: it holds the plug and hovers). Other test modules reuse it."""
    torch.manual_seed(0)
    vla = make_vla(TINY_MODEL, "cpu")
    mean = np.zeros(14)
    mean[[6, 13]] = 1.0  # both grippers closed: the plug stays in hand
    vla.set_normalization(np.zeros(28), np.ones(28), mean, np.full(14, 0.01))
    tok = RLToken(RLTokenConfig.for_vla(vla.config, **TINY_TOKEN))
    save_vla(vla, tmp / "ethernet.pt")
    save_rl_token(tok, tmp / "ethernet_rl_token.pt", vla)
    return load_vla_and_rl_token(tmp / "ethernet.pt", tmp / "ethernet_rl_token.pt", "cpu")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A saved (VLA, RL token) pair, loaded back with its hashes."""
    tmp = tmp_path_factory.mktemp("tiny_vla")
    return (tmp, *save_tiny_pair(tmp))


def run(tiny, path, cfg=None, **kw):
    _, vla, tok = tiny
    logs = []
    res = train_online(cfg or tiny_run_config(), "ethernet", 0, vla, tok, path, log=logs.append, **kw)
    return res, logs


@pytest.fixture(scope="module")
def reference_run(tiny, tmp_path_factory):
    path = tmp_path_factory.mktemp("ref_run") / "checkpoint.pt"
    res, _ = run(tiny, path)
    return res, load_checkpoint(path)


def rows(res, key="rows"):
    return pd.DataFrame(res[key]).drop(columns=WALL)


def assert_same_buffer(a: dict, b: dict):
    assert a["size"] == b["size"] and a["num_added"] == b["num_added"] and a["num_steps"] == b["num_steps"]
    for k in a["data"]:
        np.testing.assert_array_equal(a["data"][k], b["data"][k], err_msg=k)


# --- pieces --------------------------------------------------------------------------------


def test_shared_backbone_reference_equals_sample_chunk(tiny):
    _, vla, tok = tiny
    rcfg = run_config(tiny_run_config(), tok, 0)
    ro = make_rollout("ethernet", vla, tok, rcfg, "critical", {})
    obs, _ = ro.env.reset(seed=3)
    obs = with_images(ro.env, obs)
    noise = ro.base.sample_noise()
    x, ref = ro.frozen.state_and_reference(obs, noise)
    want = vla.sample_chunk(obs_to_batch(obs, ro.env.instruction), noise=noise)[0, : rcfg.chunk].numpy()
    np.testing.assert_allclose(ref, want, atol=1e-6)
    np.testing.assert_allclose(x, ro.frozen.rl_state(obs), atol=1e-6)
    assert x.shape == (rcfg.state_dim,) == (16 + 28,)


def test_intervention_rule_no_progress_regress_and_budget():
    cfg = InterventionConfig(patience_chunks=2, takeover_chunks=2, min_progress=0.001, max_regress=0.005,
                             max_steps_per_episode=20)
    rule = InterventionRule("ethernet", cfg)
    ts = lambda depth: {"tip_x": 0.0, "tip_y": 0.0, "tip_depth": depth}  # noqa: E731
    # progress, then two stale chunks -> takeover for 2 chunks, then tracking restarts
    assert [rule.at_chunk_boundary(ts(d)) for d in (0.0, 0.002, 0.002, 0.002)] == [False, False, False, True]
    for _ in range(10):
        rule.count_step()
    assert rule.at_chunk_boundary(ts(0.002)) is True  # 2nd takeover chunk
    for _ in range(10):
        rule.count_step()
    assert rule.at_chunk_boundary(ts(0.002)) is False and rule.num_interventions == 1
    # going wrong (plug pulled back out) would trigger at once, but the budget (20 steps) is spent
    assert rule.at_chunk_boundary(ts(-0.01)) is False and rule.budget_left == 0
    rule.reset()
    assert [rule.at_chunk_boundary(ts(d)) for d in (0.01, -0.001)] == [False, True]  # regress > 5 mm
    assert not InterventionRule("ethernet", dataclasses.replace(cfg, enabled=False)).at_chunk_boundary(ts(-1.0))


def test_replay_needs_x_only_at_stride_offsets_and_extend():
    buf = ChunkReplayBuffer(100, 3, 2, chunk=4, stride=2, gamma=0.9)
    for t in range(9):
        need = buf.needs_x(t)
        buf.add(np.full(3, t) if need else None, np.zeros(2), np.ones((4, 2)) if need else None, 0.0)
    buf.end_episode(np.full(3, 9.0), truncated=True)
    d = buf.get(slice(0, len(buf)))
    assert d["x"][:, 0].tolist() == [0, 2, 4, 6, 8] and d["next_x"][:, 0].tolist() == [4, 6, 8, 9, 9]
    other = ChunkReplayBuffer(10, 3, 2, chunk=4, stride=2, gamma=0.9)
    other.add(None, np.zeros(2), np.zeros((4, 2)), 0.0)  # x needed at step 0: refused when written
    with pytest.raises(ValueError, match="needs x"):
        other.end_episode(np.zeros(3), truncated=True)
    merged = ChunkReplayBuffer(100, 3, 2, chunk=4, stride=2, gamma=0.9)
    merged.extend(buf)
    assert len(merged) == len(buf) and merged.num_steps == buf.num_steps
    np.testing.assert_array_equal(merged.get(slice(0, len(buf)))["next_x"], d["next_x"])
    with pytest.raises(ValueError, match="gamma"):
        ChunkReplayBuffer(10, 3, 2, chunk=4, stride=2, gamma=0.99).extend(buf)


def test_state_statistics_come_from_real_states_only():
    """The standardizer's fit reads x and the bootstrapped next_x; a terminated transition's
    next_x is a zero placeholder, not a state, and must not pull the mean toward 0."""
    from rlt.rl.online import _buffer_states

    buf = ChunkReplayBuffer(100, 3, 2, chunk=4, stride=2, gamma=0.9)
    for t in range(6):
        need = buf.needs_x(t)
        buf.add(np.full(3, 10.0 + t) if need else None, np.zeros(2), np.ones((4, 2)) if need else None,
                1.0 if t == 5 else 0.0)
    buf.end_episode(None, terminated=True)  # as the rollout does: no x_T is computed on termination
    states = _buffer_states(buf)
    assert len(states) > len(buf) and states.min() >= 10.0  # no zero rows


# --- the loop ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def warmup_episode(tiny):
    """One warmup episode of the tiny VLA (it hovers to the 75-step time limit), with every
    (x, reference chunk) the frozen VLA handed out recorded."""
    _, vla, tok = tiny
    rcfg = run_config(tiny_run_config(), tok, 0)
    ro = make_rollout("ethernet", vla, tok, rcfg, "critical", {"critical_time_limit": 1.5})
    handed, orig = [], ro.frozen.state_and_reference

    def recorded(obs, noise):
        x, ref = orig(obs, noise)
        handed.append((x.copy(), ref.copy()))
        return x, ref

    ro.frozen.state_and_reference = recorded
    row = ro.episode(seed=1, setting="critical", mode="warmup")
    return ro, row, handed


def test_stored_references_are_one_vla_chunk_aligned_with_the_start(warmup_episode):
    """Issue 19, spliced references: a stride-2 transition starting at t must carry the reference
    chunk the VLA gave at x_t, not entries of the boundary's chunk joined with the next one's."""
    ro, row, handed = warmup_episode
    C = ro.frozen.chunk
    d = ro.buffer.get(slice(0, len(ro.buffer)))
    assert len(d["x"]) == len(range(0, row["steps"], 2)) > C  # t = 0, 2, ...: several chunks
    by_x = {x.tobytes(): ref for x, ref in handed}
    assert len(by_x) == len(handed)  # every step's x is distinct: the lookup below is unambiguous
    for i in range(len(d["x"])):
        np.testing.assert_array_equal(d["reference"][i], by_x[d["x"][i].tobytes()], err_msg=f"transition {i}")
        if d["n_valid"][i] == C:  # next_reference = the chunk handed out at x_{t+C}
            np.testing.assert_array_equal(d["next_reference"][i], by_x[d["next_x"][i].tobytes()])
    # the VLA's samples differ (flow noise), so a spliced window would not have matched any of them
    assert not np.array_equal(handed[0][1], handed[1][1])


def test_windows_past_the_episode_end_keep_the_gripper_closed(warmup_episode):
    """Issue 19, zero padding: zero is 'open the gripper'. The tiny VLA holds both grippers
    closed (+1); the windows that run past the time limit must not end in an open gripper."""
    ro, row, _ = warmup_episode
    C = ro.frozen.chunk
    d = ro.buffer.get(slice(0, len(ro.buffer)))
    short = np.flatnonzero(d["n_valid"] < C)
    assert len(short) == len([t for t in range(0, row["steps"], 2) if t + C > row["steps"]]) > 0
    for i in short:
        n = d["n_valid"][i]
        assert (d["action"][i, n:][:, [6, 13]] > 0.9).all(), f"transition {i}: padded gripper opened"
        np.testing.assert_array_equal(d["action"][i, n:], d["reference"][i, n:])


def test_loop_end_to_end_rows_and_interventions(reference_run):
    res, ck = reference_run
    df = pd.DataFrame(res["rows"])
    train = df[df["phase"] == "train"]
    assert len(train) == 4 and (df["phase"] == "warmup").sum() >= 1
    assert {"task", "method", "seed", "setting", "episode", "success", "steps", "seconds", "interventions",
            "cum_robot_seconds", "cum_critical_seconds", "wall_seconds", "phase"} <= set(df.columns)
    assert (df["method"] == "rlt").all() and (df["cum_robot_seconds"].diff().dropna() > 0).all()
    # Interventions: only in training episodes; each within the operator's budget (25 steps here,
    # so it binds on 75-step episodes; a started chunk completes: at most C - 1 over); every
    # operator step reaches the replay flagged; the rate is the operator's share of the segment.
    assert train["interventions"].sum() >= 1 and (df.loc[df["phase"] != "train", "intervention_steps"] == 0).all()
    assert (train["intervention_steps"] <= 25 + 10 - 1).all()
    assert ((train["intervention_steps"] > 0) == (train["interventions"] > 0)).all()
    assert train["intervention_steps"].sum() == ck["buffer"]["num_intervention_steps"]  # warmup has none
    np.testing.assert_allclose(train["intervention_rate"], train["intervention_steps"] / train["critical_steps"])
    ev = pd.DataFrame(res["eval_rows"])
    # intermediate round: eval_episodes (1); final round: final_eval_episodes (2) on the same first seeds
    assert ev["train_episode"].tolist() == [2, 4, 4] and (ev["interventions"] == 0).all()
    assert ev["env_seed"].tolist()[1:] == evaluation_seeds("critical", 2)
    # UTD: utd_ratio (1) critic updates per transition stored after learning started
    L = ck["state"]["learning"]
    assert ck["agent"]["num_critic_updates"] - L["updates"] == ck["buffer"]["num_added"] - L["added"]
    assert ck["state"]["done"] and res["summary"]["critic_updates"] == ck["agent"]["num_critic_updates"]


def test_intervention_transitions_store_the_human_action_as_reference(reference_run):
    _, ck = reference_run
    d = ck["buffer"]["data"]
    assert ck["buffer"]["num_intervention_steps"] > 0
    full = np.flatnonzero(d["intervention"] == 1.0)
    assert len(full) > 0
    for i in full:
        n = d["n_valid"][i]
        np.testing.assert_array_equal(d["reference"][i, :n], d["action"][i, :n])
    auto = np.flatnonzero(d["intervention"] == 0.0)
    assert any(not np.array_equal(d["reference"][i], d["action"][i]) for i in auto)


def test_same_seed_same_result(tiny, reference_run, tmp_path):
    res, ck = reference_run
    res2, _ = run(tiny, tmp_path / "checkpoint.pt")
    pd.testing.assert_frame_equal(rows(res), rows(res2))
    pd.testing.assert_frame_equal(rows(res, "eval_rows"), rows(res2, "eval_rows"))
    ck2 = load_checkpoint(tmp_path / "checkpoint.pt")
    assert_same_buffer(ck["buffer"], ck2["buffer"])
    for k, v in ck["agent"]["actor"].items():
        assert torch.equal(v, ck2["agent"]["actor"][k]), k


def test_kill_and_resume_equals_uninterrupted(tiny, reference_run, tmp_path):
    res, ck = reference_run
    path = tmp_path / "checkpoint.pt"
    with pytest.raises(RunInterrupted):  # dies after episode 3; last checkpoint is after episode 2
        run(tiny, path, stop_after_episodes=3)
    assert load_checkpoint(path)["state"]["episode"] == 2
    res2, logs = run(tiny, path)
    assert any("resuming" in m and "episode 2" in m for m in logs)
    pd.testing.assert_frame_equal(rows(res), rows(res2))
    pd.testing.assert_frame_equal(rows(res, "eval_rows"), rows(res2, "eval_rows"))
    assert_same_buffer(ck["buffer"], load_checkpoint(path)["buffer"])
    # a finished run with the same params is not rerun
    res3, logs = run(tiny, path)
    assert any("(finished)" in m for m in logs)
    pd.testing.assert_frame_equal(rows(res), rows(res3))


def test_changed_param_never_silently_resumes(tiny, reference_run, tmp_path):
    res, ck = reference_run
    path = tmp_path / "checkpoint.pt"
    run(tiny, path)
    changed = tiny_run_config(rlt={**TINY_RLT, "beta": 1.0})
    res2, logs = run(tiny, path, cfg=changed)
    assert any("NOT resuming" in m and "starting fresh" in m for m in logs)
    assert res2["summary"]["params_hash"] != res["summary"]["params_hash"]
    assert load_checkpoint(path)["params_hash"] == res2["summary"]["params_hash"]
    assert len([r for r in res2["rows"] if r["phase"] == "train"]) == 4


def test_full_task_handoff_stores_only_critical_phase(tiny):
    """Full-task setting: the base policy drives until the critical-phase detector fires; only
    the steps after it reach the buffer. The untrained tiny VLA never gets there, so the base
    policy here is the scripted operator (a stand-in for a base VLA that does the easy part)."""
    _, vla, tok = tiny
    rcfg = run_config(tiny_run_config(), tok, 0)
    ro = make_rollout("ethernet", vla, tok, rcfg, "full", {"full_time_limit": 12.5})
    ro.base.act = lambda obs, instruction=None: ro.teleop.act(obs)
    flags = []
    step = ro.env.step

    def logged_step(a):
        out = step(a)
        flags.append(out[-1]["critical_phase"])
        return out

    ro.env.step = logged_step
    row = ro.episode(seed=0, setting="full", mode="warmup")
    first = flags.index(True)
    assert 0 < first < row["steps"] and row["critical_steps"] == row["steps"] - first - 1
    assert ro.buffer.num_steps == row["critical_steps"] > 0
    assert ro.buffer.num_added == -(-row["critical_steps"] // rcfg.stride)


# --- stages ------------------------------------------------------------------------------------


def invoke(main, args):
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def test_warmup_and_train_online_stages(tiny, tmp_path):
    import train_online as train_stage
    import warmup as warmup_stage

    vla_dir = tiny[0]
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"warmup": {"steps": 60, "env": {"critical_time_limit": 1.5}},
                                      "train_online": {**TINY_RUN, "episodes_critical": 2}}))
    p = ["--params", str(params), "--vla-dir", str(vla_dir)]
    invoke(warmup_stage.main, ["--task", "ethernet", *p, "--out-dir", str(tmp_path / "warmup"),
                               "--report-dir", str(tmp_path / "rep")])
    rep = json.loads((tmp_path / "rep" / "ethernet.json").read_text())
    assert rep["steps"] >= 60 and rep["transitions"] > 0
    invoke(train_stage.main, ["--task", "ethernet", "--seed", "0", *p, "--warmup-dir", str(tmp_path / "warmup"),
                              "--out-dir", str(tmp_path / "runs")])
    out = tmp_path / "runs" / "ethernet" / "0"
    ep = pd.read_parquet(out / "episodes.parquet")
    assert (ep["phase"] == "train").sum() == 2 and (ep["phase"] == "warmup").sum() == 0  # warmup came from the stage
    assert ep["cum_critical_seconds"].iloc[0] > rep["steps"] * 0.02  # counts the warmup data
    assert len(pd.read_parquet(out / "eval.parquet")) == 2  # the final round: final_eval_episodes
    m = json.loads((out / "metrics.json").read_text())
    assert m["done"] and "critical" in m["final_eval"] and (out / "checkpoint.pt").exists()
    # precision and critic health are results of the run
    assert m["precision"] == "fp32" and m["cpu_capability"]
    h = m["critic_health"]
    assert 0.0 <= h["target_clipped_frac_run"] <= 1.0 and h["td_targets_run"] > 0
    assert {"q_data", "mc_return", "q_minus_mc", "target_clipped_frac_now"} <= set(h)
    assert 0.0 <= m["train_intervention_rate"] <= 1.0 and len(m["intervention_rate_by_episode"]) == 2


def test_train_online_stage_stops_on_params_typo_before_work(tmp_path):
    import train_online as train_stage

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"train_online": {"rlt": {"btea": 0.1}}}))
    result = CliRunner().invoke(train_stage.main, ["--task", "ethernet", "--seed", "0", "--params", str(params),
                                                   "--vla-dir", str(tmp_path), "--out-dir", str(tmp_path / "runs")])
    assert result.exit_code != 0 and "btea" in result.output
    assert not (tmp_path / "runs").exists()


def test_divergence_stops_and_keeps_the_last_good_checkpoint(tiny, tmp_path, monkeypatch):
    from rlt.rl import agent as agent_mod

    path = tmp_path / "checkpoint.pt"
    orig, calls = agent_mod.RLTAgent.update, {"n": 0}

    def update(self, batch):
        calls["n"] += 1
        if self.num_critic_updates >= 290:  # in episode 3, after the episode-2 checkpoint (276 updates)
            raise FloatingPointError("RLTAgent: critic loss is nan")
        return orig(self, batch)

    monkeypatch.setattr(agent_mod.RLTAgent, "update", update)
    with pytest.raises(FloatingPointError, match="nan"):
        run(tiny, path)
    ck = load_checkpoint(path)
    assert ck["state"]["episode"] == 2 and not ck["state"]["done"]
    assert ck["agent"]["num_critic_updates"] < 290


# --- the asynchronous learner (rlt/rl/learner.py) ------------------------------------------


@pytest.mark.parametrize("mode", ["async", "async_split"])
def test_async_learner_keeps_the_budget_checkpoints_and_resumes(tiny, reference_run, tmp_path, mode):
    """learner: async trains in a second process (async_split: critic and actor updates in two);
    the rollout waits for it before evaluations and checkpoints, so every checkpoint holds exactly
    the budgeted updates (utd x transitions since learning started, half as many actor updates)
    and resumes like a synchronous one. Which weights act when depends on timing, so the rows are
    not compared with the synchronous run's."""
    cfg = tiny_run_config(learner=mode, async_max_lag=50)
    path = tmp_path / "checkpoint.pt"
    with pytest.raises(RunInterrupted):
        run(tiny, path, cfg=cfg, stop_after_episodes=3)
    ck = load_checkpoint(path)
    assert ck["state"]["episode"] == 2
    L = ck["state"]["learning"]
    assert L["updates"] == 200  # the initial burst
    budget = lambda ck: L["updates"] + cfg.rlt.utd_ratio * (ck["buffer"]["num_added"] - L["added"])
    assert ck["agent"]["num_critic_updates"] == budget(ck)
    assert ck["agent"]["num_actor_updates"] == budget(ck) // 2
    res, logs = run(tiny, path, cfg=cfg)
    assert any("resuming" in m and "episode 2" in m for m in logs)
    ck = load_checkpoint(path)
    assert ck["state"]["done"] and ck["agent"]["num_critic_updates"] == budget(ck)
    assert ck["agent"]["num_actor_updates"] == budget(ck) // 2
    assert res["summary"]["params_hash"] != reference_run[0]["summary"]["params_hash"]
    assert len([r for r in res["rows"] if r["phase"] == "train"]) == 4
    ev = pd.DataFrame(res["eval_rows"])
    assert sorted(ev["train_episode"].unique()) == [2, 4]
    assert (ev.groupby("train_episode")["critic_updates"].first().diff().dropna() > 0).all()


@pytest.mark.parametrize("mode", ["async", "async_split"])
def test_async_learner_error_reaches_the_rollout(mode):
    from rlt.rl.agent import RLTAgent
    from rlt.rl.config import RLTConfig
    from rlt.rl.learner import AsyncLearner, SplitLearner

    cfg = RLTConfig.from_dict({**TINY_RLT, "state_dim": 44})
    buf = ChunkReplayBuffer(100, 44, 14, cfg.chunk, cfg.stride, cfg.gamma)
    for t in range(30):
        buf.add(np.zeros(44), np.zeros(14), np.zeros((cfg.chunk, 14)), 0.0)
    buf.end_episode(np.zeros(44), terminated=True)
    cls = AsyncLearner if mode == "async" else SplitLearner
    learner = cls(RLTAgent(cfg), buf, np.random.default_rng(0), cfg, max_lag=0)
    learner.start(None, initial_updates=3)
    rows = buf.recent_transitions(len(buf))
    rows["reward"][:] = np.nan  # diverged targets: the learner's NaN check fires
    with pytest.raises(FloatingPointError, match="learner process.*critic loss"):
        # half the buffer is NaN now, so nearly every batch holds one; the split critic may first
        # use up to 4 batches its actor process prepared before the NaN arrived, and each chunk
        # owes it 5 more updates, so the second chunk surely meets one
        for _ in range(3):
            buf.append_transitions(rows)
            learner.after_chunk()
    assert not (learner.proc if mode == "async" else learner.procs)


def test_run_speed_is_the_training_episodes_robot_time_over_their_wall_time():
    """robot_seconds_per_wall_second counts the run's training episodes only: not robot_seconds
    (which includes the warmup stage's data) over the run's wall time (evaluations included)."""
    from rlt.rl.online import summarize_run

    rows = [{"phase": "warmup", "seconds": 4.0, "wall_seconds": 1.0, "success": False, "interventions": 0},
            {"phase": "train", "seconds": 10.0, "wall_seconds": 20.0, "success": True, "interventions": 1},
            {"phase": "train", "seconds": 6.0, "wall_seconds": 12.0, "success": False, "interventions": 0}]
    eval_rows = [{"task": "ethernet", "method": "rlt", "setting": "critical", "train_episode": 2, "success": True,
                  "steps": 200, "seconds": 4.0, "wall_seconds": 1.0}]
    result = {"rows": rows, "eval_rows": eval_rows, "summary": {"robot_seconds": 116.0, "wall_seconds": 48.0}}
    assert summarize_run(result)["robot_seconds_per_wall_second"] == pytest.approx(0.5)
