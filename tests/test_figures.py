"""The figures draw the numbers they are given: bar heights equal the summary values, zeros are
drawn and labelled, ratios use the paired base, a long interval is clipped and annotated, each
task has its own learning-curve panel, and the speed histograms count every success."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from rlt.report.figures import (CLIP_HEADROOM, fig_baselines, fig_learning_curves, fig_speed, fig_success,
                                fig_tasks, fig_throughput, label, ratio_text)


def _row(task, method, setting, sr, tp, tp_hi=None, seeds=3):
    return {"task": task, "method": method, "setting": setting, "seeds": seeds, "episodes": 10 * seeds,
            "ci_over": "seeds", "success_rate": sr, "success_rate_lo": max(sr - 0.1, 0), "success_rate_hi": min(sr + 0.1, 1),
            "throughput_per_10min": tp, "throughput_per_10min_lo": max(tp - 5, 0),
            "throughput_per_10min_hi": tp + 5 if tp_hi is None else tp_hi, "mean_success_seconds": 4.0}


@pytest.fixture()
def summary():
    return pd.DataFrame([
        _row("ethernet", "base", "critical", 0.38, 23.3, seeds=1), _row("ethernet", "base_paired", "critical", 0.3, 18.0, seeds=1),
        _row("ethernet", "rlt", "critical", 0.77, 82.7), _row("ethernet", "hil_serl", "critical", 0.8, 300.0, tp_hi=1131.0),
        _row("ethernet", "dsrl", "critical", 0.2, 10.0), _row("ethernet", "base", "full", 0.0, 0.0, seeds=1),
        _row("screw", "base", "critical", 0.02, 1.0, seeds=1), _row("screw", "base_paired", "critical", 0.0, 0.0, seeds=1),
        _row("screw", "rlt", "critical", 0.0, 0.0), _row("screw", "base", "full", 0.0, 0.0, seeds=1),
        _row("screw", "base_paired", "full", 0.0, 0.0, seeds=1), _row("screw", "rlt", "full", 0.0, 0.0),
    ])


def bars(ax) -> dict[tuple[str, float], float]:
    """{(method, bar centre x): height} of every bar on `ax`."""
    out = {}
    for c in ax.containers:
        if not hasattr(c, "methods"):
            continue
        for m, p in zip(c.methods, c.patches):
            out[(m, round(p.get_x() + p.get_width() / 2, 3))] = p.get_height()
    return out


def texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_throughput_bars_are_the_paired_base_and_rlt_with_their_ratio(summary):
    fig = fig_throughput(summary)
    ax = fig.axes[0]
    heights = sorted((m, h) for (m, _), h in bars(ax).items())
    # ethernet and screw: the base bar is the paired one (same seeds as RLT), not the 50-episode base
    assert heights == [("base_paired", 0.0), ("base_paired", 18.0), ("rlt", 0.0), ("rlt", 82.7)]
    t = texts(fig)
    assert ratio_text(82.7, 18.0) in t and f"{82.7 / 18.0:.2f}x" in t  # the ratio of the drawn bars
    assert ratio_text(0.0, 0.0) in t
    assert t.count("0.0") >= 2  # the zero bars are labelled
    # and drawn: a flat mark on the axis where a bar has height 0
    assert sum(1 for ln in ax.lines if np.allclose(ln.get_ydata(), 0) and len(ln.get_ydata()) == 2) >= 2
    plt.close(fig)


def test_success_full_task_panel_draws_and_labels_zeros(summary):
    fig = fig_success(summary)
    crit, full = fig.axes
    b = bars(full)
    assert b and all(h == 0.0 for h in b.values())  # every full-task value is 0 ...
    assert sum(t.get_text() == "0.00" for t in full.texts) == len(b)  # ... and each is written
    assert {m for m, _ in b} == {"base", "base_paired", "rlt"}  # ethernet: no RLT run -> its base (hatched)
    assert any("no RLT run" in t.get_text() for t in full.get_xticklabels())
    assert sorted(bars(crit).values()) == sorted([0.3, 0.77, 0.0, 0.0])
    plt.close(fig)


def test_baselines_axis_shows_every_method_and_clips_the_long_interval(summary):
    fig = fig_baselines(summary)
    thr, succ = fig.axes
    heights = {m: h for (m, _), h in bars(thr).items()}
    assert heights == {"base_paired": 18.0, "hil_serl": 300.0, "dsrl": 10.0, "rlt": 82.7}
    top = thr.get_ylim()[1]
    assert top == pytest.approx(CLIP_HEADROOM * 300.0 * 1.12)  # set by the tallest bar, not by its CI
    assert any(t.get_text() == "CI to 1131.0" for t in thr.texts)
    names = [t.get_text() for t in thr.get_xticklabels()]
    assert any(n.startswith("RLT") and n.endswith(ratio_text(82.7, 18.0)) for n in names)  # paired base
    assert {m: h for (m, _), h in bars(succ).items()} == {"base_paired": 0.3, "hil_serl": 0.8, "dsrl": 0.2, "rlt": 0.77}
    plt.close(fig)


def test_learning_curves_one_panel_per_task_each_method_a_series(summary):
    rows = []
    for task, methods in (("ethernet", ("rlt", "dsrl")), ("screw", ("rlt",))):
        for m in methods:
            for k, ep in enumerate((5, 10)):
                v = 0.1 * (k + 1) + (0.3 if m == "rlt" else 0.0)
                rows.append({"task": task, "method": m, "setting": "critical", "train_episode": ep,
                             "data_minutes": 1.0 + k, "success_rate": v, "success_rate_lo": v - 0.05,
                             "success_rate_hi": v + 0.05, "throughput_per_10min": 10 * v,
                             "throughput_per_10min_lo": 10 * v - 1, "throughput_per_10min_hi": 10 * v + 1, "seeds": 3})
    curves = pd.DataFrame(rows)
    fig = fig_learning_curves(curves, summary, "success_rate")
    assert [ax.get_title() for ax in fig.axes] == ["ethernet (critical)", "screw (critical)"]
    eth = fig.axes[0]
    series = {ln.get_label(): list(ln.get_ydata()) for ln in eth.lines}
    assert series[f"{label('rlt')} (3 seeds)"] == pytest.approx([0.4, 0.5])
    assert series[f"{label('dsrl')} (3 seeds)"] == pytest.approx([0.1, 0.2])
    assert series[label("base_paired")] == pytest.approx([0.3, 0.3])  # dashed: the paired base
    assert len(fig.legends) == 1
    plt.close(fig)


def test_speed_histograms_count_every_success():
    rng = np.random.default_rng(0)
    d = pd.concat([pd.DataFrame({"task": "ethernet", "source": s, "critical_seconds": rng.uniform(lo, lo + 3, n)})
                   for s, lo, n in (("teleop", 2.0, 40), ("base", 4.0, 19), ("rlt", 1.0, 23))], ignore_index=True)
    fig = fig_speed(d)
    ax = fig.axes[0]
    filled = [c for c in ax.containers if hasattr(c, "patches") and len(c.patches) > 1 and c.patches[0].get_fill()]
    assert sorted(round(sum(p.get_height() for p in c.patches)) for c in filled) == [19, 23, 40]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("Teleop demos (n=40") for t in labels) and any(t.startswith("RLT (ours) (n=23") for t in labels)
    assert any("faster" in t for t in texts(fig))
    plt.close(fig)
    # without per-episode teleop times, the teleop median of the demos report is drawn instead
    fig = fig_speed(d[d.source != "teleop"], {"median_critical_seconds": 2.56, "episodes": 50})
    assert any(ln.get_xdata()[0] == 2.56 for ln in fig.axes[0].lines)
    plt.close(fig)


def test_tasks_figure_shows_each_task_camera():
    img = np.zeros((8, 8, 3), np.uint8)
    fig = fig_tasks({"screw": {"base": img, "left_wrist": img + 1}, "ethernet": {"base": img, "left_wrist": img}},
                    {"ethernet": "insert the ethernet cable into the port"})
    assert len(fig.axes) == 4 and [fig.axes[i].get_title() for i in (0, 1)] == ["base", "left wrist"]
    assert "ethernet" in fig.axes[0].get_ylabel() and "screw" in fig.axes[2].get_ylabel()
    assert (fig.axes[3].images[0].get_array() == 1).all()
    plt.close(fig)


# --- pictures of the tasks: stills and rollout GIFs (real envs, a fake policy) --------------------

from conftest import ALL_TASKS  # noqa: E402


class FakePolicy:
    """The `act(obs) -> action` protocol with a fixed small action: enough to move the scene."""

    def reset(self, seed=None):
        self.t = 0

    def act(self, obs):
        self.t += 1
        a = np.zeros(14, np.float32)
        a[2] = 0.3 * np.sin(self.t / 5)
        return a


def test_task_stills_render_every_task_from_its_critical_reset():
    from rlt.report.media import render_task_stills

    stills, instructions = render_task_stills(ALL_TASKS, size=32)
    assert sorted(stills) == sorted(ALL_TASKS) and all(instructions[t] for t in ALL_TASKS)
    for task, cams in stills.items():
        assert set(cams) == {"base", "left_wrist", "right_wrist"}
        for img in cams.values():
            assert img.shape == (32, 32, 3) and img.dtype == np.uint8 and img.std() > 0, task


@pytest.mark.parametrize("task", ALL_TASKS)
def test_rollout_gif_of_every_task_has_three_upscaled_cameras(task, tmp_path):
    from PIL import Image

    from rlt.envs.registry import make_env
    from rlt.report.media import CAPTION_PX, write_gif
    from rlt.report.videos import film_policy

    env = make_env(task, "critical", image_size=16, render=False, critical_time_limit=0.3)  # 15 steps
    frames, row = film_policy(env, FakePolicy(), env_seed=0, title=f"{task}: fake", size=48)
    env.close()
    # reset + every second step + the last step
    assert len(frames) == 1 + row["steps"] // 2 + (row["steps"] % 2)
    assert all(f.shape == (CAPTION_PX + 48, 3 * 48, 3) for f in frames)
    # nearest-neighbour upscaling: each 16-px camera pixel is a 3 x 3 block
    cam = frames[0][CAPTION_PX:, :48]
    assert (cam[::3, ::3].repeat(3, 0).repeat(3, 1) == cam).all()
    gif = write_gif(frames, tmp_path / f"{task}_base.gif")
    im = Image.open(gif)
    assert im.size == (3 * 48, CAPTION_PX + 48) and im.n_frames == len(frames)


def test_videos_stage_writes_both_gifs_for_any_task(tmp_path, monkeypatch):
    import sys
    from pathlib import Path

    import yaml
    from click.testing import CliRunner

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "stages"))
    import videos

    for p in ("vla/screw.pt", "vla/screw_rl_token.pt", "runs/rlt/screw/0/checkpoint.pt"):
        (tmp_path / p).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / p).write_bytes(b"")
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"eval_base": {}, "train_online": {}}))
    frame = np.zeros((8, 24, 3), np.uint8)
    calls = []
    monkeypatch.setattr(videos, "load_vla_and_rl_token", lambda *a, **k: ("vla", "tok"))
    monkeypatch.setattr(videos, "load_checkpoint", lambda p: {"agent": {"config": {}}})
    monkeypatch.setattr(videos.RLTConfig, "from_dict", staticmethod(lambda d: "cfg"))
    monkeypatch.setattr(videos, "RLTAgent", lambda cfg: type("A", (), {"load_state_dict": lambda s, d: None})())
    monkeypatch.setattr(videos, "film_base", lambda vla, task, seed, ex, size: calls.append(("base", task, size)) or (
        [frame, frame + 1], {"success": False, "seconds": 1.0}))
    monkeypatch.setattr(videos, "film_rlt", lambda vla, tok, ag, task, seed, env, size: calls.append(("rlt", task, size))
                        or ([frame], {"success": True, "seconds": 0.5}))
    r = CliRunner().invoke(videos.main, ["--task", "screw", "--params", str(tmp_path / "params.yaml"), "--vla-dir",
                                         str(tmp_path / "vla"), "--runs-dir", str(tmp_path / "runs/rlt"), "--out-dir",
                                         str(tmp_path / "out"), "--size", "64"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert calls == [("base", "screw", 64), ("rlt", "screw", 64)]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["screw_base.gif", "screw_rlt.gif"]


def test_videos_stage_films_a_real_tiny_vla_and_rlt_actor(tmp_path):
    """End to end on real checkpoints: test_online's tiny (VLA, RL token) and an untrained RLT actor."""
    import sys
    from pathlib import Path

    import torch
    import yaml
    from click.testing import CliRunner
    from PIL import Image

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "stages"))
    import videos
    from test_online import TINY_RUN, save_tiny_pair, tiny_run_config

    from rlt.rl.agent import RLTAgent
    from rlt.rl.online import run_config

    (tmp_path / "vla").mkdir()
    vla, tok = save_tiny_pair(tmp_path / "vla")
    agent = RLTAgent(run_config(tiny_run_config(), tok, 0, "ethernet"))
    ck = tmp_path / "runs/rlt/ethernet/0/checkpoint.pt"
    ck.parent.mkdir(parents=True)
    torch.save({"agent": agent.state_dict()}, ck)
    run = {**TINY_RUN, "env": {"critical_time_limit": 0.3}}  # 15 control steps
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"eval_base": {"execute_steps": 10}, "train_online": run}))
    r = CliRunner().invoke(videos.main, ["--task", "ethernet", "--params", str(tmp_path / "params.yaml"),
                                         "--vla-dir", str(tmp_path / "vla"), "--runs-dir", str(tmp_path / "runs/rlt"),
                                         "--out-dir", str(tmp_path / "out"), "--size", "64"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    from rlt.report.media import CAPTION_PX

    for policy in ("base", "rlt"):
        im = Image.open(tmp_path / "out" / f"ethernet_{policy}.gif")
        assert im.size == (3 * 64, CAPTION_PX + 64) and im.n_frames >= 2, policy
