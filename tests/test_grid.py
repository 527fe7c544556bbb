"""The experiment grid (rlt/grid.py) over the per-run functions the DVC stages call (rlt/runs.py),
on a tiny VLA + RL token with real MuJoCo: enumeration and filters; the local backend running a
grid of every run kind into the stages' folders; re-invocation finishing only what is missing;
a deterministic failure reported while the rest go on; and (when Ray is installed) a real local
Ray cluster whose worker is killed mid-run: the run resumes from its checkpoint and the grid's
outputs equal the local backend's.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from click.testing import CliRunner

from rlt.grid import GridRun, cli, enumerate_grid, run_grid, select
from test_dsrl_dagger import TINY_DSRL
from test_online import TINY_MODEL, TINY_RUN, TINY_TOKEN

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
WALL = ["wall_seconds", "cum_wall_seconds"]
WALL_METRICS = ("wall_seconds", "robot_seconds_per_wall_second")
# 3 RLT seeds + 1 ablation + 1 baseline. Checkpoints after every episode and 6 episodes: the
# Ray test has a few seconds between a run's first checkpoint and its end to kill its worker.
TINY_GRID = {
    "warmup": {"steps": 60, "env": {"critical_time_limit": 1.5}},
    "train_online": {**TINY_RUN, "tasks": ["ethernet"], "seeds": [0, 1, 2], "episodes_critical": 6,
                     "eval_every": 3, "checkpoint_every": 1},
    "ablations": {"task": "ethernet", "run": ["rlt_no_bc"], "seeds": [0]},
    "baselines": {"run": ["dsrl"], "tasks": ["ethernet"], "seeds": [0], "dsrl": TINY_DSRL},
}
GRID_IDS = ["rlt/rlt/ethernet/0", "rlt/rlt/ethernet/1", "rlt/rlt/ethernet/2", "ablation/rlt_no_bc/ethernet/0",
            "baseline/dsrl/ethernet/0"]


def make_inputs(root: Path, params: dict) -> Path:
    """A project folder with params.yaml, test_online's tiny ethernet VLA + RL token (untrained,
    grippers closed: it holds the plug and hovers) and the warmup stage's buffer."""
    sys.path.insert(0, str(ROOT / "stages"))
    import warmup as warmup_stage

    from rlt.rl_token.model import RLToken, RLTokenConfig
    from rlt.rl_token.checkpoint import save_rl_token
    from rlt.vla.checkpoint import save_vla
    from rlt.vla.model import make_vla

    torch.manual_seed(0)
    vla = make_vla(TINY_MODEL, "cpu")
    mean = np.zeros(14)
    mean[[6, 13]] = 1.0
    vla.set_normalization(np.zeros(28), np.ones(28), mean, np.full(14, 0.01))
    save_vla(vla, root / "data/vla/ethernet.pt")
    save_rl_token(RLToken(RLTokenConfig.for_vla(vla.config, **TINY_TOKEN)), root / "data/vla/ethernet_rl_token.pt", vla)
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    r = CliRunner().invoke(warmup_stage.main, ["--task", "ethernet", "--params", str(root / "params.yaml"),
                                               "--vla-dir", str(root / "data/vla"), "--out-dir",
                                               str(root / "data/warmup"), "--report-dir", str(root / "reports")],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return root


def copy_project(src: Path, dst: Path) -> Path:
    shutil.copytree(src / "data", dst / "data")
    shutil.copy(src / "params.yaml", dst / "params.yaml")
    return dst


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    return make_inputs(tmp_path_factory.mktemp("inputs"), TINY_GRID)


@pytest.fixture(scope="module")
def local_grid(inputs, tmp_path_factory):
    """The tiny grid run once with the local backend, one run after another in this process."""
    root = copy_project(inputs, tmp_path_factory.mktemp("local"))
    runs = enumerate_grid(TINY_GRID)
    had_ray = "ray" in sys.modules
    rows = run_grid(runs, root / "params.yaml", root)
    assert had_ray or "ray" not in sys.modules  # the local backend never imports Ray
    return root, runs, rows


def run_tables(root: Path) -> dict[str, pd.DataFrame]:
    """Every run's Parquet (less wall-clock columns) and metrics.json (less wall-clock keys)."""
    out = {}
    for f in sorted((root / "data/runs").rglob("*.parquet")):
        out[str(f.relative_to(root))] = pd.read_parquet(f).drop(columns=WALL, errors="ignore")
    for f in sorted((root / "data/runs").rglob("metrics.json")):
        m = {k: v for k, v in json.loads(f.read_text()).items() if k not in WALL_METRICS}
        out[str(f.relative_to(root))] = pd.json_normalize(m)
    return out


def assert_same_outputs(a: Path, b: Path, only: tuple[str, ...] = ("",)):
    ta, tb = run_tables(a), run_tables(b)
    ta = {k: v for k, v in ta.items() if k.startswith(only)}
    tb = {k: v for k, v in tb.items() if k.startswith(only)}
    assert sorted(ta) == sorted(tb) and ta
    for k in ta:
        pd.testing.assert_frame_equal(ta[k], tb[k], obj=k)


# --- enumeration ---------------------------------------------------------------------------------


def test_grid_enumerates_the_dvc_matrices_and_filters(tmp_path):
    assert [r.id for r in enumerate_grid(TINY_GRID)] == GRID_IDS
    full = enumerate_grid(yaml.safe_load((ROOT / "params.yaml").read_text()))
    kinds = {k: sum(r.kind == k for r in full) for k in ("rlt", "ablation", "baseline")}
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert kinds == {"rlt": len(p["train_online"]["tasks"]) * len(p["train_online"]["seeds"]),
                     "ablation": len(p["ablations"]["run"]) * len(p["ablations"]["seeds"]),
                     "baseline": len(p["baselines"]["run"]) * len(p["baselines"]["tasks"]) * len(p["baselines"]["seeds"])}
    assert GridRun("ablation", "rlt_no_bc", "ethernet", 0).out_dir("r") == Path("r/data/runs/ablations/rlt_no_bc/ethernet/0")
    assert GridRun("rlt", "rlt", "screw", 2).out_dir("r") == Path("r/data/runs/rlt/screw/2")
    runs = enumerate_grid(TINY_GRID)
    assert [r.id for r in select(runs, ["rlt"])] == GRID_IDS[:3]
    assert [r.id for r in select(runs, ["*/*/ethernet/0"])] == [GRID_IDS[0], GRID_IDS[3], GRID_IDS[4]]
    assert [r.id for r in select(runs, ["baseline/dsrl", "rlt/rlt/ethernet/2"])] == [GRID_IDS[2], GRID_IDS[4]]
    with pytest.raises(ValueError, match="dsrll"):
        select(runs, ["baseline/dsrll"])
    with pytest.raises(ValueError, match="episodes_critcal"):
        enumerate_grid({"train_online": {"episodes_critcal": 3}})
    assert enumerate_grid({}) == []
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(TINY_GRID))
    r = CliRunner().invoke(cli, ["grid", "--params", str(tmp_path / "params.yaml"), "--only", "rlt/*/*/1", "--dry-run"])
    assert r.exit_code == 0 and r.output.split() == ["rlt/rlt/ethernet/1"]
    r = CliRunner().invoke(cli, ["grid", "--params", str(tmp_path / "params.yaml"), "--only", "pld"])
    assert r.exit_code != 0 and "matches no run" in r.output


# --- the local backend ---------------------------------------------------------------------------


def test_local_grid_writes_every_run_where_its_stage_does(local_grid):
    root, runs, rows = local_grid
    assert [r["run"] for r in rows] == GRID_IDS and {r["status"] for r in rows} == {"done"}
    for run in runs:
        out = run.out_dir(root)
        extra = "policy.pt" if run.kind == "baseline" else "checkpoint.pt"
        assert all((out / f).exists() for f in ("episodes.parquet", "eval.parquet", "metrics.json", extra)), run.id
        assert json.loads((out / "metrics.json").read_text())["done"]
        assert (pd.read_parquet(out / "episodes.parquet")["method"] == run.method).all()
        assert "attempt 1" in (root / "logs/grid" / f"{run.slug}.log").read_text()
    with open(root / "logs/grid/summary.csv") as f:
        assert [r["run"] for r in csv.DictReader(f)] == GRID_IDS


def test_grid_runs_equal_the_dvc_stages(local_grid, tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "stages"))
    import baselines as baselines_stage
    import train_online as train_stage

    root = local_grid[0]
    out = tmp_path / "stage"
    r = CliRunner().invoke(train_stage.main, ["--task", "ethernet", "--seed", "1", "--params", str(root / "params.yaml"),
                                              "--vla-dir", str(root / "data/vla"), "--warmup-dir",
                                              str(root / "data/warmup"), "--out-dir", str(out / "data/runs/rlt")])
    assert r.exit_code == 0, r.output
    monkeypatch.chdir(root)  # the baselines stage reads data/ from the working folder, as under dvc repro
    r = CliRunner().invoke(baselines_stage.main, ["--method", "dsrl", "--task", "ethernet", "--seed", "0",
                                                  "--out-dir", str(out / "data/runs/baselines")])
    assert r.exit_code == 0, r.output
    assert_same_outputs(root, out, only=("data/runs/rlt/ethernet/1", "data/runs/baselines"))


def test_reinvoked_grid_finishes_only_what_is_missing(local_grid):
    root, runs, rows = local_grid
    before = run_tables(root)
    shutil.rmtree(runs[2].out_dir(root))  # rlt/ethernet/2 lost
    again = run_grid(runs, root / "params.yaml", root, jobs=2)  # two local worker processes
    assert [r["status"] for r in again] == ["up to date", "up to date", "done", "up to date", "skipped"]
    last = (root / "logs/grid/rlt__rlt__ethernet__0.log").read_text().split("=== grid")[-1]
    assert "resuming" in last and "(finished)" in last  # train_online's fast path, nothing retrained
    after = run_tables(root)
    assert sorted(before) == sorted(after)
    for k in before:
        pd.testing.assert_frame_equal(before[k], after[k], obj=k)


def test_deterministic_failure_is_reported_and_the_rest_run(local_grid):
    root = local_grid[0]
    params = {**TINY_GRID, "train_online": {**TINY_GRID["train_online"], "tasks": ["charger", "ethernet"]}}
    (root / "params_charger.yaml").write_text(yaml.safe_dump(params))
    r = CliRunner().invoke(cli, ["grid", "--params", str(root / "params_charger.yaml"), "--root", str(root),
                                 "--only", "rlt/*/*/0", "--only", "rlt/*/*/1"])
    assert r.exit_code == 1
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.startswith("rlt/")}
    for s in (0, 1):  # charger has no VLA: fails at once, and the ethernet runs after it still run
        assert " failed " in lines[f"rlt/rlt/charger/{s}"] and "missing input" in lines[f"rlt/rlt/charger/{s}"]
        assert "data/vla/charger.pt" in lines[f"rlt/rlt/charger/{s}"]
        assert " up to date " in lines[f"rlt/rlt/ethernet/{s}"]
    assert "2 failed, 2 up to date" in r.stdout


# --- the Ray backend on a real local cluster -------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def local_ray_cluster(num_cpus: int = 2):
    """A real Ray cluster on loopback: `ray start --head --block` with `num_cpus` CPUs (that many
    worker processes), its own temp dir and auth token; yields (address, env for its drivers).

    Stopped by signalling the `ray start --block` process started here (it stops what it
    launched), then its process group; `ray stop` would also end any other Ray on the machine."""
    port, temp = _free_port(), tempfile.mkdtemp(prefix="rlt-ray-", dir="/tmp")  # short: socket paths
    env = {**os.environ, "RAY_AUTH_TOKEN": secrets.token_hex(32), "RAY_USAGE_STATS_ENABLED": "0",
           "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    ray_bin = Path(sys.executable).parent / "ray"
    log_path = Path(temp) / "head.log"
    with open(log_path, "w") as log:
        head = subprocess.Popen([str(ray_bin if ray_bin.exists() else shutil.which("ray")), "start", "--head",
                                 "--block", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus",
                                 str(num_cpus), "--include-dashboard", "false", "--disable-usage-stats",
                                 "--temp-dir", temp], env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        deadline = time.time() + 90
        while "block forever" not in log_path.read_text():
            if head.poll() is not None or time.time() > deadline:
                raise RuntimeError(f"ray start failed:\n{log_path.read_text()}")
            time.sleep(0.5)
        yield f"127.0.0.1:{port}", env
    finally:
        if head.poll() is None:
            head.terminate()
            try:
                head.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(head.pid, signal.SIGKILL)  # leftovers of this cluster only (its own group)
        except ProcessLookupError:
            pass
        shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture
def ray_cluster():
    pytest.importorskip("ray")
    with local_ray_cluster(num_cpus=2) as cluster:
        yield cluster


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install -e .[ray])")
def test_ray_grid_resumes_a_killed_run_and_matches_local(ray_cluster, local_grid, inputs, tmp_path):
    address, env = ray_cluster
    local_root = local_grid[0]
    root = copy_project(inputs, tmp_path / "ray")
    grid = subprocess.Popen([sys.executable, "-m", "rlt.grid", "grid", "--backend", "ray", "--address", address,
                             "--params", str(root / "params.yaml"), "--root", str(root), "--only", "rlt",
                             "--only", "ablation"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    # Once rlt/ethernet/0's first checkpoint lands (5 of its 6 episodes still to go), kill its worker.
    progress = root / "logs/grid/rlt__rlt__ethernet__0.json"
    killed, deadline = None, time.time() + 150
    while killed is None and grid.poll() is None and time.time() < deadline:
        try:
            p = json.loads(progress.read_text())
        except (OSError, ValueError):
            p = {}
        if p.get("status") == "running" and 1 <= p["checkpoints"] <= 3:
            os.kill(p["pid"], signal.SIGKILL)
            killed = p
        time.sleep(0.05)
    out, _ = grid.communicate(timeout=max(10, deadline - time.time()))
    assert killed is not None, out
    assert grid.returncode == 0, out
    with open(root / "logs/grid/summary.csv") as f:
        summary = {r["run"]: r for r in csv.DictReader(f)}
    assert sorted(summary) == sorted(GRID_IDS[:4]) and all(r["status"] in ("done", "up to date")
                                                           for r in summary.values()), summary
    assert [r for r in summary if summary[r]["attempts"] != "1"] == ["rlt/rlt/ethernet/0"]
    assert summary["rlt/rlt/ethernet/0"]["attempts"] == "2"
    log = (root / "logs/grid/rlt__rlt__ethernet__0.log").read_text()
    assert f"attempt 1 pid {killed['pid']}" in log and "attempt 2" in log
    resumed = log.split("attempt 2")[1]  # the retry resumed from the checkpoint, not from scratch
    m = re.search(r"resuming \S+/rlt/ethernet/0/checkpoint\.pt at episode (\d+)/6", resumed)
    assert m and killed["episodes"] <= int(m.group(1)) < 6, resumed
    assert_same_outputs(local_root, root, only=("data/runs/rlt", "data/runs/ablations"))
