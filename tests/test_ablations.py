"""The four RLT ablations (rlt/ablations.py) on a tiny VLA + RL token: each is params of the same
loop, runs real updates, and labels its rows with its name; ResNetState's reference timing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rlt.ablations import DEFAULT_VARIANTS, AblationsConfig, run_variant, variant_config
from rlt.envs.registry import make_env
from rlt.rl.online import with_images
from rlt.vision.resnet10 import ResNet10, ResNet10Config
from rlt.vision.state import ResNetState
from test_online import tiny, tiny_run_config  # noqa: F401  (module-scoped fixture)

torch.set_num_threads(1)
# 0.6 s is 3 chunks: with a patience of one chunk and a 5 cm bar for progress the operator takes
# over at the second chunk in every variant that keeps interventions, whatever the tiny actor does
# (the test used to rest on where the reset put the plug and how the actor drifted from there).
TINY_ABL = {"episodes_critical": 2, "eval_every": 2, "eval_episodes": 1, "initial_updates": 20,
            "env": {"critical_time_limit": 0.6}, "interventions": {"patience_chunks": 1, "min_progress": 0.05}}


@pytest.fixture(scope="module")
def resnet():
    torch.manual_seed(0)
    return ResNet10(ResNet10Config(width=8, image_size=32)).eval()


@pytest.mark.parametrize("name", list(DEFAULT_VARIANTS))
def test_each_ablation_runs_real_updates(name, tiny, resnet, tmp_path):  # noqa: F811
    _, vla, tok = tiny
    cfg = tiny_run_config(**TINY_ABL)
    res = run_variant(name, DEFAULT_VARIANTS[name], cfg, "ethernet", 0, vla, tok, tmp_path / "ck.pt", warmup=None,
                      resnet=resnet, log=lambda m: None)
    rows = res["rows"] + res["eval_rows"]
    assert rows and {r["method"] for r in rows} == {name}
    assert res["summary"]["critic_updates"] > 20  # initial burst + UTD updates during training
    assert any(r["phase"] == "eval" for r in rows)
    train = [r for r in res["rows"] if r["phase"] == "train"]
    if name == "rlt_no_interventions":  # the operator never takes over
        assert all(r["interventions"] == 0 and r["intervention_steps"] == 0 for r in train)
    else:  # the tiny VLA hovers: the no-progress rule fires in every other variant
        assert sum(r["interventions"] for r in train) >= 1


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def test_each_variant_differs_from_rlt_exactly_where_it_should():
    """Semantics of the ablations: each changes the keys the paper's ablation names and nothing
    else; the state encoder changes only for the two ResNet-10 variants."""
    from rlt.config import to_dict

    base = tiny_run_config()
    expected = {"rlt_no_rl_token": set(), "rlt_no_chunk": {"rlt.chunk", "rlt.stride", "rlt.utd_ratio"},
                "rlt_no_bc": {"rlt.beta"}, "rlt_no_pass_through": {"rlt.use_reference_in_actor"},
                "rlt_no_interventions": {"interventions.enabled"}}
    assert set(expected) == set(DEFAULT_VARIANTS) == set(AblationsConfig().run)
    b = _flat(to_dict(base))
    for name, spec in DEFAULT_VARIANTS.items():
        v = _flat(to_dict(variant_config(base, spec)))
        assert {k for k in b if b[k] != v[k]} == expected[name], name
        assert (spec.get("state", "rl_token") == "resnet10") == (name in ("rlt_no_rl_token", "rlt_no_chunk")), name
    assert variant_config(base, DEFAULT_VARIANTS["rlt_no_interventions"]).interventions.enabled is False
    assert variant_config(base, DEFAULT_VARIANTS["rlt_no_bc"]).rlt.beta == 0.0 < base.rlt.beta


def test_variant_overrides_are_params_only(tiny):  # noqa: F811
    base = tiny_run_config()
    assert variant_config(base, DEFAULT_VARIANTS["rlt_no_bc"]).rlt.beta == 0.0
    assert variant_config(base, DEFAULT_VARIANTS["rlt_no_pass_through"]).rlt.use_reference_in_actor is False
    c = variant_config(base, DEFAULT_VARIANTS["rlt_no_chunk"]).rlt
    assert (c.chunk, c.stride) == (1, 1)
    assert variant_config(base, {}).rlt == base.rlt  # everything else is RLT's


def test_bad_ablation_params_name_the_key():
    with pytest.raises(ValueError, match="rlt_no_foo"):
        AblationsConfig(run=["rlt_no_foo"])
    with pytest.raises(ValueError, match="stat"):
        AblationsConfig(variants={"x": {"stat": "resnet10"}}, run=["x"])
    with pytest.raises(ValueError, match="betta"):
        AblationsConfig(variants={"x": {"rlt": {"betta": 0.0}}}, run=["x"])
    with pytest.raises(ValueError, match="enabeld"):
        AblationsConfig(variants={"x": {"interventions": {"enabeld": False}}}, run=["x"])


def test_resnet_state_samples_the_vla_once_per_replan(tiny, resnet, monkeypatch):  # noqa: F811
    _, vla, _ = tiny
    calls = []
    real = vla.sample_chunk
    monkeypatch.setattr(vla, "sample_chunk", lambda *a, **k: calls.append(1) or real(*a, **k))
    env = make_env("ethernet", "critical", image_size=32, render=False)
    obs, _ = env.reset(seed=0)
    st = ResNetState(vla, resnet, env.instruction, chunk=1, replan_every=10)
    assert st.state_dim == 3 * resnet.feature_dim + 28
    refs = []
    for _ in range(20):
        x, ref = st.state_and_reference(with_images(env, obs), torch.randn(1, 50, 14))
        assert x.shape == (st.state_dim,) and ref.shape == (1, 14)
        refs.append(ref[0])
        obs, *_ = env.step(ref[0])
    assert len(calls) == 2  # 20 single-step references from 2 VLA chunks
    st.reset()
    st.state_and_reference(with_images(env, obs), torch.randn(1, 50, 14))
    assert len(calls) == 3  # a new episode re-plans
    env.close()
    np.testing.assert_array_equal(np.isfinite(np.stack(refs)), True)
