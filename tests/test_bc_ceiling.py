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


def test_operator_episode_labels_with_the_intended_action_and_can_be_driven(bc):
    from rlt.envs import make_env

    env = make_env("ethernet", "critical", render=False)
    held = lambda env, obs, info, a: np.zeros(14, np.float32)  # someone else drives: stand still
    fs, acts, info = bc.operator_episode(env, 3, "intended", held)
    assert len(fs) == len(acts) == info["step"] and not info["success"]  # standing still never seats it
    assert np.abs(acts[:, 7:10]).max() > 0.05  # the operator still says where to go, every step


def test_a_tiny_run_end_to_end(bc):
    res = CliRunner().invoke(bc.main, ["--task", "ethernet", "--demos", "2", "--steps", "5", "--execute", "10",
                                       "--episodes", "1"])
    assert res.exit_code == 0, res.output
    assert "2 demos" in res.output and "execute 10:" in res.output


def test_bad_prefix_is_refused_first(bc):
    res = CliRunner().invoke(bc.main, ["--execute", "0,10"])
    assert res.exit_code == 2 and "--execute" in res.output
