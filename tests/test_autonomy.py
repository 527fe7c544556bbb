"""The learned handoff and reward (rlt.autonomy) on a tiny VLA and real MuJoCo episodes: labels
come from the demos' phase and reward columns, the hysteresis waits for k positives in a row, and
the checks stop degenerate classifiers (always / never) with a message naming them."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from conftest import load_benchmark

from rlt.autonomy import (
    ClassifierConfig,
    HandoffConfig,
    HandoffDetector,
    RewardConfig,
    SuccessReward,
    check_handoff,
    check_precision,
    episodes_from_demos,
    handoff_metrics,
    load_classifier,
    record_episode,
    reward_metrics,
    train_handoff,
    train_reward,
)
from rlt.autonomy.classifiers import episode_probs
from rlt.autonomy.handoff import fire_frame, handoff_labels
from rlt.autonomy.reward import reward_labels
from rlt.data.collect import DemosConfig, generate_demos
from rlt.data.demos import load_dataset
from rlt.envs.registry import make_env
from rlt.vla.checkpoint import save_vla
from rlt.vla.model import VLAConfig, make_vla
from rlt.vla.policy import obs_to_batch

TINY = dict(d_model=32, n_layers=1, n_heads=2, expert_d_model=32, expert_layers=1, expert_heads=2, stem_channels=8,
            num_flow_steps=2)
FAST = ClassifierConfig(hidden=16, steps=30, batch_size=64)


class Constant:
    """A degenerate classifier: the same probability for every frame."""

    def __init__(self, p: float, name: str):
        self.p, self.name = p, name

    def prob(self, batch):
        return np.full(len(batch["instruction"]), self.p)


class Lookup:
    """A perfect classifier for known frames: their label, found by their proprio."""

    def __init__(self, name, episodes, labels):
        self.name = name
        self.table = {row.tobytes(): bool(y) for ep in episodes for row, y in zip(ep.proprio, labels(ep))}

    def prob(self, batch):
        return np.array([float(self.table[row.tobytes()]) for row in np.asarray(batch["proprio"], np.float32)])


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    torch.manual_seed(0)
    vla = make_vla(VLAConfig(image_size=32, **TINY), device="cpu").eval()
    path = tmp_path_factory.mktemp("vla") / "vla.pt"
    save_vla(vla, path)
    full = make_env("ethernet", "full", image_size=32, render=False)
    crit = make_env("ethernet", "critical", image_size=32, render=False)
    train = [record_episode(full, "teleop", 1, 1, stride=10, hold_steps=20),
             record_episode(crit, "teleop", 3, 3, stride=10, hold_steps=20),
             record_episode(crit, "push_only", 4, stride=2, max_steps=40)]
    held = [record_episode(full, "teleop", 2, 2, stride=10, hold_steps=20),
            record_episode(crit, "lateral_servo", 5, stride=2, max_steps=40)]
    return SimpleNamespace(vla=vla, path=path, env=crit, train=train, held=held,
                           handoff=train_handoff(vla, train, FAST), reward=train_reward(vla, train, FAST))


def test_recorded_episodes_carry_the_privileged_labels(world):
    ep = world.held[0]  # the operator's full-task episode: grasp, then the critical phase, then success
    assert ep.setting == "full" and 0 < ep.grasp_step < ep.critical_step
    assert np.array_equal(ep.critical, ep.steps >= ep.critical_step)
    assert ep.success[-1] and ep.success.sum() >= 2  # the success frame and the held-still frames after it
    assert not world.held[1].success.any() and world.held[1].source == "lateral_servo"  # a near miss


def test_an_always_success_reward_fails_the_precision_check(world):
    cfg = RewardConfig(min_precision=0.9)
    with pytest.raises(ValueError, match=r"'always-success': precision 0\.\d+ .* below min_precision 0\.9"):
        check_precision(Constant(1.0, "always-success"), world.held, cfg)
    with pytest.raises(ValueError, match="'never-success' never says success"):
        check_precision(Constant(0.0, "never-success"), world.held, cfg)
    perfect = check_precision(Lookup("perfect", world.held, reward_labels), world.held, cfg)["all"]
    assert perfect["precision"] == perfect["recall"] == 1.0 and perfect["false_positive_rate"] == 0.0
    # the always-success model also gives +1 for the near miss (an episode that never succeeds)
    always = reward_metrics(Constant(1.0, "always"), world.held, 0.5)
    assert always["all"]["false_success_episodes"] == always["all"]["failed_episodes"] == 1
    assert always["all"]["premature_success_episodes"] == 1 and always["all"]["false_positive_rate"] == 1.0
    learned = reward_metrics(world.reward, world.held, 0.5)
    assert set(learned) == {"model", "threshold", "all", "ethernet"}
    assert learned["all"]["frames"] == sum(map(len, world.held))
    obs, _ = world.env.reset(seed=7)
    obs = {**obs, **world.env.render_cameras()}
    assert SuccessReward(Constant(0.9, "c"), 0.5)(obs, world.env.instruction) == (1.0, True)
    p = float(world.reward.prob(obs_to_batch(obs, world.env.instruction))[0])  # the learned head, one live frame
    assert SuccessReward(world.reward, p * 0.999)(obs, world.env.instruction) == (1.0, True)
    assert SuccessReward(world.reward, p + (1 - p) * 0.001)(obs, world.env.instruction) == (0.0, False)
    # from embeddings computed elsewhere (the RL rollout's FrozenVLA.embed): the same probability and decision
    batch = obs_to_batch(obs, world.env.instruction)
    with torch.no_grad():
        z = world.vla.embed(batch)
    np.testing.assert_allclose(world.reward.prob_embedding(z, batch), [p], atol=1e-6)
    assert SuccessReward(world.reward, p * 0.999).from_embedding(batch, z) == (1.0, True)
    assert SuccessReward(world.reward, p + (1 - p) * 0.001).from_embedding(batch, z) == (0.0, False)
    # the cached per-episode path gives what the per-frame path gives
    ep = world.held[0]
    np.testing.assert_allclose(episode_probs(world.reward, ep), world.reward.prob(ep.batch(slice(None))), atol=1e-6)


def test_an_always_or_never_firing_handoff_is_caught(world):
    cfg = HandoffConfig(consecutive=2)
    with pytest.raises(ValueError, match=r"'always-hand-over' fires early \(before the grasp\) on 100%"):
        check_handoff(Constant(1.0, "always-hand-over"), world.held, cfg)
    with pytest.raises(ValueError, match="'never-hand-over' never fires on 100%"):
        check_handoff(Constant(0.0, "never-hand-over"), world.held, cfg)
    # a classifier that knows the phase passes, one re-plan late by the hysteresis (stride 10)
    m = check_handoff(Lookup("phase", world.held, handoff_labels), world.held, cfg)
    ep, row = world.held[0], m["rows"][0]
    first = int(np.argmax(ep.critical))
    assert row["fire_step"] == ep.steps[first + 1] and 10 <= row["error_steps"] < 20
    assert m["all"]["error_steps_q50"] == row["error_steps"] and m["all"]["never_fired_share"] == 0.0
    learned = handoff_metrics(world.handoff, world.held, cfg)
    assert learned["all"]["episodes"] == 1 and len(learned["rows"]) == 1  # only full-task episodes count


def test_labels_are_the_demos_phase_and_reward(tmp_path):
    config = DemosConfig(tasks=("ethernet",), image_size=32, episodes_critical=0, episodes_full=1, stats_episodes=0,
                         workers=1)
    generate_demos("ethernet", config, tmp_path / "demos")
    df = load_dataset(tmp_path / "demos").load_episode(0)
    (ep,) = episodes_from_demos(tmp_path / "demos")
    assert ep.setting == "full" and len(ep) == len(df) and ep.grasp_step is None
    assert np.array_equal(handoff_labels(ep), (df["phase"] == "critical").to_numpy())
    assert np.array_equal(reward_labels(ep), (df["next.reward"] > 0).to_numpy()) and reward_labels(ep)[-1]
    assert ep.critical_step == int(np.argmax(df["phase"] == "critical")) > 0
    (strided,) = episodes_from_demos(tmp_path / "demos", stride=7)
    assert strided.steps[-1] == len(df) - 1 and np.array_equal(strided.critical, handoff_labels(ep)[strided.steps])
    assert np.array_equal(strided.images[1], ep.images[7])


def test_the_hysteresis_fires_after_k_consecutive_positives(world):
    det = HandoffDetector(None, threshold=0.5, consecutive=3)
    probs = [0.9, 0.9, 0.2, 0.9, 0.9, 0.6, 0.1, 0.1]
    assert [det.observe(p) for p in probs] == [False] * 5 + [True] * 3  # and it stays fired
    det.reset()
    assert not det.fired and fire_frame(probs, 0.5, 3) == 5 and fire_frame(probs, 0.5, 4) is None
    assert fire_frame([0.5, 0.5], 0.5, 1) is None  # above the threshold, not at it
    obs, _ = world.env.reset(seed=7)
    obs = {**obs, **world.env.render_cameras()}
    det = HandoffDetector(Constant(0.8, "c"), 0.5, 2)
    assert [det(obs, world.env.instruction) for _ in range(3)] == [False, True, True]
    assert HandoffDetector(world.handoff, 0.5, 2)(obs, world.env.instruction) is False  # one re-plan never fires k=2


@pytest.mark.parametrize("make, key", [
    (lambda: ClassifierConfig(steps=0), "steps"),
    (lambda: ClassifierConfig(lr=0.0), "lr"),
    (lambda: HandoffConfig(consecutive=0), "consecutive"),
    (lambda: HandoffConfig(threshold=1.0), "threshold"),
    (lambda: RewardConfig(min_precision=1.5), "min_precision"),
    (lambda: HandoffDetector(None, 0.5, consecutive=0), "consecutive"),
    (lambda: SuccessReward(Constant(1.0, "c"), threshold=0.0), "threshold"),
    (lambda: RewardConfig.from_dict({"min_precison": 0.9}), "min_precison"),
])
def test_a_bad_config_value_names_its_key(make, key):
    with pytest.raises(ValueError, match=key):
        make()


def test_training_needs_both_labels(world):
    with pytest.raises(ValueError, match="handoff: no full-task episodes"):
        train_handoff(world.vla, world.train[1:], FAST)
    with pytest.raises(ValueError, match="reward: the .* training frames are all negative"):
        train_reward(world.vla, world.train[2:], FAST)


def test_autonomy_check_trains_measures_and_saves(world, tmp_path):
    bench = load_benchmark("autonomy_check")
    out, save = tmp_path / "autonomy.json", tmp_path / "models"
    args = ["--vla", str(world.path), "--task", "ethernet", "--train", "1,1", "--heldout", "1,0", "--near-miss", "1,1",
            "--stride", "10", "--hold-steps", "20", "--steps", "20", "--out", str(out), "--save", str(save)]
    result = CliRunner().invoke(bench.main, args)
    assert result.exit_code == 0, result.output
    got = json.loads(out.read_text())
    assert got["cpu"] == torch.backends.cpu.get_cpu_capability() and "precision" in result.output
    train = got["episodes"]["train"]
    assert (train["full"], train["near_miss"], train["total"]) == (1, 1, 3) and train["frames"] > 0
    assert got["handoff"]["all"]["episodes"] == 1 and got["reward"]["ethernet"]["frames"] > 0
    assert set(got["checks"]) == {"handoff", "reward"}
    reward = load_classifier(save / "reward.pt", world.vla)
    assert reward.name == "reward"
    other = make_vla(VLAConfig(image_size=32, **TINY), device="cpu")
    with pytest.raises(ValueError, match="'handoff' was trained on VLA"):
        load_classifier(save / "handoff.pt", other)
