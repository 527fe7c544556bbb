"""Corrective data from learner rollouts (rlt.data.relabel): the operator takes over from states the
learner led it to (replayed exactly) or labels every state the learner visits; the learner keeps the
base's cadence; the episodes land in the corpus layout."""

from __future__ import annotations

import numpy as np
import pytest

from rlt.data.collect import run_teleop_episode
from rlt.data.relabel import (RelabelConfig, learner_end, relabel_rollouts, run_relabelled_episode, run_takeover,
                               takeover_points)
from rlt.eval.vla_eval import PhaseCadence, RenderOnReplan
from rlt.envs.registry import make_env
from rlt.vla.checkpoint import save_vla
from rlt.vla.demos import load_training_episodes
from rlt.vla.model import VLA, VLAConfig
from rlt.vla.policy import VLAPolicy

TINY = dict(image_size=16, chunk_size=8, expert_steps_per_token=4, d_model=32, n_layers=1, n_heads=2,
            expert_d_model=32, expert_layers=1, expert_heads=2, stem_channels=8)


class CountingPolicy(VLAPolicy):
    """A VLAPolicy that records at which steps it planned a chunk, and what it did."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.plans, self.calls, self.actions = [], 0, []

    def act(self, obs, instruction=None):
        if self.chunk is None or self.index >= self.execute_steps:
            assert "base" in obs  # it is given the cameras whenever it plans
            self.plans.append(self.calls)
        self.calls += 1
        self.actions.append(super().act(obs, instruction))
        return self.actions[-1]


def tiny_learner():
    """A seeded untrained tiny VLA, an unrendered critical-phase Ethernet env at its image size, and
    a CountingPolicy of it re-planning every 4 steps."""
    import torch

    torch.manual_seed(0)
    vla = VLA(VLAConfig(**TINY))
    return vla, make_env("ethernet", "critical", image_size=16, render=False), CountingPolicy(vla, execute_steps=4)


def test_with_the_operator_driving_every_chunk_it_is_the_operator_corpus():
    env = make_env("ethernet", "critical", image_size=16, render=False)
    cfg = RelabelConfig(mode="relabel", operator_share=1.0, image_stride=3, execute_steps=4, approach_execute_steps=2)
    policy = VLAPolicy(VLA(VLAConfig(**TINY)), execute_steps=4)
    r, extra = run_relabelled_episode(env, policy, cfg, 11, 12)
    ref = run_teleop_episode(env, cfg.teleop, 11, 12, record=True, image_stride=3, label="intended")
    env.close()
    assert extra["operator_steps"] == r.steps == ref.steps and policy.num_replans == 0
    np.testing.assert_array_equal(r.frames.action, ref.frames.action)
    np.testing.assert_array_equal(r.frames.proprio, ref.frames.proprio)
    np.testing.assert_array_equal(r.frames.goal, ref.frames.goal)
    np.testing.assert_array_equal(r.frames.images["base"], ref.frames.images["base"])


def test_the_learner_drives_at_the_base_cadence_and_the_operator_labels(tmp_path):
    import torch

    vla, env, policy = tiny_learner()
    cfg = RelabelConfig(mode="relabel", operator_share=0.0, execute_steps=4, approach_execute_steps=2, image_stride=2)
    with torch.no_grad():
        r, extra = run_relabelled_episode(env, policy, cfg, 5, 6)
    env.close()
    assert extra["operator_steps"] == 0 and extra["handed_over"]  # the critical reset is latched at once
    # the critical-phase detector is latched from the first step: a chunk every 4 steps
    assert policy.plans == list(range(0, r.steps, 4))
    assert r.frames.action.shape == (r.steps, 14) and r.frames.goal.shape == (r.steps, 12)
    assert len(r.frames.image_frames) == len(range(0, r.steps, 2))
    # the labels are the operator's, not what the (untrained) learner did
    assert np.isfinite(r.frames.action).all() and len(policy.actions) == r.steps
    assert np.abs(r.frames.action - np.stack(policy.actions)).max() > 0.1


def test_a_takeover_replays_the_learner_and_records_the_operator_from_there(tmp_path):
    import torch

    vla, env, policy = tiny_learner()
    actor = PhaseCadence(RenderOnReplan(policy, env), policy, env, 2)
    cfg = RelabelConfig(execute_steps=4, approach_execute_steps=2, image_stride=3, record_steps=12, chunk_size=8,
                        takeovers=2, takeover_window=20)
    with torch.no_grad():
        actions, outcome = learner_end(env, actor, 5, 6 + 2)
        again, outcome2 = learner_end(env, actor, 5, 6 + 2)
        assert outcome == outcome2 and np.array_equal(np.stack(actions), np.stack(again))  # reproducible
        end = len(actions)
        at = takeover_points(cfg, end, 6)
        assert len(at) == 2 and all(max(0, end - 20) <= a < end for a in at)
        # the learner's own state at the takeover step, by running the learner again
        obs, _ = env.reset(seed=5)
        actor.reset(6 + 2)
        for _ in range(at[0]):
            obs = env.step(actor.act(obs))[0]
        r = run_takeover(env, actions[:at[0]], cfg, 5, 6)  # its replayed actions reach the same state
    env.close()
    np.testing.assert_array_equal(r.frames.proprio[0], obs["proprio"])
    assert r.steps <= cfg.record_steps + cfg.chunk_size - 1
    assert list(r.frames.image_frames) == [k for k in range(0, min(r.steps, 12), 3)]

    save_vla(vla, tmp_path / "vla.pt")
    for mode, full in (("takeover", 1), ("relabel", 0)):  # (an untrained learner's full episode is long)
        out = tmp_path / mode / "ethernet"
        rep = relabel_rollouts(tmp_path / "vla.pt", "ethernet",
                               RelabelConfig(mode=mode, episodes_critical=1, episodes_full=full, operator_share=0.5,
                                             takeovers=2, record_steps=10, chunk_size=8, execute_steps=4,
                                             approach_execute_steps=2), out)
        per_seed = 2 if mode == "takeover" else 1
        assert [rep["settings"][s]["episodes"] for s in ("critical", "full")] == [per_seed, per_seed * full]
        eps = load_training_episodes(out)
        assert sorted(e["setting"] for e in eps) == ["critical"] * per_seed + ["full"] * per_seed * full
        assert sum(len(e["actions"]) for e in eps) == sum(s["frames"] for s in rep["settings"].values())


def test_bad_relabel_config_is_refused_before_any_rollout(tmp_path):
    for bad in ({"operator_share": 1.5}, {"label": "teacher"}, {"approach_execute_steps": 0},
                {"episodes_full": -1}, {"image_stride": 0}, {"mode": "dart"}, {"takeovers": 0}):
        with pytest.raises(ValueError):
            RelabelConfig(**bad)
    with pytest.raises(FileNotFoundError, match="no VLA checkpoint"):
        relabel_rollouts(tmp_path / "missing.pt", "ethernet", RelabelConfig(), tmp_path / "r")
    save_vla(VLA(VLAConfig(**TINY)), tmp_path / "vla.pt")
    with pytest.raises(ValueError, match="chunks of 8"):
        relabel_rollouts(tmp_path / "vla.pt", "ethernet", RelabelConfig(), tmp_path / "r")  # C = 10 > 8
    assert not (tmp_path / "r").exists()
