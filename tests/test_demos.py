"""Demo datasets: Parquet round trip, corrupted-file rejection, typed params, and the
generate_demos / demos_report stages end to end on a tiny config."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from click.testing import CliRunner

from rlt.config import ConfigError, from_dict, load_section
from rlt.data.collect import DemosConfig, episode_seeds
from rlt.data.demos import (DatasetWriter, DemoFormatError, EpisodeData, decode_images, load_dataset, load_episode,
                            stack_vectors, write_episode)
from rlt.envs.base import CAMERAS, SETTINGS, EnvConfig
from rlt.envs.registry import TASKS
from rlt.envs.teleop import TeleopConfig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))


def fake_episode(T=7, size=16, seed=0, success=True) -> EpisodeData:
    rng = np.random.default_rng(seed)
    return EpisodeData(task="ethernet", instruction="insert the ethernet cable into the port", setting="critical",
                       proprio=rng.standard_normal((T, 28)).astype(np.float32),
                       action=rng.uniform(-1, 1, (T, 14)).astype(np.float32),
                       critical=np.arange(T) >= T // 2,
                       images={c: rng.integers(0, 256, (T, size, size, 3), dtype=np.uint8) for c in CAMERAS},
                       success=success)


# --- Parquet episodes ----------------------------------------------------------------------------


def test_episode_round_trip(tmp_path):
    ep = fake_episode()
    path = tmp_path / "episode_000000.parquet"
    write_episode(path, ep, episode=3, fps=50.0)
    df = load_episode(path)
    assert len(df) == 7 and list(df["frame"]) == list(range(7)) and set(df["episode"]) == {3}
    np.testing.assert_array_equal(stack_vectors(df, "proprio"), ep.proprio)
    np.testing.assert_array_equal(stack_vectors(df, "action"), ep.action)
    for cam in CAMERAS:
        np.testing.assert_array_equal(decode_images(df, cam), ep.images[cam])
    assert list(df["phase"]) == ["pre_critical"] * 3 + ["critical"] * 4
    np.testing.assert_allclose(df["timestamp"], np.arange(7) / 50.0, rtol=1e-6)
    assert df["next.done"].tolist() == [False] * 6 + [True]
    assert df["next.reward"].tolist() == [0.0] * 6 + [1.0] and df["episode_success"].all()
    assert not list(tmp_path.glob(".*tmp")), "temporary file left behind"


def test_truncated_file_is_rejected_naming_it(tmp_path):
    path = tmp_path / "episode_000000.parquet"
    write_episode(path, fake_episode(), 0, 50.0)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DemoFormatError, match="episode_000000.parquet"):
        load_episode(path)


def test_missing_column_is_rejected_naming_file_and_column(tmp_path):
    path = tmp_path / "episode_000000.parquet"
    write_episode(path, fake_episode(), 0, 50.0)
    pq.write_table(pq.read_table(path).drop_columns(["action"]), path)
    with pytest.raises(DemoFormatError, match=r"episode_000000.parquet: missing columns \['action'\]"):
        load_episode(path)


def test_wrong_vector_length_is_rejected(tmp_path):
    import pyarrow as pa

    path = tmp_path / "episode_000000.parquet"
    write_episode(path, fake_episode(), 0, 50.0)
    t = pq.read_table(path)
    short = pa.array([[0.0] * 13] * t.num_rows, pa.list_(pa.float32()))
    pq.write_table(t.set_column(t.schema.get_field_index("action"), "action", short), path)
    with pytest.raises(DemoFormatError, match="'action' row 0 has length 13, expected 14"):
        load_episode(path)


def test_dataset_meta_must_match_files(tmp_path):
    w = DatasetWriter(tmp_path / "ethernet", "ethernet", "insert", fps=50.0, image_size=16)
    w.add(fake_episode(T=5), seed=1)
    w.add(fake_episode(T=6, seed=1), seed=2)
    root = w.close()
    ds = load_dataset(root)
    assert len(ds) == 2 and ds.info["total_frames"] == 11 and ds.info["episodes_per_setting"] == {"critical": 2}
    assert len(ds.frames()) == 11
    (root / "data" / "episode_000001.parquet").unlink()
    with pytest.raises(DemoFormatError, match="episode_000001.parquet: file not found"):
        load_dataset(root)


# --- typed params --------------------------------------------------------------------------------


def write_params(path: Path, section: dict) -> Path:
    path.write_text(yaml.safe_dump({"generate_demos": section}))
    return path


def test_params_typo_names_key_and_suggests(tmp_path):
    p = write_params(tmp_path / "params.yaml", {"episodes_critcal": 3})
    with pytest.raises(ConfigError, match=r"params.yaml: generate_demos.episodes_critcal: unknown key "
                                          r"\(did you mean episodes_critical\?\)"):
        load_section(p, "generate_demos", DemosConfig)


@pytest.mark.parametrize("section, message", [
    ({"episodes_full": "ten"}, "generate_demos.episodes_full: expected int, got str 'ten'"),
    ({"episodes_full": 2.5}, "generate_demos.episodes_full: expected int"),
    ({"image_size": True}, "generate_demos.image_size: expected int, got bool"),
    ({"tasks": "ethernet"}, "generate_demos.tasks: expected a list"),
    ({"tasks": ["ethernet", "usb"]}, "unknown task"),
    ({"teleop": {"noise_sdt": 0.1}}, r"generate_demos.teleop.noise_sdt: unknown key \(did you mean noise_std\?\)"),
    ({"teleop": {"probe_prob": 2.0}}, "generate_demos.teleop: teleop.probe_prob must be in"),
    ({"stats_episodes": -1}, "stats_episodes must be >= 0"),
])
def test_params_bad_values_name_the_key(tmp_path, section, message):
    p = write_params(tmp_path / "params.yaml", section)
    with pytest.raises(ConfigError, match=message):
        load_section(p, "generate_demos", DemosConfig)


def test_params_nested_sections_and_defaults(tmp_path):
    @dataclass(frozen=True)
    class Cfg:
        env: EnvConfig = field(default_factory=EnvConfig)
        teleop: TeleopConfig = field(default_factory=TeleopConfig)
        ratio: float = 1.0

    cfg = from_dict(Cfg, {"env": {"image_size": 32, "render": False}, "teleop": {"noise_std": 0.0}, "ratio": 2})
    assert cfg.env == EnvConfig(image_size=32, render=False) and cfg.teleop.noise_std == 0.0 and cfg.ratio == 2.0
    with pytest.raises(ConfigError, match=r"config.env.image_sise: unknown key \(did you mean image_size\?\)"):
        from_dict(Cfg, {"env": {"image_sise": 32}})
    p = write_params(tmp_path / "params.yaml", {"seed": 3})
    cfg = load_section(p, "generate_demos", DemosConfig, overrides={"teleop.noise_std": 0.0})
    assert cfg.seed == 3 and cfg.teleop == TeleopConfig(noise_std=0.0) and cfg.episodes_critical == 40


def test_repo_params_yaml_is_valid():
    cfg = load_section(ROOT / "params.yaml", "generate_demos", DemosConfig)
    assert set(cfg.tasks) == set(TASKS)


# --- seeds and dvc.yaml --------------------------------------------------------------------------


def test_seed_streams_are_deterministic_and_disjoint():
    streams = {(t, s, p): episode_seeds(0, t, s, p, 60) for t in TASKS for s in SETTINGS for p in ("stats", "demos")}
    assert episode_seeds(0, "ethernet", "critical", "demos", 60) == streams[("ethernet", "critical", "demos")]
    assert episode_seeds(0, "ethernet", "critical", "demos", 5) == streams[("ethernet", "critical", "demos")][:5]
    env_seeds = [e for pairs in streams.values() for e, _ in pairs]
    assert len(set(env_seeds)) == len(env_seeds)
    assert episode_seeds(1, "ethernet", "critical", "demos", 3) != streams[("ethernet", "critical", "demos")][:3]


def test_dvc_yaml_declares_every_shared_env_module():
    """generate_demos depends on the shared rlt/envs modules file by file (so that one task's
    change does not rerun the others): a new shared module must be added to dvc.yaml."""
    stage = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["generate_demos"]
    assert stage["foreach"] == "${generate_demos.tasks}"
    deps = set(stage["do"]["deps"])
    task_modules = {TASKS[t][0].rsplit(".", 1)[1] + ".py" for t in TASKS}
    shared = {str(p.relative_to(ROOT)) for p in (ROOT / "rlt" / "envs").rglob("*.py")
              if not (p.parent.name == "tasks" and p.name in task_modules)}
    assert shared <= deps, f"add to dvc.yaml generate_demos deps: {sorted(shared - deps)}"
    assert "rlt/envs/tasks/${item}.py" in deps
    report_deps = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["demos_report"]["deps"]
    cfg = load_section(ROOT / "params.yaml", "generate_demos", DemosConfig)
    assert {f"reports/demos/{t}.json" for t in cfg.tasks} <= set(report_deps)


# --- the stages end to end -----------------------------------------------------------------------

TINY = {"tasks": ["ethernet"], "seed": 0, "image_size": 32, "episodes_critical": 1, "episodes_full": 1,
        "stats_episodes": 2}


def test_generate_demos_stage_end_to_end(tmp_path):
    import demos_report
    import generate_demos

    params = write_params(tmp_path / "params.yaml", TINY)
    out, rep = tmp_path / "demos", tmp_path / "reports"
    args = ["--task", "ethernet", "--params", str(params), "--out-dir", str(out), "--report-dir", str(rep)]
    result = CliRunner().invoke(generate_demos.main, args + ["--no-progress"])
    assert result.exit_code == 0, result.output
    info = json.loads((out / "ethernet" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["episodes_per_setting"] == {"critical": 1, "full": 1}
    assert info["image_size"] == 32 and info["fps"] == 50.0 and info["cameras"] == list(CAMERAS)
    report = json.loads((rep / "ethernet.json").read_text())
    for s in SETTINGS:
        assert report["settings"][s]["episodes"] == 2 and report["settings"][s]["demos_saved"] == 1
        assert 0.0 <= report["settings"][s]["success_rate"] <= 1.0
    ds = load_dataset(out / "ethernet")
    df = ds.load_episode(1)
    assert df["setting"].iloc[0] == "full" and set(df["phase"]) == {"pre_critical", "critical"}
    assert decode_images(df.iloc[:2], "base").shape == (2, 32, 32, 3)
    assert ds.episodes["success"].all()

    result = CliRunner().invoke(demos_report.main, ["--params", str(params), "--report-dir", str(rep)])
    assert result.exit_code == 0, result.output
    metrics = json.loads((rep / "metrics.json").read_text())
    assert metrics["tasks"]["ethernet"]["critical"]["success_rate"] == report["settings"]["critical"]["success_rate"]


def test_generate_demos_stage_stops_on_bad_param_before_work(tmp_path):
    import generate_demos

    params = write_params(tmp_path / "params.yaml", {**TINY, "episodes_critcal": 1})
    out = tmp_path / "demos"
    result = CliRunner().invoke(generate_demos.main, ["--task", "ethernet", "--params", str(params),
                                                      "--out-dir", str(out), "--report-dir", str(tmp_path)])
    assert result.exit_code != 0
    assert "generate_demos.episodes_critcal: unknown key (did you mean episodes_critical?)" in result.output
    assert not out.exists()


def test_generate_demos_help():
    import generate_demos

    result = CliRunner().invoke(generate_demos.main, ["--help"])
    assert result.exit_code == 0 and "--task" in result.output


def test_generate_demos_is_identical_for_any_worker_count(tmp_path):
    """Episodes run on worker processes in seed order: one or two workers save the same demos."""
    from rlt.data.collect import generate_demos

    cfg = {**TINY, "episodes_full": 0, "stats_episodes": 1, "episodes_critical": 2}
    reports = {}
    for workers in (1, 2):
        config = from_dict(DemosConfig, {**cfg, "workers": workers})
        reports[workers] = generate_demos("ethernet", config, tmp_path / f"w{workers}")
    a, b = (tmp_path / f"w{w}" / "data" for w in (1, 2))
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir()) and len(files) == 2
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes()
    assert reports[1]["settings"] == reports[2]["settings"]
