"""The single-step baselines (rlt/baselines/{sac,step_replay,hil_serl,pld}.py): the SAC agent on
toys, the Cal-QL term, RLPD's 50/50 sampler, and tiny real HIL-SERL / PLD runs in MuJoCo
(Ethernet, 10-step episodes, a randomly initialized ResNet-10, an untrained tiny VLA), and issue
19's protocol for both: the final round on evaluation_seeds with RLT's count, the base VLA at RLT's
re-planning cadence, x standardized with statistics of the demos / base rollouts, checkpointed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from rlt.baselines.common import data_states
from rlt.baselines.hil_serl import (ActionMap, HILSERLConfig, ImageProprioState, demo_buffer, load_demo_episodes,
                                    train_hil_serl)
from rlt.baselines.pld import PLDConfig, collect_pld_rollouts, make_pld_rollout, train_pld
from rlt.baselines.runner import BaselinesConfig
from rlt.baselines.sac import SACAgent, SACConfig
from rlt.baselines.step_replay import StepReplayBuffer, sample_mixed
from rlt.config import ConfigError, load_section
from rlt.data.demos import DatasetWriter, EpisodeData
from rlt.envs.base import CAMERAS
from rlt.envs.registry import make_env
from rlt.eval.vla_eval import EvalBaseConfig
from rlt.rl.online import TrainOnlineConfig, evaluation_seeds, with_images
from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.utils import config_from_dict
from rlt.vision.resnet10 import ResNet10, ResNet10Config
from rlt.vla.model import make_vla
from rlt.vla.policy import VLAPolicy

torch.set_num_threads(1)
PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
WALL = ["wall_seconds", "cum_wall_seconds"]
TINY_SAC = {"hidden_dims": [16, 16], "batch_size": 16}
TINY_ENV = {"critical_time_limit": 0.2}  # 10 control steps
# decisions every 2 steps (decision_every), no 0.5 m of progress -> the operator takes over at once
TINY_INTERVENTIONS = {"patience_chunks": 1, "takeover_chunks": 1, "min_progress": 0.5}
TINY_MODEL = {"image_size": 32, "d_model": 32, "n_layers": 1, "n_heads": 2, "expert_d_model": 32,
              "expert_layers": 1, "expert_heads": 2, "stem_channels": 8, "num_flow_steps": 2}


def frame(res, key="rows"):
    return pd.DataFrame(res[key]).drop(columns=WALL)


# --- SAC -------------------------------------------------------------------------------------


def test_sac_learns_a_1d_contextual_bandit():
    """r = 1 - 4 (a - 0.6 s)^2, one step per episode: the actor's mean must track 0.6 s."""
    cfg = SACConfig(state_dim=1, action_dim=1, hidden_dims=(32, 32), batch_size=64, actor_lr=3e-3, critic_lr=3e-3,
                    state_norm="none", seed=0)
    agent, buf, rng = SACAgent(cfg), StepReplayBuffer(1000, 1, 1, cfg.gamma), np.random.default_rng(0)
    for _ in range(400):
        s = rng.uniform(-1, 1, 1).astype(np.float32)
        a = agent.act(s)
        buf.add(s, a, 1.0 - 4.0 * float(a[0] - 0.6 * s[0]) ** 2, s, terminal=True)
        buf.end_episode()
        if len(buf) >= 64:
            info = agent.update(buf.sample(64, rng))
    ss = np.linspace(-1, 1, 9, dtype=np.float32)[:, None]
    err = np.abs(agent.act(ss, deterministic=True)[:, 0] - 0.6 * ss[:, 0])
    assert err.max() < 0.15, err
    assert np.isfinite(list(info.values())).all() and 0 < info["alpha"] < 1


def _offline_data(n=512, seed=0):
    """One-step episodes: data action 0.5 tanh(s[:2]), reward 1 (MC return 1)."""
    rng = np.random.default_rng(seed)
    S = rng.standard_normal((n, 4)).astype(np.float32)
    A = (0.5 * np.tanh(S[:, :2])).astype(np.float32)
    buf = StepReplayBuffer(n, 4, 2, 0.9)
    for s, a in zip(S, A):
        buf.add(s, a, 1.0, s, terminal=True)
        buf.end_episode()
    return S, A, buf


def test_calql_term_is_finite_and_pushes_ood_actions_down():
    S, A, buf = _offline_data()
    gaps = {}
    for alpha in (0.0, 0.1):
        agent = SACAgent(SACConfig(state_dim=4, action_dim=2, hidden_dims=(32, 32), batch_size=64, seed=0,
                                   critic_lr=3e-3))
        rng = np.random.default_rng(1)
        for _ in range(200):
            info = agent.update(buf.sample(64, rng), cql_alpha=alpha, update_actor=False)
        assert np.isfinite(list(info.values())).all()
        q_data = agent.q_values(S, A).mean()
        q_rand = agent.q_values(S, rng.uniform(-1, 1, A.shape)).mean()
        gaps[alpha] = q_data - q_rand
        assert abs(q_data - 1.0) < 0.2, (alpha, q_data)  # the data's value is kept
        if alpha:
            assert np.isfinite(info["cql/gap"]) and "cql/q_random" in info
    assert gaps[0.0] < 0.1 and gaps[0.1] > 0.3, gaps  # without CQL random actions look as good as the data


def test_sac_nan_is_named_and_state_dict_round_trips():
    S, A, buf = _offline_data(64)
    cfg = SACConfig(state_dim=4, action_dim=2, hidden_dims=(8, 8), batch_size=8, num_critics=3, num_min_critics=2)
    a, b = SACAgent(cfg), SACAgent(cfg)
    rng = np.random.default_rng(0)
    for _ in range(3):
        a.update(buf.sample(8, rng), cql_alpha=0.1)
    b.load_state_dict(a.state_dict())
    batch = buf.sample(8, rng)
    ia, ib = a.update(batch, cql_alpha=0.1), b.update(batch, cql_alpha=0.1)
    assert ia == ib
    bad = dict(batch, reward=torch.full_like(batch["reward"], float("nan")))
    with pytest.raises(FloatingPointError, match="critic loss"):
        a.update(bad)
    with pytest.raises(ValueError, match="config mismatch"):
        SACAgent(dataclasses.replace(cfg, gamma=0.5)).load_state_dict(a.state_dict())


def test_sac_td_target_stays_in_the_sparse_return_range():
    # The same guard as RLT's: a target ensemble predicting 50 cannot lift the targets above 1.
    S, A, buf = _offline_data(64)
    batch = buf.sample(32, np.random.default_rng(0))
    batch = dict(batch, terminal=torch.zeros_like(batch["terminal"]), reward=torch.zeros_like(batch["reward"]))
    targets = {}
    for hi in (1.0, float("inf")):
        agent = SACAgent(SACConfig(state_dim=4, action_dim=2, hidden_dims=(8, 8), batch_size=32, target_max=hi))
        with torch.no_grad():
            agent.critic_target.b_out.fill_(50.0)
        targets[hi] = agent.update(batch, cql_alpha=0.0)["critic/target"]
    assert 0.0 <= targets[1.0] <= 1.0 and targets[float("inf")] > 10.0
    with pytest.raises(ValueError, match="target_min"):
        SACConfig(target_min=1.0, target_max=1.0)


def test_sac_standardization_keeps_the_state_scale_and_is_frozen_and_saved():
    """Issue 19, point 5: a per-sample LayerNorm maps x and 2x to the same input; per-feature
    standardization with fixed statistics keeps them apart, in the actor and every critic."""
    S, A, buf = _offline_data(64)
    x = torch.tensor([[1.0, 2.0, 0.5, -1.0], [2.0, 4.0, 1.0, -2.0]])
    old = SACAgent(SACConfig(state_dim=4, action_dim=2, hidden_dims=(8, 8), state_norm="layer_norm"))
    torch.testing.assert_close(old.actor.norm(x)[0], old.actor.norm(x)[1])  # the scale is gone
    cfg = SACConfig(state_dim=4, action_dim=2, hidden_dims=(8, 8), batch_size=8)
    assert cfg.state_norm == "standardize"
    agent = SACAgent(cfg)
    agent.fit_state_normalization(S)
    mods = agent._standardizers()
    assert len(mods) == 3 and agent.state_normalization_fitted  # actor, critic, target critic
    for m in mods:
        torch.testing.assert_close(m.mean, torch.from_numpy(S.mean(0)))
        torch.testing.assert_close(m.std, torch.from_numpy(S.std(0, ddof=1)))
    assert not torch.allclose(agent.actor.norm(x)[0], agent.actor.norm(x)[1])
    for _ in range(3):
        agent.update(buf.sample(8, np.random.default_rng(0)))
    torch.testing.assert_close(agent.actor.norm.mean, torch.from_numpy(S.mean(0)))  # frozen by updates
    with pytest.raises(RuntimeError, match="already fitted"):
        agent.fit_state_normalization(S)
    restored = SACAgent(cfg)
    restored.load_state_dict(agent.state_dict())
    assert restored.state_normalization_fitted
    torch.testing.assert_close(restored.critic.norm.std, agent.critic.norm.std)
    with pytest.raises(ValueError, match="state_norm"):
        SACConfig(state_norm="batch_norm")


def test_configs_validate_fields_and_keys():
    with pytest.raises(ValueError, match="num_min_critics"):
        SACConfig(num_critics=2, num_min_critics=3)
    with pytest.raises(ValueError, match="residual_scale"):
        PLDConfig(residual_scale=-0.1)
    with pytest.raises(ValueError, match="state"):
        PLDConfig(state="pixels")
    with pytest.raises(ValueError, match="demo_fraction"):
        HILSERLConfig(demo_fraction=1.5)
    with pytest.raises(ConfigError, match="unknown key"):
        config_from_dict(HILSERLConfig, {"utd": 1})
    with pytest.raises(ConfigError, match="sac.hidden_dim"):
        config_from_dict(PLDConfig, {"sac": {"hidden_dim": [8]}})
    cfg = config_from_dict(PLDConfig, {"sac": {"num_critics": 4}, "residual_scale": 0.2, "interventions": {"enabled": False}})
    assert cfg.sac.num_critics == 4 and not cfg.interventions.enabled


# --- replay ----------------------------------------------------------------------------------


def test_step_replay_mc_return_and_state_dict():
    buf = StepReplayBuffer(10, 2, 3, gamma=0.5, with_base_action=True)
    for t, r in enumerate([0.0, 0.0, 1.0]):
        buf.add(np.full(2, t), np.zeros(3), r, np.full(2, t + 1), terminal=t == 2, base_action=np.ones(3),
                next_base_action=np.ones(3), intervention=t == 1)
    assert buf.get(0)["mc_return"] == 0.0  # unknown until the episode ends: a valid lower bound
    slots = buf.end_episode()
    np.testing.assert_allclose(buf.get(slots)["mc_return"], [0.25, 0.5, 1.0])
    assert buf.num_intervention_steps == 1
    other = StepReplayBuffer(10, 2, 3, gamma=0.5, with_base_action=True)
    other.load_state_dict(buf.state_dict())
    for k, v in buf.get(slots).items():
        np.testing.assert_array_equal(other.get(slots)[k], v, err_msg=k)


def test_mixed_sampler_is_50_50():
    demo, online = StepReplayBuffer(100, 2, 1, 0.9), StepReplayBuffer(100, 2, 1, 0.9)
    rng = np.random.default_rng(0)
    for i in range(50):
        demo.add(np.ones(2), [0.0], 0.0, np.ones(2), False)
    only_demo = sample_mixed(demo, online, 32, rng)  # online still empty
    assert only_demo["from_demo"].sum() == 32
    for i in range(70):
        online.add(-np.ones(2), [0.0], 0.0, -np.ones(2), False)
    b = sample_mixed(demo, online, 256, rng)
    assert b["from_demo"].sum() == 128
    np.testing.assert_array_equal(b["x"][:, 0] > 0, b["from_demo"] > 0)  # rows really come from each buffer
    assert sample_mixed(demo, online, 100, rng, demo_fraction=0.25)["from_demo"].sum() == 25


# --- HIL-SERL --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    """Two short 'successful' demos (random 32x32 images, last reward 1) in the real dataset layout."""
    root = tmp_path_factory.mktemp("demos") / "ethernet"
    w = DatasetWriter(root, "ethernet", "insert the ethernet cable into the port", fps=50.0, image_size=32)
    rng = np.random.default_rng(0)
    for T in (8, 6):
        action = rng.uniform(-0.2, 0.2, (T, 14)).astype(np.float32)
        action[:, 6], action[:, 13] = -1.0, 1.0  # left hand open, right hand holds the plug
        w.add(EpisodeData(task="ethernet", instruction="insert the ethernet cable into the port", setting="critical",
                          proprio=rng.standard_normal((T, 28)).astype(np.float32),
                          action=action, critical=np.ones(T, bool),
                          images={c: rng.integers(0, 256, (T, 32, 32, 3), dtype=np.uint8) for c in CAMERAS},
                          success=True))
    w.close()
    return root


def tiny_hil_serl(**kw) -> HILSERLConfig:
    d = {"sac": TINY_SAC, "demo_episodes": 2, "episodes_critical": 2, "initial_updates": 5, "utd_ratio": 1.0,
         "eval_every": 1, "eval_episodes": 1, "final_eval_episodes": 2, "image_size": 32, "env": TINY_ENV, "decision_every": 2,
         "interventions": TINY_INTERVENTIONS, **kw}
    return config_from_dict(HILSERLConfig, d)


def test_hil_serl_gripper_hold_and_learn():
    acts = np.zeros((5, 14), np.float32)
    acts[:, 6], acts[:, 13], acts[:, 0] = -1.0, 1.0, 0.3
    hold = ActionMap.from_demos("hold", [{"actions": acts}])
    assert hold.action_dim == 12 and hold.hold.tolist() == [-1.0, 1.0]
    a = hold.to_agent(acts[0])
    assert a.shape == (12,) and a[0] == pytest.approx(0.3)
    np.testing.assert_array_equal(hold.to_env(a), acts[0])
    learn = ActionMap.from_demos("learn", [])
    assert learn.action_dim == 14 and np.array_equal(learn.to_env(acts[0]), acts[0])
    acts[2:, 13] = -1.0  # the right hand opens halfway through: nothing constant to hold
    with pytest.raises(ValueError, match="gripper: learn"):
        ActionMap.from_demos("hold", [{"actions": acts}])


def test_hil_serl_tiny_run_is_real_and_deterministic(demo_root):
    resnet = ResNet10(ResNet10Config(width=8, image_size=32))
    logs = []
    runs = [train_hil_serl(tiny_hil_serl(), "ethernet", 0, resnet, log=logs.append, demo_root=demo_root)
            for _ in range(2)]
    res = runs[0]
    rows, ev, sm = frame(res), frame(res, "eval_rows"), res["summary"]
    assert list(rows["phase"]) == ["train", "train"] and list(ev["train_episode"]) == [1, 2, 2]
    # intermediate round: the first eval_episodes (1) seeds; final round: final_eval_episodes (2), both
    # eval_base's seeds
    assert ev["env_seed"].tolist() == evaluation_seeds("critical", 1) + evaluation_seeds("critical", 2)
    assert (rows["steps"] == 10).all() and rows["setting"].eq("critical").all()
    assert rows["interventions"].sum() >= 1 and sm["intervention_steps"] == rows["intervention_steps"].sum() > 0
    assert sm["transitions"] == 20 and sm["demo_transitions"] == 14
    assert sm["demo_buffer_transitions"] == 14 + sm["intervention_steps"]  # HIL-SERL: interventions join the demos
    assert sm["critic_updates"] == 5 + 20 == rows["critic_updates"].iloc[-1]  # UTD 1 on top of the demo updates
    assert sm["state_dim"] == 3 * 64 + 28 and sm["action_dim"] == 12 and sm["gripper_hold"] == [-1.0, 1.0]
    assert sm["done"]
    assert list(rows["cum_robot_seconds"]) == pytest.approx([0.2, 0.4])
    assert {"env_seed", "cum_critical_seconds", "failure", "critical_seconds"} <= set(rows.columns)
    assert all(torch.isfinite(v).all() for v in res["agent"]["actor"].values())
    pd.testing.assert_frame_equal(rows, frame(runs[1]))  # same seed -> same rows
    pd.testing.assert_frame_equal(ev, frame(runs[1], "eval_rows"))
    assert any("demo transitions" in m for m in logs)
    # x's statistics are the demo states' (not the interventions' that joined the demo buffer later)
    episodes = load_demo_episodes(demo_root, 2)
    p = np.concatenate([e["proprio"] for e in episodes])
    state = ImageProprioState(resnet, p.mean(0), p.std(0))
    demos = demo_buffer(episodes, state, ActionMap.from_demos("hold", episodes), 100, 0.99)
    X = data_states(demos.get(slice(0, len(demos))))
    assert len(X) == 14 + 12  # every demo state, and every next state but the terminal ones'
    cfg = tiny_hil_serl()
    agent = SACAgent(dataclasses.replace(cfg.sac, state_dim=state.state_dim, action_dim=12, seed=0))
    agent.load_state_dict(res["agent"])  # ... restored from the run's saved agent
    assert agent.state_normalization_fitted
    for m in agent._standardizers():
        np.testing.assert_allclose(m.mean.numpy(), X.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(m.std.numpy(), np.maximum(X.std(0, ddof=1), 1e-3), rtol=1e-5, atol=1e-6)


# --- PLD -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_vla():
    """An untrained tiny VLA whose action normalization holds the plug (grippers closed) and
    moves a little, plus an untrained RL token."""
    torch.manual_seed(0)
    vla = make_vla(TINY_MODEL, "cpu")
    mean = np.zeros(14)
    mean[[6, 13]] = 1.0
    vla.set_normalization(np.zeros(28), np.ones(28), mean, np.full(14, 0.05))
    tok = RLToken(RLTokenConfig.for_vla(vla.config, width=16, token_dim=8, n_heads=2, enc_layers=1, dec_layers=1))
    return vla, tok.eval()


def tiny_pld(**kw) -> PLDConfig:
    d = {"sac": TINY_SAC, "pretrain_episodes": 1, "pretrain_updates": 4, "episodes_critical": 2, "utd_ratio": 1.0,
         "eval_every": 2, "eval_episodes": 1, "final_eval_episodes": 2, "env": TINY_ENV, "decision_every": 2, "interventions": TINY_INTERVENTIONS, **kw}
    return config_from_dict(PLDConfig, d)


def test_pld_tiny_run_is_real_and_deterministic(tiny_vla):
    vla, tok = tiny_vla
    cfg = tiny_pld()
    runs = [train_pld(cfg, "ethernet", 0, vla, tok, log=lambda m: None) for _ in range(2)]
    res = runs[0]
    rows, ev, sm = frame(res), frame(res, "eval_rows"), res["summary"]
    assert list(rows["phase"]) == ["pretrain", "train", "train"] and list(ev["train_episode"]) == [2, 2]
    assert ev["env_seed"].tolist() == evaluation_seeds("critical", 2)  # the final round: eval_base's seeds
    assert (rows["steps"] == 10).all()
    assert sm["offline_transitions"] == 10 and sm["transitions"] == 20 and sm["pretrain_updates"] == 4
    assert sm["critic_updates"] == 4 + 20 and sm["state_dim"] == 8 + 28
    assert sm["intervention_steps"] > 0 and rows["interventions"].sum() >= 1
    assert list(rows["cum_robot_seconds"]) == pytest.approx([0.2, 0.4, 0.6])  # probe rollouts are robot data
    pd.testing.assert_frame_equal(rows, frame(runs[1]))  # same seed -> same rows
    pd.testing.assert_frame_equal(ev, frame(runs[1], "eval_rows"))
    # rollouts collected separately (a stage) give the same run; from another state kind they are refused
    ro = collect_pld_rollouts(cfg, "ethernet", 0, vla, tok, log=lambda m: None)
    pd.testing.assert_frame_equal(rows, frame(train_pld(cfg, "ethernet", 0, vla, tok, log=lambda m: None, rollouts=ro)))
    # x's statistics are those of the base rollouts (the Cal-QL data), restored from the saved agent
    offline = StepReplayBuffer(10, sm["state_dim"], 14, 0.99, with_base_action=True)
    offline.load_state_dict(ro["buffer"])
    X = data_states(offline.get(slice(0, len(offline))))
    agent = SACAgent(cfg.sac_config(sm["state_dim"], 0))
    agent.load_state_dict(res["agent"])
    for m in agent._standardizers():
        np.testing.assert_allclose(m.mean.numpy(), X.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(m.std.numpy(), np.maximum(X.std(0, ddof=1), 1e-3), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="recollect"):
        train_pld(tiny_pld(state="proprio"), "ethernet", 0, vla, tok, log=lambda m: None, rollouts=ro)


def _base_vla_actions(vla, seed: int) -> list[np.ndarray]:
    """The base VLA as eval_base runs it (re-planning every train_online.execute_steps = 10)."""
    env = make_env("ethernet", "critical", image_size=vla.config.image_size, render=False, **TINY_ENV)
    policy = VLAPolicy(vla, execute_steps=TrainOnlineConfig.execute_steps, instruction=env.instruction)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    actions, done = [], False
    while not done:
        actions.append(policy.act(with_images(env, obs)))
        obs, _, term, trunc, _ = env.step(actions[-1])
        done = term or trunc
    return actions


@pytest.mark.parametrize("state", ["rl_token", "proprio"])
def test_pld_residual_scale_zero_reproduces_the_base_vla(tiny_vla, state):
    vla, tok = tiny_vla
    want = _base_vla_actions(vla, seed=7)
    for scale in (0.0, 0.5):
        ro = make_pld_rollout(tiny_pld(residual_scale=scale, state=state, interventions={"enabled": False}),
                              "ethernet", 0, vla, tok)
        with torch.no_grad():  # a residual actor whose mean is far from zero
            for p in ro.agent.actor.parameters():
                p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
        for mode in ("eval", "train"):  # the actor's mean, and its samples
            got = []
            buf = ro_buffer(ro) if mode == "train" else None
            ro.episode(7, mode, buffer=buf, actions_out=got)
            assert len(got) == len(want)
            same = all(np.array_equal(g, w) for g, w in zip(got, want))
            assert same == (scale == 0.0), (scale, mode)
            if buf is not None:
                np.testing.assert_array_equal(buf.get(np.arange(len(buf)))["base_action"], np.stack(want))


def ro_buffer(ro):
    return StepReplayBuffer(100, ro.state.state_dim, 14, 0.99, with_base_action=True)


# --- issue 19's protocol -----------------------------------------------------------------------------


def test_params_give_hil_serl_and_pld_rlts_final_round_and_cadence():
    """The baselines section of params.yaml: a final round of eval_base's 50 critical-phase episodes
    (RLT's final round), and PLD's base VLA re-planning at eval_base's / train_online's cadence."""
    cfg = load_section(PARAMS, "baselines", BaselinesConfig)
    base, online = load_section(PARAMS, "eval_base", EvalBaseConfig), load_section(PARAMS, "train_online",
                                                                                  TrainOnlineConfig)
    for m in ("hil_serl", "pld"):
        assert cfg.config(m).final_eval_episodes == online.final_eval_episodes == base.episodes_critical == 50
        assert cfg.config(m).sac.state_norm == "standardize"
    assert cfg.config("pld").execute_steps == base.execute_steps == online.execute_steps == 10


def test_pld_base_replans_at_the_configs_cadence(tiny_vla):
    vla, tok = tiny_vla
    cfg = tiny_pld(env={"critical_time_limit": 0.4}, interventions={"enabled": False})  # 20 control steps
    assert cfg.execute_steps == TrainOnlineConfig.execute_steps == 10
    ro = make_pld_rollout(cfg, "ethernet", 0, vla, tok)
    assert ro.base.execute_steps == cfg.execute_steps
    row = ro.episode(7, "eval")
    assert row["steps"] == 20 and ro.base.num_replans == 2  # at steps 0 and 10 (it was 1, every 20)
