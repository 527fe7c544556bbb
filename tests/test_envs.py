"""Every registered task: compiles, steps cleanly, validates actions, is deterministic, and its
success detector agrees with the teleoperator (fires) and a do-nothing policy (never fires)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from conftest import ALL_TASKS, require_task
from rlt.envs import make_env, make_teleop
from rlt.envs.base import ACTION_DIM, CAMERAS, SETTINGS
from rlt.envs.registry import gym_id

STEPS_1S = 50


def noisy_actions(seed: int, n: int) -> np.ndarray:
    """Smoothly drifting random actions (a random walk) plus white noise, in [-1, 1]."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0, 0.3, (n, ACTION_DIM)), axis=0)
    return np.clip(np.tanh(walk) + rng.normal(0, 0.3, (n, ACTION_DIM)), -1, 1).astype(np.float32)


def warnings_of(env) -> dict[int, int]:
    return {i: int(w.number) for i, w in enumerate(env.data.warning) if w.number}


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("task", ALL_TASKS)
def test_steps_cleanly_under_noisy_actions(task, setting):
    require_task(task)
    env = make_env(task, setting, render=False)
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        assert obs["proprio"].shape == (28,) and np.all(np.isfinite(obs["proprio"]))
        assert info["setting"] == setting
        # Keep stepping past termination too: physics must stay sane whatever the policy does.
        for a in noisy_actions(seed, STEPS_1S):
            obs, reward, terminated, truncated, info = env.step(a)
            assert np.all(np.isfinite(obs["proprio"])), f"{task}/{setting}: NaN in proprio at step {info['step']}"
        assert np.all(np.isfinite(env.data.qpos)) and np.all(np.isfinite(env.data.qvel))
        assert warnings_of(env) == {}, f"{task}/{setting} seed {seed}: MuJoCo warnings {warnings_of(env)}"
    env.close()


@pytest.mark.parametrize("task", ALL_TASKS)
def test_invalid_actions_raise_and_out_of_range_are_clipped(task):
    require_task(task)
    env = make_env(task, "critical", render=False)
    env.reset(seed=0)
    for bad in (np.nan, np.inf, -np.inf):
        a = np.zeros(ACTION_DIM)
        a[3] = bad
        with pytest.raises(ValueError):
            env.step(a)
    with pytest.raises(ValueError):
        env.step(np.zeros(ACTION_DIM - 1))
    big = 3.0 * noisy_actions(2, 10)
    clipped_env = make_env(task, "critical", render=False)
    env.reset(seed=3)
    clipped_env.reset(seed=3)
    for a in big:
        o1 = env.step(a)[0]
        o2 = clipped_env.step(np.clip(a, -1, 1))[0]
        np.testing.assert_array_equal(o1["proprio"], o2["proprio"])


@pytest.mark.parametrize("task", ALL_TASKS)
def test_same_seed_same_trajectory(task):
    require_task(task)
    actions = noisy_actions(5, 30)

    def rollout(setting, seed, render, n):
        env = make_env(task, setting, render=render, image_size=32)
        obs, _ = env.reset(seed=seed)
        traj = [obs]
        for a in actions[:n]:
            traj.append(env.step(a)[0])
        env.close()
        return traj

    for setting in SETTINGS:
        a, b = rollout(setting, 7, False, 30), rollout(setting, 7, False, 30)
        np.testing.assert_array_equal(np.stack([o["proprio"] for o in a]), np.stack([o["proprio"] for o in b]))
        other = rollout(setting, 8, False, 0)
        if setting == "critical":  # the critical reset is randomized: another seed, another start
            assert not np.array_equal(a[0]["proprio"], other[0]["proprio"])
    a, b = rollout("critical", 7, True, 3), rollout("critical", 7, True, 3)
    for oa, ob in zip(a, b):
        np.testing.assert_array_equal(oa["proprio"], ob["proprio"])
        for cam in CAMERAS:
            assert oa[cam].shape == (32, 32, 3) and oa[cam].dtype == np.uint8
            np.testing.assert_array_equal(oa[cam], ob[cam])


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("task", ALL_TASKS)
def test_teleop_succeeds_in_critical_setting(task, seed):
    require_task(task)
    env = make_env(task, "critical", render=False)
    obs, info = env.reset(seed=seed)
    tel = make_teleop(env, seed=seed)
    for _ in range(env.time_limit_steps):
        obs, reward, terminated, truncated, info = env.step(tel.act(obs))
        if terminated or truncated:
            break
    assert info["success"] and reward == 1.0, f"{task} seed {seed}: teleop did not succeed: {info}"
    assert info["critical_phase"]


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("task", ALL_TASKS)
def test_do_nothing_never_succeeds(task, setting):
    require_task(task)
    env = make_env(task, setting, render=False)
    env.reset(seed=0)
    still = np.zeros(ACTION_DIM, np.float32)
    still[6] = still[13] = 1.0  # grippers closed: hold whatever is held, move nothing
    for step in range(env.time_limit_steps):
        _, reward, terminated, truncated, info = env.step(still)
        assert not info["success"] and reward == 0.0, f"{task}/{setting}: success without acting at step {step}"
        if terminated:
            break
    assert truncated or terminated


@pytest.mark.parametrize("task", ALL_TASKS)
def test_gymnasium_make(task):
    require_task(task)
    env = gymnasium.make(gym_id(task), render=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and "success" in info
    env.close()


def test_gym_id_names():
    assert gym_id("ethernet") == "rlt/Ethernet-v0"
    assert gym_id("zip_tie") == "rlt/ZipTie-v0"


@pytest.mark.parametrize("task", ALL_TASKS)
def test_teleop_takes_over_mid_episode(task):
    """The operator is the intervention source: after 0.4 s of random flailing (grippers closed,
    so nothing is dropped on purpose) it takes over from that state and still succeeds."""
    require_task(task)
    env = make_env(task, "critical", render=False)
    rng = np.random.default_rng(7)
    env.reset(seed=3)
    for _ in range(20):
        a = rng.uniform(-0.5, 0.5, 14)
        a[6] = a[13] = 1.0
        _, _, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
    tel = make_teleop(env, seed=3)
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(tel.act())
    assert info["success"], f"{task}: teleop did not recover (failure={info['failure']}, step={info['step']})"
