"""DSRL (rlt/baselines/dsrl.py) and DAgger (rlt/baselines/dagger.py) on a tiny VLA + RL token
with real MuJoCo (Ethernet, 1.5 s time limit).

As in tests/test_online.py the tiny VLA is untrained and its action normalization (grippers
closed, tiny std) makes it hold the plug and hover, so episodes time out and the operator's
no-progress rule fires: interventions, their recording (DAgger) and their exclusion from the
noise-space replay (DSRL) are all exercised. Issue 19's protocol: the final round on
evaluation_seeds with RLT's count, DAgger's VLA at RLT's re-planning cadence, DSRL's state
statistics from its warmup data, frozen and saved with its agent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from rlt.baselines.common import data_states
from rlt.baselines.dagger import DAggerConfig, DAggerRollout, MixtureDataset, train_dagger
from rlt.baselines.dsrl import DSRLConfig, DSRLRollout, NoiseSteeredVLA, train_dsrl
from rlt.baselines.runner import BaselinesConfig
from rlt.config import load_section
from rlt.data.demos import DatasetWriter, EpisodeData
from rlt.envs.registry import make_env
from rlt.eval.vla_eval import EvalBaseConfig
from rlt.rl.agent import RLTAgent
from rlt.rl.online import WARMUP_SEED_BASE, TrainOnlineConfig, evaluation_seeds, with_images
from rlt.utils import config_from_dict, state_dict_hash
from rlt.vla.dataset import ChunkDataset
from rlt.vla.model import CAMERAS
from rlt.vla.policy import obs_to_batch
from test_online import save_tiny_pair

torch.set_num_threads(1)
PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
HITL = {"interventions": {"patience_chunks": 2, "takeover_chunks": 2}, "env": {"critical_time_limit": 1.5}}
TINY_DSRL = {**HITL, "episodes_critical": 2, "warmup_steps": 60, "initial_updates": 20, "utd_ratio": 1,
             "batch_size": 16, "hidden_dims": [32, 32], "eval_every": 1, "eval_episodes": 1, "final_eval_episodes": 2}
TINY_DAGGER = {**HITL, "episodes_critical": 2, "finetune_steps": 2, "finetune_batch_size": 4, "eval_episodes": 1,
               "final_eval_episodes": 2}
WALL = ["wall_seconds", "cum_wall_seconds"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A saved (VLA, RL token) pair, loaded back with its hashes (grippers closed, tiny std)."""
    return save_tiny_pair(tmp_path_factory.mktemp("tiny_vla"))


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    """Two short 32x32 ethernet demo episodes (real renders)."""
    root = tmp_path_factory.mktemp("demos") / "ethernet"
    env = make_env("ethernet", "critical", image_size=32, render=True)
    w = DatasetWriter(root, "ethernet", env.instruction, fps=50.0, image_size=32)
    rng = np.random.default_rng(0)
    for ep in range(2):
        obs, _ = env.reset(seed=ep)
        frames, prop, act = {c: [] for c in CAMERAS}, [], []
        for _ in range(8):
            a = np.clip(0.3 * rng.standard_normal(14), -1, 1).astype(np.float32)
            for c in CAMERAS:
                frames[c].append(obs[c])
            prop.append(obs["proprio"])
            act.append(a)
            obs, *_ = env.step(a)
        w.add(EpisodeData("ethernet", env.instruction, "critical", np.stack(prop), np.stack(act), np.ones(8, bool),
                          {c: np.stack(v) for c, v in frames.items()}, True))
    env.close()
    return w.close()


def rows(res, key="rows"):
    return pd.DataFrame(res[key]).drop(columns=WALL)


ROW_KEYS = {"task", "method", "seed", "setting", "episode", "phase", "success", "failure", "steps", "seconds",
            "critical_steps", "critical_seconds", "interventions", "intervention_steps", "wall_seconds", "env_seed",
            "cum_robot_seconds", "cum_critical_seconds", "critic_updates", "cum_wall_seconds"}


# --- DSRL ----------------------------------------------------------------------------------------


def test_dsrl_noise_latent_steers_the_vla_chunk(tiny):
    vla, tok = tiny
    env = make_env("ethernet", "critical", image_size=32, render=False)
    obs, _ = env.reset(seed=0)
    obs = with_images(env, obs)
    steer = NoiseSteeredVLA(vla, tok, env.instruction)
    x, memory = steer.observe(obs)
    assert x.shape == (steer.state_dim,) == (16 + 28,)
    w1, w2 = np.full(14, 0.8, np.float32), np.full(14, -0.8, np.float32)
    noise = steer.repeat_latent(w1)
    assert noise.shape == (1, 50, 14) and torch.equal(noise[0], torch.from_numpy(w1).expand(50, 14))
    c1 = steer.chunk(memory, w1)
    np.testing.assert_array_equal(c1, steer.chunk(memory, w1.copy()))  # same w -> same chunk
    want = vla.sample_chunk(obs_to_batch(obs, env.instruction), noise=noise)[0].numpy()
    np.testing.assert_allclose(c1, want, atol=1e-6)  # one backbone pass == VLA.sample_chunk
    diff = np.abs(c1 - steer.chunk(memory, w2))
    # different w -> different chunk: in normalized units the flow moves with the noise; the tiny
    # VLA's std of 0.01 shrinks that in env units, so compare against that scale
    assert diff.max() > 1e-3 and c1.shape == (50, 14)
    # the wider-latent variant: row j of w fills steps 5j..5j+4
    wide = NoiseSteeredVLA(vla, tok, env.instruction, latent_steps=10)
    w = np.arange(140, dtype=np.float32)
    n = wide.repeat_latent(w)[0]
    assert wide.latent_dim == 140 and torch.equal(n[5:10], torch.from_numpy(w[14:28]).expand(5, 14))
    with pytest.raises(ValueError, match="latent_steps"):
        NoiseSteeredVLA(vla, tok, env.instruction, latent_steps=7)
    env.close()


def dsrl_run(tiny, **kw):
    vla, tok = tiny
    logs = []
    cfg = config_from_dict(DSRLConfig, {**TINY_DSRL, **kw})
    return train_dsrl(cfg, "ethernet", 0, vla, tok, log=logs.append), logs


@pytest.fixture(scope="module")
def dsrl_result(tiny):
    return dsrl_run(tiny)


def test_dsrl_runs_real_updates_and_writes_rows(dsrl_result):
    res, logs = dsrl_result
    tr = pd.DataFrame(res["rows"])
    assert set(tr.columns) == ROW_KEYS
    assert list(tr["phase"]) == ["warmup", "train", "train"] and set(tr["method"]) == {"dsrl"}
    assert tr["interventions"].iloc[1:].sum() > 0  # the hovering VLA gets corrected
    s = res["summary"]
    assert s["critic_updates"] > 20 and s["actor_updates"] == s["critic_updates"] // 2
    assert tr["critic_updates"].iloc[-1] > tr["critic_updates"].iloc[0] == 0
    # every stored transition is one latent decision: operator segments are never stored
    assert s["transitions"] == s["decisions"]["warmup"] + s["decisions"]["train"]
    ev = pd.DataFrame(res["eval_rows"])
    assert set(ev.columns) == ROW_KEYS | {"train_episode"}
    assert list(ev["train_episode"]) == [1, 2, 2] and (ev["interventions"] == 0).all()
    # intermediate round: the first eval_episodes (1) seeds; final round: final_eval_episodes (2), both
    # eval_base's seeds (RLT's final round)
    assert ev["env_seed"].tolist() == [1_000_000] + evaluation_seeds("critical", 2) == [1_000_000, 1_000_000, 1_000_001]
    assert any("learning starts" in m for m in logs)
    actor = res["agent"]["actor"]
    assert all(torch.isfinite(v).all() for v in actor.values())


def test_dsrl_state_statistics_are_the_warmup_datas_and_saved(tiny, dsrl_result):
    """DSRL fits x's standardizer on its warmup states at learning start (not on a first batch),
    keeps them through training, and its saved agent restores them."""
    vla, tok = tiny
    res, _ = dsrl_result
    cfg = config_from_dict(DSRLConfig, TINY_DSRL)
    ro = DSRLRollout(cfg, "ethernet", 0, vla, tok)  # the warmup again: same seeds, same latents
    ep = steps = 0
    while steps < cfg.warmup_steps:
        steps += ro.episode(WARMUP_SEED_BASE + ep, "warmup")["steps"]
        ep += 1
    X = data_states(ro.buffer.get(slice(0, len(ro.buffer))))
    assert cfg.agent_config(ro.steer.state_dim, ro.steer.latent_dim, 0).state_norm == "standardize"
    agent = RLTAgent(ro.agent_cfg)
    agent.load_state_dict(res["agent"])
    mods = agent._standardizers()
    assert len(mods) == 5 and agent.state_normalization_fitted  # actor, 2 critics, 2 target critics
    for m in mods:
        np.testing.assert_allclose(m.mean.numpy(), X.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(m.std.numpy(), np.maximum(X.std(0, ddof=1), 1e-3), rtol=1e-5, atol=1e-6)


def test_dsrl_takeover_closes_the_noise_segment(tiny):
    vla, tok = tiny
    cfg = config_from_dict(DSRLConfig, {**TINY_DSRL, "warmup_steps": 0})
    ro = DSRLRollout(cfg, "ethernet", 0, vla, tok)
    row = ro.episode(123, "train")
    buf = ro.buffer
    assert row["interventions"] >= 1 and buf.num_intervention_steps == 0
    assert buf.num_added == ro.decisions["train"] and buf.num_steps == ro.decisions["train"]
    d = buf.get(np.arange(len(buf)))
    # each takeover closes the noise-space segment before it (truncated: bootstrap from the takeover
    # state), the time limit closes the last one if DSRL was driving; nothing is terminal here
    assert (d["terminal"] == 0).all() and buf.num_episodes in (row["interventions"], row["interventions"] + 1)
    np.testing.assert_allclose(d["discount"], cfg.gamma ** cfg.execute_steps, rtol=1e-6)
    assert np.abs(d["action"]).max() <= 1.0 and d["action"].shape[1:] == (1, 14)


def test_dsrl_same_seed_same_rows(tiny, dsrl_result):
    again, _ = dsrl_run(tiny)
    pd.testing.assert_frame_equal(rows(dsrl_result[0]), rows(again))
    pd.testing.assert_frame_equal(rows(dsrl_result[0], "eval_rows"), rows(again, "eval_rows"))
    assert state_dict_hash(dsrl_result[0]["agent"]["actor"]) == state_dict_hash(again["agent"]["actor"])


@pytest.mark.parametrize("key,value", [("noise_scale", 0.0), ("execute_steps", 0), ("gamma", 1.5),
                                       ("utd_ratio", 0), ("episodes_critical", -1)])
def test_dsrl_config_errors_name_the_field(key, value):
    with pytest.raises(ValueError, match=key):
        config_from_dict(DSRLConfig, {key: value})
    with pytest.raises(ValueError, match="noise_scal"):
        config_from_dict(DSRLConfig, {"noise_scal": 1.0})
    with pytest.raises(ValueError, match="env"):
        DSRLConfig(env={"time_limit": 3})


# --- DAgger --------------------------------------------------------------------------------------


def test_dagger_dataset_holds_the_operators_executed_frames(tiny):
    vla, _ = tiny
    cfg = config_from_dict(DAggerConfig, TINY_DAGGER)
    ro = DAggerRollout(cfg, "ethernet", vla)
    seen = []  # what the operator saw and did, at the moment it acted
    act = ro.teleop.act

    def spy_act(obs):
        a = act(obs)
        seen.append((ro.env.render_cameras(), np.asarray(obs["proprio"]).copy(), a.copy()))
        return a

    executed = []
    step = ro.env.step

    def spy_step(a):
        executed.append(np.asarray(a).copy())
        return step(a)

    ro.teleop.act, ro.env.step = spy_act, spy_step
    row, segs = ro.episode(7, "train")
    assert row["interventions"] >= 1 and len(segs) == row["interventions"]
    n = sum(len(g["actions"]) for g in segs)
    assert n == row["intervention_steps"] == len(seen) > 0
    acts = np.concatenate([g["actions"] for g in segs])
    np.testing.assert_array_equal(acts, np.stack([s[2] for s in seen]))
    np.testing.assert_array_equal(np.concatenate([g["proprio"] for g in segs]), np.stack([s[1] for s in seen]))
    imgs = np.concatenate([g["images"] for g in segs])
    np.testing.assert_array_equal(imgs, np.stack([np.stack([s[0][c] for c in CAMERAS]) for s in seen]))
    # ... and they are the actions the env executed at those steps
    for g in segs:
        np.testing.assert_array_equal(g["actions"], np.stack(executed[g["start_step"]:g["start_step"] + len(g["actions"])]))
    # ChunkDataset labels: the next 50 operator actions, padded with the last and masked past the takeover
    ds = ChunkDataset(segs, chunk_size=50)
    s0 = ds[0]
    T = len(segs[0]["actions"])
    np.testing.assert_array_equal(s0["actions"][:T], segs[0]["actions"])
    assert s0["action_mask"].sum() == T and (s0["actions"][T:] == segs[0]["actions"][-1]).all()


def test_mixture_weight():
    ep = lambda T, v: {"images": np.zeros((T, 3, 8, 8, 3), np.uint8), "proprio": np.zeros((T, 28), np.float32),  # noqa: E731
                       "actions": np.full((T, 14), v, np.float32), "instruction": "x"}
    demos, inter = ChunkDataset([ep(30, 0.0)], 50), ChunkDataset([ep(5, 1.0)], 50)
    mix = MixtureDataset(demos, inter, 0.5, seed=0)
    assert len(mix) == 60 and mix.intervention_fraction == 0.5
    assert sum(mix[i]["actions"][0, 0] == 1.0 for i in range(len(mix))) == 30
    assert len(MixtureDataset(demos, None, 0.5)) == 30 and len(MixtureDataset(demos, inter, 0.0)) == 30


def dagger_run(tiny, demo_root, **kw):
    vla, _ = tiny
    cfg = config_from_dict(DAggerConfig, {**TINY_DAGGER, **kw})
    return train_dagger(cfg, "ethernet", 0, vla, demo_root, log=lambda m: None)


def test_dagger_fine_tunes_on_interventions_and_evaluates(tiny, demo_root):
    vla, _ = tiny
    base = state_dict_hash(vla.state_dict())
    res = dagger_run(tiny, demo_root)
    assert state_dict_hash(vla.state_dict()) == base == vla.checkpoint_hash  # the base VLA is untouched
    ft = res["vla"]
    assert ft.checkpoint_hash == state_dict_hash(ft.state_dict()) != base
    s = res["summary"]
    assert s["intervention_frames"] > 0 and s["intervention_frames"] == s["intervention_steps"]
    assert s["demo_frames"] == 16 and s["finetune_steps"] == 2 and np.isfinite(s["finetune_loss_final"])
    assert 0.4 < res["history"][0]["intervention_fraction"] < 0.6
    tr, ev = pd.DataFrame(res["rows"]), pd.DataFrame(res["eval_rows"])
    assert set(tr.columns) == ROW_KEYS and set(ev.columns) == ROW_KEYS | {"train_episode"}
    assert list(tr["phase"]) == ["train", "train"] and list(ev["train_episode"]) == [2, 2]
    assert tr["env_seed"].tolist() == [2_000_000, 2_000_001]
    assert ev["env_seed"].tolist() == evaluation_seeds("critical", 2)  # the final round: eval_base's seeds
    # same seed -> same rows and the same fine-tuned weights
    again = dagger_run(tiny, demo_root)
    pd.testing.assert_frame_equal(rows(res), rows(again))
    pd.testing.assert_frame_equal(rows(res, "eval_rows"), rows(again, "eval_rows"))
    assert again["vla"].checkpoint_hash == ft.checkpoint_hash


def test_dagger_rounds_retrain_on_aggregate(tiny, demo_root):
    res = dagger_run(tiny, demo_root, rounds=2)
    assert [h["round"] for h in res["history"]] == [0, 1]
    ev = pd.DataFrame(res["eval_rows"])
    assert list(ev["train_episode"]) == [1, 2, 2]  # eval_episodes after round 0, final_eval_episodes after 1
    assert ev["env_seed"].tolist() == evaluation_seeds("critical", 1) + evaluation_seeds("critical", 2)


@pytest.mark.parametrize("key,value", [("intervention_weight", 1.0), ("rounds", 0), ("rule_every", 0),
                                       ("finetune_steps", 0), ("demo_settings", ["half"])])
def test_dagger_config_errors_name_the_field(key, value):
    with pytest.raises(ValueError, match=key.replace("finetune_", "")):
        config_from_dict(DAggerConfig, {key: value})
    with pytest.raises(ValueError, match="round"):
        config_from_dict(DAggerConfig, {"roundz": 2})


# --- issue 19's protocol -----------------------------------------------------------------------------


def test_params_give_dsrl_and_dagger_rlts_final_round_and_cadence():
    """The baselines section of params.yaml: a final round of eval_base's 50 critical-phase episodes
    (RLT's final round), DAgger's VLA and DSRL's decisions at eval_base's / train_online's cadence."""
    cfg = load_section(PARAMS, "baselines", BaselinesConfig)
    base, online = load_section(PARAMS, "eval_base", EvalBaseConfig), load_section(PARAMS, "train_online",
                                                                                  TrainOnlineConfig)
    for m in ("dsrl", "dagger"):
        assert cfg.config(m).final_eval_episodes == online.final_eval_episodes == base.episodes_critical == 50
        assert cfg.config(m).execute_steps == base.execute_steps == online.execute_steps == 10


def test_dagger_replans_at_the_configs_cadence(tiny):
    vla, _ = tiny
    cfg = config_from_dict(DAggerConfig, TINY_DAGGER)
    assert cfg.execute_steps == TrainOnlineConfig.execute_steps == 10
    ro = DAggerRollout(cfg, "ethernet", vla)
    assert ro.policy.execute_steps == cfg.execute_steps
    row, _ = ro.episode(7, "eval")
    assert ro.policy.num_replans == -(-row["steps"] // 10) > 1  # one VLA chunk per 10 steps (was per 20)
    ro.set_policy(vla)  # a fine-tuned policy gets the same cadence
    assert ro.policy.execute_steps == cfg.execute_steps
