"""benchmarks/bc_ceiling.py: the chunk targets it fits, a tiny end-to-end run, and a bad prefix
refused before any episode is recorded."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import load_benchmark


@pytest.fixture(scope="module")
def bc():
    return load_benchmark("bc_ceiling")


def test_chunk_targets_are_the_next_H_actions_masked_past_the_end(bc):
    acts = np.arange(60 * 14, dtype=np.float32).reshape(60, 14)
    y, m = bc.chunks_of(acts)
    assert len(y) == 60 and y[0].shape == (bc.H, 14)
    np.testing.assert_array_equal(y[3][:bc.H], acts[3:3 + bc.H])
    assert m[20].sum() == 40 and not y[20][40:].any()  # 40 real steps left, the rest padded and masked


def test_operator_episode_labels_the_driven_states_with_the_chosen_action(bc):
    from rlt.envs import make_env

    env = make_env("ethernet", "critical", render=False)

    def held(env, obs, info, a):  # someone else drives: stand still
        return np.zeros(14, np.float32)

    fs, intended, info = bc.operator_episode(env, 3, "intended", held)
    assert len(fs) == len(intended) == info["step"] and not info["success"]  # standing still never seats it
    assert np.abs(intended[:, 7:10]).max() > 0.05  # the operator still says where to go
    fs2, executed, _ = bc.operator_episode(env, 3, "executed", held)
    np.testing.assert_array_equal(np.array(fs), np.array(fs2))  # the same states either way
    diff = executed[:, 7:10] - intended[:, 7:10]
    assert 0.005 < diff.std() < 0.1  # the labels differ by the hand's noise, and only by it


def test_a_tiny_run_end_to_end(bc):
    res = CliRunner().invoke(bc.main, ["--task", "ethernet", "--demos", "2", "--steps", "5", "--execute", "10",
                                       "--episodes", "1"])
    assert res.exit_code == 0, res.output
    assert "2 demos" in res.output and "execute 10:" in res.output


def test_bad_prefix_is_refused_first(bc):
    res = CliRunner().invoke(bc.main, ["--execute", "0,10"])
    assert res.exit_code == 2 and "--execute" in res.output


def test_full_task_state_adds_each_parts_pose_relative_to_its_hand(bc):
    from rlt.envs import make_env

    env = make_env("zip_tie", "full", render=False)
    obs, _ = env.reset(seed=3)
    f = bc.features(env, obs)
    assert len(f) == len(obs["proprio"]) + len(env.task_state()) + 6 * len(env.graspables)  # 2 parts here
    g = env.graspables[1]
    offset = env.site_pos(f"{g.body}_grasp") - env.site_pos(f"{g.side}_grasp")
    np.testing.assert_allclose(bc.grasp_state(env)[6:9], offset, atol=1e-6)
    assert bc.grasp_state(env)[11] == 0.0  # nothing held at the home reset
    crit = make_env("zip_tie", "critical", render=False)
    obs, _ = crit.reset(seed=3)
    assert len(bc.features(crit, obs)) == len(obs["proprio"]) + len(crit.task_state())  # the critical state as before


def test_takeovers_record_the_operator_from_the_clones_states(bc):
    from rlt.envs import make_env

    env = make_env("ethernet", "critical", render=False)
    still = lambda f: np.zeros((bc.H, 14), np.float32)  # noqa: E731  a clone that opens its jaws: it drops the plug
    x, y, m = bc.takeover_round(env, still, 1, 10, "intended", 8_000_000, takeovers=2, window=5, record_steps=7)
    env.close()
    assert x.shape[0] == y.shape[0] == m.shape[0] == 2 * 7 and y.shape[1:] == (bc.H, 14)
    assert np.abs(y[:, 0, 7:10]).max() > 0.01  # the operator's own actions: it moves, the clone did not
    assert m[0].all()  # the first chunk is the operator's next H actions (it drove on from the takeover)
