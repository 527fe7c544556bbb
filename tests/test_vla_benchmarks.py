"""benchmarks/vla_single_task.py, vla_relabel.py and vla_cadence.py end to end on a tiny config:
record, train (with grasp views kept in the goal loss; with a weight average), fine-tune from the
result, evaluate (at other cadences)."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
from conftest import load_benchmark

from rlt.vla.perception import render_grasp_views

TINY = ["d_model=32", "n_layers=1", "n_heads=2", "expert_d_model=32", "expert_layers=1", "expert_heads=2",
        "stem_channels=8", "num_flow_steps=2", "goal_conditioning=true"]


def test_single_task_then_a_fine_tune_that_keeps_grasp_views(tmp_path):
    single, relabel = load_benchmark("vla_single_task"), load_benchmark("vla_relabel")
    src = tmp_path / "src"
    args = ["--task", "ethernet", "--out", str(src), "--demos", "2,0", "--corpus", "0,0", "--image-size", "32",
            "--steps", "2", "--goal-weight", "1", "--perception-resets", "2,0", "--perception-grasp", "2",
            "--perception-keep", "2", "--episodes", "1"]
    result = CliRunner().invoke(single.main, args + [a for m in TINY for a in ("--model", m)])
    assert result.exit_code == 0, result.output
    trained = json.loads((src / "train.json").read_text())
    assert trained["perception_views"] == 4 and trained["perception_keep_batch"] == 2 and "perception_steps" not in trained
    assert (src / "views.pkl").exists() and json.loads((src / "views.json").read_text())["grasp_views"] == 2
    # the views kept in --out are checked against the options before any work
    other = tmp_path / "other"
    other.mkdir()
    (other / "views.json").write_text((src / "views.json").read_text())
    bad = CliRunner().invoke(single.main, ["--out", str(other)] + args[4:] + ["--perception-grasp", "3"])
    assert bad.exit_code != 0 and "views.json" in bad.output and not (other / "demos").exists()
    # the fine-tune keeps the source's own grasp views (not its reset views) instead of rendering them again
    kept = relabel.source_grasp_views(src, "ethernet", 2, 32)
    fresh = render_grasp_views("ethernet", 2, 32)
    assert all(np.array_equal(kept[k], fresh[k]) for k in ("images", "goal", "proprio"))
    assert relabel.source_grasp_views(src, "ethernet", 1, 32)["goal"].shape == (1, 12)  # other count: rendered
    result = CliRunner().invoke(relabel.main, ["--src", str(src), "--out", str(tmp_path / "ft"), "--variant", "control",
                                               "--steps", "2", "--keep-grasp", "2", "--keep-batch", "2", "--eval", "1,0"])
    assert result.exit_code == 0, result.output
    row = json.loads((tmp_path / "ft" / "results.jsonl").read_text().splitlines()[-1])
    assert row["keep_grasp"] == 2 and row["variant"] == "control" and row["episodes"] == 1
    # or every view the source kept (its reset and grasp views), evaluated at another cadence
    result = CliRunner().invoke(relabel.main, ["--src", str(src), "--out", str(tmp_path / "ft2"), "--variant", "control",
                                               "--steps", "2", "--keep-source", "--keep-batch", "2", "--eval", "1,0",
                                               "--execute-steps", "5"])
    assert result.exit_code == 0, result.output
    row = json.loads((tmp_path / "ft2" / "results.jsonl").read_text().splitlines()[-1])
    assert row["keep_source"] and row["execute_steps"] == 5 and row["approach_execute_steps"] == 2
    bad = CliRunner().invoke(relabel.main, ["--src", str(src), "--out", str(tmp_path / "x"), "--variant", "control",
                                            "--keep-source", "--keep-grasp", "2"])
    assert bad.exit_code != 0 and "--grasp-yaw" in bad.output and not (tmp_path / "x").exists()
    # a source trained without the goal loss has no goal head to keep reading with
    plain = tmp_path / "plain"
    result = CliRunner().invoke(single.main, ["--task", "ethernet", "--out", str(plain), "--demos", "2,0", "--corpus", "0,0",
                                              "--image-size", "32", "--steps", "2", "--episodes", "1", "--ema-decay", "0.5"]
                                + [a for m in TINY[:-1] for a in ("--model", m)])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in (plain / "results.jsonl").read_text().splitlines()]
    assert [r["weights"] for r in rows] == ["ema", "raw"] and (plain / "vla_raw.pt").exists()  # both evaluated
    cadence = load_benchmark("vla_cadence")
    result = CliRunner().invoke(cadence.main, ["--vla", str(plain / "vla.pt"), "--task", "ethernet", "--execute", "10,25",
                                               "--episodes", "1", "--out", str(tmp_path / "cadence.jsonl")])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in (tmp_path / "cadence.jsonl").read_text().splitlines()]
    assert [r["execute_steps"] for r in rows] == [10, 25] and rows[0]["seed_set"] == "tuning"
    bad = CliRunner().invoke(cadence.main, ["--vla", str(plain / "vla.pt"), "--task", "ethernet", "--approach", "5"])
    assert bad.exit_code != 0 and "--setting full" in bad.output
    bad = CliRunner().invoke(relabel.main, ["--src", str(plain), "--out", str(tmp_path / "x"), "--variant", "control",
                                            "--keep-grasp", "2"])
    assert bad.exit_code != 0 and "--keep-grasp" in bad.output
    bare = tmp_path / "bare"  # the source's VLA without its views
    bare.mkdir()
    for name in ("train.json", "vla.pt"):
        (bare / name).write_bytes((src / name).read_bytes())
    bad = CliRunner().invoke(relabel.main, ["--src", str(bare), "--out", str(tmp_path / "x"), "--variant", "control",
                                            "--keep-source"])
    assert bad.exit_code != 0 and "kept no views" in bad.output


def test_views_spec_names_the_grasp_turn_only_where_there_is_one():
    """A views.json written before grasp_yaw existed still matches views without a turn; turned
    views are another spec (so they are never mistaken for the unturned ones)."""
    from rlt.vla.perception import PerceptionConfig

    single = load_benchmark("vla_single_task")
    plain = single.views_spec("ethernet", PerceptionConfig(grasp_views=3), 64)
    assert "grasp_yaw" not in plain
    assert single.views_spec("ethernet", PerceptionConfig(grasp_views=3, grasp_yaw=0.5), 64) == {**plain, "grasp_yaw": 0.5}


def test_arrival_reads_the_goal_head_against_the_operator(tmp_path, monkeypatch):
    """vla_arrival --reading: at the arrival step the goal head's reading minus a fresh operator's
    goal offsets; a head that predicts exactly those offsets reads 0 mm off."""
    import torch

    from rlt.envs.registry import make_env, make_teleop
    from rlt.vla.checkpoint import load_vla

    single, arrival = load_benchmark("vla_single_task"), load_benchmark("vla_arrival")
    src = tmp_path / "src"
    result = CliRunner().invoke(single.main, ["--task", "ethernet", "--out", str(src), "--demos", "1,0", "--corpus", "0,0",
                                              "--image-size", "32", "--steps", "1", "--goal-weight", "1", "--episodes", "0"]
                                + [a for m in TINY for a in ("--model", m)])
    assert result.exit_code == 0, result.output
    rows = tmp_path / "rows.json"  # --height 1 m: every episode "arrives" at its first step
    result = CliRunner().invoke(arrival.main, ["--vla", str(src / "vla.pt"), "--episodes", "1", "--height", "1000",
                                               "--reading", "--json-out", str(rows)])
    assert result.exit_code == 0, result.output
    read = json.loads(rows.read_text())[0]["arrival"]["reading"]
    assert {"x_mm", "y_mm", "rz_deg", "label_mm", "pred_mm"} <= set(read) and "goal head at arrival" in result.output
    vla = load_vla(src / "vla.pt", device="cpu")
    env = make_env("ethernet", "critical", image_size=32, render=False)
    obs, _ = env.reset(seed=3)
    tel = make_teleop(env)
    tel.commands = tel.arm_commands(env)
    label = torch.from_numpy(tel.goal_offsets())[None]
    monkeypatch.setattr(vla, "predict_goal", lambda z, valid: label * vla.goal_scale)
    exact = arrival.reading(env, obs, vla)
    assert max(abs(exact["x_mm"]), abs(exact["y_mm"]), abs(exact["rz_deg"])) < 1e-3, exact
    # from the hand itself, the reading is off by the hand's lag behind its drive target
    env.step(np.full(14, 0.5, np.float32))
    lagged = arrival.reading(env, obs, vla)
    lag = 1e3 * (env.hand_pose("right")[0] - env.target_pose("right")[0])
    assert abs(lag[0]) > 0.1
    np.testing.assert_allclose([lagged["geometry_x_mm"] - lagged["x_mm"], lagged["geometry_y_mm"] - lagged["y_mm"]],
                               lag[:2], atol=1e-3)
    bad = CliRunner().invoke(arrival.main, ["--operator", "--reading"])
    assert bad.exit_code != 0 and "--reading" in bad.output


def test_arrival_records_the_state_at_the_full_tasks_hand_over(tmp_path):
    """vla_arrival --setting full: each row holds the state as the critical-phase detector fires,
    inside the detector's region (25 mm off the port's axis, 55 mm above the mouth); the operator
    hands over with the plug square to the port and seats it."""
    arrival = load_benchmark("vla_arrival")
    rows = tmp_path / "rows.json"
    result = CliRunner().invoke(arrival.main, ["--operator", "--setting", "full", "--episodes", "1", "--seed-set", "tuning",
                                               "--json-out", str(rows)])
    assert result.exit_code == 0, result.output
    row = json.loads(rows.read_text())[0]
    h = row["handover"]
    assert row["outcome"] == "success" and row["arrival"]["step"] > h["step"] > 0, row
    assert h["lateral_mm"] < 25 and h["height_mm"] < 55 and abs(h["yaw_deg"]) < 1 and h["speed_mm_s"] > 0, h
    assert len(h["in_hand_mm"]) == 3 and "handed over 1/1" in result.output
    # its grasp: one close of the jaws, within the 8 mm capture radius and square, that took hold
    (g,) = row["grasps"]
    assert g["held"] and g["distance_mm"] < 8 and g["misaligned_deg"] < 40 and g["step"] < h["step"], g
    assert "1 took hold" in result.output
