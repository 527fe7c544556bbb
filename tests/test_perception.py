"""Perception pretraining (rlt.vla.perception): views, labels, the images-only objective, hand-over."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rlt.data.collect import episode_seeds
from rlt.vla.model import VLA, VLAConfig
from rlt.envs.registry import make_env
from rlt.vla.perception import (GRASP_HEIGHTS, MOUTH_HEIGHTS, MOUTH_TASKS, NEAR, OPENINGS, RIGHT_RZ, PerceptionConfig, collect_views, goal_errors, goal_reading,
                                grasp_views, load_perception, mouth_views, move_opening, render_grasp_views, render_mouth_views,
                                render_views, run_perception, train_perception, view_batches)
from rlt.vla.recipes import PretrainConfig
from rlt.vla.train import TrainConfig, pretrain

torch.set_num_threads(1)

TINY = dict(image_size=32, d_model=32, n_layers=1, n_heads=2, stem_channels=8, max_lang_tokens=6, vocab_size=64,
            expert_d_model=32, expert_layers=1, expert_heads=2, expert_steps_per_token=2)


def test_views_are_deterministic_labelled_resets_on_their_own_seeds():
    a = render_views("ethernet", "critical", 3, 32)
    b = render_views("ethernet", "critical", 3, 32)
    assert a["images"].shape == (3, 3, 32, 32, 3) and a["images"].dtype == np.uint8
    assert np.array_equal(a["images"], b["images"]) and np.array_equal(a["goal"], b["goal"])
    # the operator commands the right hand toward the port: a nonzero goal that differs per reset
    assert np.abs(a["goal"][:, 6:9]).sum(1).min() > 0 and not np.allclose(a["goal"][0], a["goal"][1])
    own = {s for s, _ in episode_seeds(0, "ethernet", "critical", "perception", 50)}
    for purpose in ("stats", "demos", "corpus"):
        assert not own & {s for s, _ in episode_seeds(0, "ethernet", "critical", purpose, 50)}


def test_rollout_views_are_taken_along_the_operators_approach():
    reset = render_views("ethernet", "critical", 4, 32)
    a = render_views("ethernet", "critical", 4, 32, rollout_steps=60, rollout_share=1.0)
    b = render_views("ethernet", "critical", 4, 32, rollout_steps=60, rollout_share=1.0)
    assert np.array_equal(render_views("ethernet", "critical", 4, 32, rollout_steps=60, rollout_share=0.0)["images"],
                          reset["images"])
    assert np.array_equal(a["images"], b["images"]) and np.array_equal(a["goal"], b["goal"])
    # the same resets, moved on by the operator: views (and so labels) differ where it took steps
    moved = [not np.array_equal(a["images"][i], reset["images"][i]) for i in range(4)]
    assert any(moved)
    for i in np.flatnonzero(moved):
        assert not np.allclose(a["goal"][i], reset["goal"][i])


def test_grasp_views_move_the_hand_or_the_part_off_the_grasp_and_the_label_follows():
    env = make_env("ethernet", "full", image_size=32, render=False)
    seeds = [(s, s) for s in range(5_000_001, 5_000_010)]
    hand = grasp_views(env, seeds, 2)
    part = grasp_views(env, seeds, 2, move="part")
    still = grasp_views(env, seeds, 2, max_offset=0.0)  # the same states (and draws), nothing moved
    # the operator really stopped over the plug, below the highest grasp height
    d = env.site_pos("right_grasp") - env.site_pos("plug_grasp")
    env.close()
    assert hand["images"].shape == (2, 3, 32, 32, 3) and hand["goal"].shape == (2, 12)
    assert np.hypot(*d[:2]) < NEAR and d[2] < GRASP_HEIGHTS[1]  # the last "still" view: where it stopped
    # the same shift of the hand or of the part moves the operator's sideways goal by -s or +s
    shift = (part["goal"][:, 6:8] - hand["goal"][:, 6:8]) / 2
    assert np.abs(shift).max() > 0.002
    np.testing.assert_allclose((part["goal"][:, 6:8] + hand["goal"][:, 6:8]) / 2, still["goal"][:, 6:8], atol=1e-5)
    assert not np.array_equal(hand["images"], still["images"])
    # the library's stream: deterministic, on seeds of its own
    a, b = render_grasp_views("ethernet", 2, 32), render_grasp_views("ethernet", 2, 32)
    assert np.array_equal(a["images"], b["images"]) and np.array_equal(a["goal"], b["goal"])
    own = {s for s, _ in episode_seeds(0, "ethernet", "full", "grasp_views", 50)}
    for purpose in ("stats", "demos", "corpus", "perception", "relabel"):
        assert not own & {s for s, _ in episode_seeds(0, "ethernet", "full", purpose, 50)}
    env = make_env("ethernet", "full", image_size=32, render=False)
    with pytest.raises(RuntimeError, match="only 0"):
        grasp_views(env, [], 1)
    env.close()


def test_turned_grasp_views_label_the_yaw_the_grasp_must_correct():
    """grasp_yaw: the hand over the part is also turned about the vertical; the operator's goal then
    turns it back (its rz label follows the turn), the sideways goal stays the unturned view's (the
    hand turns about its origin, over the grasp), and views without a turn are unchanged."""
    env = make_env("ethernet", "full", image_size=32, render=False)
    seeds = [(s, s) for s in range(5_000_001, 5_000_010)]
    plain = grasp_views(env, seeds, 3)
    turned = grasp_views(env, seeds, 3, max_yaw=0.5)
    env.close()
    rz = turned["goal"][:, RIGHT_RZ] - plain["goal"][:, RIGHT_RZ]
    assert np.abs(rz).max() > np.radians(3) and np.abs(rz).max() <= 0.5 + 1e-6, rz
    assert not np.array_equal(turned["images"], plain["images"])
    np.testing.assert_array_equal(render_grasp_views("ethernet", 2, 32)["goal"],
                                  render_grasp_views("ethernet", 2, 32, max_yaw=0.0)["goal"])
    with pytest.raises(ValueError, match="grasp_yaw"):
        PerceptionConfig(grasp_yaw=1.0)


@pytest.mark.parametrize("task", MOUTH_TASKS)
def test_mouth_views_move_the_opening_off_the_plug_and_the_label_follows(task):
    """Mouth views: the operator stops just above the mouth (aligned by its funnel), the opening
    (Ethernet's port, the charger's socket) is moved sideways and turned, and the operator's goal
    moves with it: sideways toward the new mouth, and the turn to the new yaw."""
    body, xy_attr, _, above = OPENINGS[task]
    env = make_env(task, "critical", image_size=32, render=False)
    seeds = [(s, s) for s in range(5_000_001, 5_000_010)]
    moved = mouth_views(env, seeds, 3, max_yaw=0.0)  # moved sideways only
    turned = mouth_views(env, seeds, 3)  # and turned
    still = mouth_views(env, seeds, 3, max_offset=1e-9, max_yaw=0.0)  # the same states, nothing moved
    assert moved["images"].shape == (3, 3, 32, 32, 3) and moved["goal"].shape == (3, 12)
    assert 0.0 < above(env) < MOUTH_HEIGHTS[1]  # the last "still" view: just above the mouth
    # the same draws moved the port by (dx, dy) and turned it: the sideways goal and the yaw follow
    rng = [np.random.default_rng(t) for _, t in seeds[:3]]
    for r in rng:
        r.uniform(*MOUTH_HEIGHTS)
    shifts = np.array([r.uniform(-0.003, 0.003, 2) for r in rng])
    np.testing.assert_allclose(moved["goal"][:, 6:8] - still["goal"][:, 6:8], shifts, atol=4e-4)
    turns = np.array([r.uniform(-0.05, 0.05) for r in rng])
    np.testing.assert_allclose(turned["goal"][:, 11] - still["goal"][:, 11], turns, atol=2e-3)
    assert not np.array_equal(moved["images"], still["images"])
    # the next reset puts the opening back where its seed says
    obs, _ = env.reset(seed=seeds[0][0])
    xy = getattr(env, xy_attr).copy()
    move_opening(env, [0.002, 0.0], 0.01)
    env.reset(seed=seeds[0][0])
    np.testing.assert_allclose(getattr(env, xy_attr), xy)
    np.testing.assert_allclose(env.model.body_pos[env.model.body(body).id, :2], xy)
    env.close()
    a, b = render_mouth_views(task, 2, 32), render_mouth_views(task, 2, 32)
    assert np.array_equal(a["images"], b["images"]) and np.array_equal(a["goal"], b["goal"])


def test_mouth_views_need_an_opening():
    with pytest.raises(ValueError, match="mouth views exist"):
        render_mouth_views("screw", 1, 32)
    with pytest.raises(ValueError, match="mouth_views"):
        PretrainConfig(tasks=("screw",), perception=PerceptionConfig(mouth_views=2))
    with pytest.raises(ValueError, match="mouth_offset"):
        PerceptionConfig(mouth_offset=0.0)


def test_collect_views_renders_the_same_views_on_several_processes():
    cfg = PerceptionConfig(resets_critical=2, grasp_views=1)
    one, two = collect_views(("ethernet",), cfg, 32), collect_views(("ethernet",), cfg, 32, workers=2)
    assert [len(v["goal"]) for v in one] == [2, 1]  # critical resets, then grasp views
    for a, b in zip(one, two, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in ("images", "goal", "proprio"))


def test_view_batches_add_their_goal_loss_to_the_vla_training(tmp_path):
    from rlt.data.collect import run_teleop_episode
    from rlt.data.demos import DatasetWriter
    from rlt.vla.dataset import ChunkDataset
    from rlt.vla.demos import load_training_episodes

    env = make_env("ethernet", "critical", render=False, image_size=32)
    r = run_teleop_episode(env, None, 3, 4, record=True, image_stride=7)
    env.close()
    w = DatasetWriter(tmp_path / "d", "ethernet", "x", fps=50.0, image_size=32)
    w.add(r.frames)
    w.close()
    ds = ChunkDataset(load_training_episodes(tmp_path / "d"), chunk_size=10)
    views = [render_views("ethernet", "critical", 6, 32)]

    def trained(with_views: bool) -> VLA:
        torch.manual_seed(0)
        vla = VLA(VLAConfig(**TINY, chunk_size=10))
        cfg = TrainConfig(steps=60, batch_size=4, lr=3e-3, progress=False, log_every=20, goal_weight=1.0)
        pretrain(vla, ds, cfg, goal_batches=view_batches(vla, views, 4) if with_views else None)
        return vla

    plain, with_views = trained(False), trained(True)
    batch = next(view_batches(plain, views, 6))
    assert len(batch["instruction"]) == 6 and torch.all(batch["proprio"] == plain.proprio_mean)
    with torch.no_grad():  # the views' own goal loss is what the extra batches lower
        assert with_views.goal_loss(batch).item() < plain.goal_loss(batch).item()
    with pytest.raises(ValueError, match="goal_batches need"):
        pretrain(VLA(VLAConfig(**TINY, chunk_size=10)), ds, TrainConfig(steps=1, progress=False),
                 goal_batches=view_batches(VLA(VLAConfig(**TINY)), views, 2))
    with pytest.raises(ValueError, match="batch_size"):
        next(view_batches(VLA(VLAConfig(**TINY)), views, 0))


def test_training_moves_only_the_backbone_and_goal_head_and_ignores_proprio():
    views = [render_views("ethernet", "critical", 8, 32)]
    torch.manual_seed(0)
    vla = VLA(VLAConfig(**TINY))
    expert = {k: v.clone() for k, v in vla.expert.state_dict().items()}
    stem = vla.backbone.stem[0].weight.clone()
    proj = vla.backbone.proprio_proj.weight.clone()
    history = train_perception(vla, views, PerceptionConfig(steps=100, batch_size=8, lr=3e-3))
    assert history["goal_loss"][-1] < history["goal_loss"][0]
    assert all(torch.equal(v, vla.expert.state_dict()[k]) for k, v in expert.items())
    assert not torch.equal(stem, vla.backbone.stem[0].weight)
    # proprio is held at the mean (a zero input): its projection is left out of the optimizer, not decayed
    assert torch.equal(proj, vla.backbone.proprio_proj.weight)
    assert set(goal_errors(vla, views[0])) == {"x_mm", "y_mm", "rz_deg"}


def test_run_and_load_hand_the_backbone_to_a_fresh_vla(tmp_path):
    report = run_perception(PerceptionConfig(steps=2, resets_critical=4, batch_size=4), VLAConfig(**TINY), ("ethernet",),
                            tmp_path / "p.pt", held_out=4)
    assert report["views"] == 4 and set(report["held_out_after"]) == {"ethernet"}
    vla = VLA(VLAConfig(**TINY))
    load_perception(vla, tmp_path / "p.pt")
    src = torch.load(tmp_path / "p.pt", weights_only=True)["state_dict"]
    assert torch.equal(vla.backbone.stem[0].weight, src["backbone.stem.0.weight"])
    with pytest.raises(ValueError, match="backbone does not match"):
        load_perception(VLA(VLAConfig(**{**TINY, "d_model": 16})), tmp_path / "p.pt")


def test_config_is_checked():
    with pytest.raises(ValueError, match="resets_critical"):
        PerceptionConfig(resets_critical=-1)
    with pytest.raises(ValueError, match="rollout_steps"):
        PerceptionConfig(rollout_steps=1.5)
    with pytest.raises(ValueError, match="rollout_share"):
        PerceptionConfig(rollout_share=1.5)
    with pytest.raises(ValueError, match="needs views"):
        PerceptionConfig(steps=10, resets_critical=0, resets_full=0)
    PerceptionConfig(steps=10, resets_critical=0, grasp_views=5)  # grasp views alone are views
    with pytest.raises(ValueError, match="grasp_offset"):
        PerceptionConfig(grasp_offset=0.0)
    with pytest.raises(ValueError, match="move"):
        grasp_views(None, [], 1, move="plug")
    with pytest.raises(ValueError, match="steps is 0"):
        train_perception(VLA(VLAConfig(**TINY)), [render_views("ethernet", "critical", 1, 32)], PerceptionConfig())
    with pytest.raises(ValueError, match="steps is 0"):
        run_perception(PerceptionConfig(), VLAConfig(**TINY), ("ethernet",), "/nonexistent/p.pt")


def test_pretrain_params_take_a_perception_section():
    from rlt.config import from_dict
    from rlt.vla.recipes import PretrainConfig

    cfg = from_dict(PretrainConfig, {"tasks": ["ethernet"], "perception": {"steps": 5, "resets_critical": 10}})
    assert cfg.perception.enabled and cfg.perception.resets_critical == 10
    assert not PretrainConfig().perception.enabled  # off by default: the default pipeline is unchanged
    with pytest.raises(ValueError, match="keep_batch adds goal-loss batches"):
        from_dict(PretrainConfig, {"perception": {"keep_batch": 4, "resets_critical": 10}})
    with pytest.raises(ValueError, match="keep_batch > 0 needs views"):
        PerceptionConfig(keep_batch=4, resets_critical=0)
    with pytest.raises(Exception, match="resets_criticl"):
        from_dict(PretrainConfig, {"perception": {"resets_criticl": 10}})


def test_goal_reading_reports_error_and_correlation_per_band(tmp_path):
    from click.testing import CliRunner
    from conftest import load_benchmark

    from rlt.vla.checkpoint import save_vla

    views = render_grasp_views("ethernet", 6, 32)
    torch.manual_seed(0)
    vla = VLA(VLAConfig(**TINY))
    (band,) = goal_reading(vla, views, bins=((0.0, 0.05),)).values()
    assert band["views"] == 6 and {"x_mm", "y_mm", "corr_x", "corr_y", "label_y_spread_mm"} <= set(band)
    assert goal_reading(vla, views, bins=((0.2, 0.3),)) == {}  # no view that far: no band
    # the views carry the moved hand's proprio; read with it, the head answers differently
    assert views["proprio"].shape == (6, vla.config.proprio_dim) and not np.allclose(views["proprio"][0], views["proprio"][1])
    assert goal_reading(vla, views, bins=((0.0, 0.05),), own_proprio=True) != goal_reading(vla, views, bins=((0.0, 0.05),))
    save_vla(vla, tmp_path / "v.pt")
    out = tmp_path / "r.jsonl"
    result = CliRunner().invoke(load_benchmark("goal_reading").main,
                                ["--vla", str(tmp_path / "v.pt"), "--grasp-views", "3", "--grasp-yaw", "0.5", "--resets", "4", "--mouth", "4",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    row = json.loads(out.read_text())
    assert row["grasp_views"]["0-50 mm"]["views"] == 3
    assert row["grasp_views_rz"]["views"] == 3 and row["grasp_views_rz"]["label_rz_spread_deg"] > 1
    assert row["critical_resets"]["views"] == 4 and {"x_mm", "y_mm", "rz_deg"} <= set(row["critical_resets"])
    # (3 of the first 4 mouth views are labelled within 20 mm of the goal: the band needs 3)
    assert row["mouth_views"]["views"] == 4 and {"rz_deg", "0-20 mm"} <= set(row["mouth_views"])
    bad = CliRunner().invoke(load_benchmark("goal_reading").main,
                             ["--vla", str(tmp_path / "v.pt"), "--task", "screw", "--mouth", "3"])
    assert bad.exit_code != 0 and "--mouth" in bad.output
