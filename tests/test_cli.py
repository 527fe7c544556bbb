"""The `rlt` command: `check` lists every params problem by key, `repro` and `grid` refuse bad
params before launching anything, `rollout` films a checkpoint (or says clearly what is
missing), `profiles` describes each profile, and `import rlt` registers the Gymnasium ids."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from click.testing import CliRunner
from PIL import Image

from rlt.cli import cli
from rlt.profiles import PROFILES_DIR
from test_online import TINY_MODEL, TINY_RUN, TINY_TOKEN

ROOT = Path(__file__).resolve().parents[1]
PARAMS = yaml.safe_load((ROOT / "params.yaml").read_text())


def write_params(tmp_path: Path, edit) -> Path:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    edit(params)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def typos(p: dict) -> None:
    p["train_online"]["episodes_critcal"] = 3  # a misspelt key
    p["train_online"]["rlt"]["betta"] = 1.0  # a misspelt nested key
    p["eval_base"]["workers"] = "two"  # a wrong type
    p["baselines"]["tasks"] = ["ethernt"]  # an unknown task
    p["report"]["video_tasks"] = ["scrw"]  # an unknown task in a section without a typed config


def test_check_passes_params_and_every_profile():
    r = CliRunner().invoke(cli, ["check", "--params", str(ROOT / "params.yaml")])
    assert r.exit_code == 0, r.output
    for profile in sorted(p.stem for p in PROFILES_DIR.glob("*.yaml")):
        r = CliRunner().invoke(cli, ["check", "--params", str(ROOT / "params.yaml"), "--profile", profile])
        assert r.exit_code == 0, (profile, r.output)


def test_check_lists_every_problem_with_its_key(tmp_path):
    r = CliRunner().invoke(cli, ["check", "--params", str(write_params(tmp_path, typos))])
    assert r.exit_code == 1
    for key in ("train_online.episodes_critcal: unknown key (did you mean episodes_critical?)",
                "train_online.rlt.betta: unknown key (did you mean beta?)",
                "eval_base.workers: expected int", "baselines.tasks: unknown task 'ethernt'",
                "report.video_tasks: unknown task 'scrw'"):
        assert key in r.output, r.output
    assert "5 problem(s)" in r.output


def test_check_names_the_per_task_deps_dvc_yaml_must_spell_out(tmp_path):
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    dvc["stages"]["pretrain_vla"]["do"]["deps"].remove("data/demos/screw")  # a task's files left out
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump(dvc))
    path = write_params(tmp_path, lambda p: p["generate_demos"].update(tasks=["ethernet", "charger", "screw"]))
    r = CliRunner().invoke(cli, ["check", "--params", str(path)])
    assert r.exit_code == 1
    assert "pretrain_vla: deps name no file of task 'screw'" in r.output, r.output
    assert "demos_report: deps name files of task 'zip_tie', which generate_demos.tasks does not list" in r.output


def test_repro_checks_params_before_launching_anything(tmp_path, monkeypatch):
    write_params(tmp_path, typos)
    monkeypatch.chdir(tmp_path)  # no DVC repo here: a launch would fail differently
    r = CliRunner().invoke(cli, ["repro", "--dry"])
    assert r.exit_code == 1 and "nothing launched" in r.output and "episodes_critcal" in r.output, r.output
    assert not (tmp_path / "logs").exists()


def test_grid_refuses_an_unknown_task(tmp_path):
    path = write_params(tmp_path, lambda p: p["baselines"].update(tasks=["ethernt"]))
    r = CliRunner().invoke(cli, ["grid", "--params", str(path), "--dry-run"])
    assert r.exit_code == 1 and "baselines.tasks: unknown task 'ethernt'" in r.output, r.output
    r = CliRunner().invoke(cli, ["grid", "--params", str(ROOT / "params.yaml"), "--dry-run"])
    assert r.exit_code == 0 and "rlt/rlt/ethernet/0" in r.output, r.output


def test_profiles_lists_each_profile_with_a_description():
    r = CliRunner().invoke(cli, ["profiles"])
    assert r.exit_code == 0, r.output
    for p in PROFILES_DIR.glob("*.yaml"):
        line = next(x for x in r.output.splitlines() if x.startswith(p.stem + " "))
        assert len(line.split(None, 1)[1]) > 10, line


def test_import_rlt_registers_the_gymnasium_ids():
    code = "import rlt, gymnasium as g; print(sorted(k for k in g.registry if k.startswith('rlt/')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['rlt/Charger-v0', 'rlt/Ethernet-v0', 'rlt/Screw-v0', 'rlt/ZipTie-v0']"


def test_repro_log_tail_reads_the_last_tqdm_update(tmp_path):
    from rlt.repro import last_log_line

    log = tmp_path / "s.log"
    log.write_text("Running stage 'x':\nfinetune:  10%|# | 150/1500\rfinetune:  20%|## | 300/1500\r")
    assert last_log_line(log) == "finetune:  20%|## | 300/1500"
    assert last_log_line(tmp_path / "missing.log") == ""


# --- rollout -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """test_online's tiny untrained ethernet VLA + RL token, and an RLT checkpoint of an untrained
    actor with a 0.5 s critical phase (the rollout reads its env overrides)."""
    from rlt.rl.agent import RLTAgent
    from rlt.rl.online import TrainOnlineConfig, run_config
    from rlt.rl_token.model import RLToken, RLTokenConfig
    from rlt.rl_token.checkpoint import save_rl_token
    from rlt.vla.checkpoint import save_vla
    from rlt.vla.model import make_vla

    root = tmp_path_factory.mktemp("rollout")
    torch.manual_seed(0)
    vla = make_vla(TINY_MODEL, "cpu")
    vla.set_normalization(np.zeros(28), np.ones(28), np.zeros(14), np.full(14, 0.01))
    save_vla(vla, root / "vla/ethernet.pt")
    tok = RLToken(RLTokenConfig.for_vla(vla.config, **TINY_TOKEN))
    save_rl_token(tok, root / "vla/ethernet_rl_token.pt", vla)
    from rlt.config import from_dict

    cfg = from_dict(TrainOnlineConfig, {**TINY_RUN, "env": {"critical_time_limit": 0.5}})
    agent = RLTAgent(run_config(cfg, tok, 0, "ethernet"))
    torch.save({"task": "ethernet", "agent": agent.state_dict(),
                "config": {"env": {"critical_time_limit": 0.5}, "execute_steps": 20}}, root / "checkpoint.pt")
    return root


def test_rollout_films_an_rlt_checkpoint(checkpoints, tmp_path):
    video = tmp_path / "rlt.gif"
    r = CliRunner().invoke(cli, ["rollout", "--task", "ethernet", "--policy", "rlt", "--checkpoint",
                                 str(checkpoints / "checkpoint.pt"), "--vla-dir", str(checkpoints / "vla"),
                                 "--video", str(video), "--episodes", "2"])
    assert r.exit_code == 0, r.output
    gif = Image.open(video)
    # 2 episodes of 25 control steps, a frame every 2nd step plus reset and last: 2 x 14 frames
    from rlt.report.media import CAPTION_PX

    assert gif.n_frames == 28 and gif.size == (3 * 32 * 4, 32 * 4 + CAPTION_PX)
    assert "0/2 successes" in r.output


def test_rollout_refuses_missing_or_wrong_inputs(checkpoints, tmp_path):
    base = ["rollout", "--task", "ethernet", "--video", str(tmp_path / "v.gif")]
    r = CliRunner().invoke(cli, [*base, "--policy", "base", "--checkpoint", str(tmp_path / "nope.pt")])
    assert r.exit_code == 1 and "checkpoint" in r.output and "nope.pt not found" in r.output, r.output
    r = CliRunner().invoke(cli, [*base, "--policy", "rlt", "--checkpoint", str(checkpoints / "checkpoint.pt"),
                                 "--vla-dir", str(tmp_path)])
    assert r.exit_code == 1 and "ethernet.pt not found" in r.output, r.output
    r = CliRunner().invoke(cli, [*base, "--policy", "rlt", "--checkpoint", str(checkpoints / "vla/ethernet.pt"),
                                 "--vla-dir", str(checkpoints / "vla")])
    assert r.exit_code == 1 and "not an RLT run checkpoint" in r.output, r.output
    r = CliRunner().invoke(cli, ["rollout", "--task", "ethernt", "--policy", "base", "--checkpoint", "x",
                                 "--video", "v.gif"])
    assert r.exit_code == 2 and "ethernt" in r.output
    r = CliRunner().invoke(cli, [*base[:-1], str(tmp_path / "v.avi"), "--policy", "base", "--checkpoint",
                                 str(checkpoints / "vla/ethernet.pt")])
    assert r.exit_code == 1 and ".gif or .mp4" in r.output
    assert not list(tmp_path.iterdir())  # nothing written


# --- stages: help text and progress ------------------------------------------------------------

STAGES = ("generate_demos", "demos_report", "pretrain_vla", "pretrain_resnet", "eval_base", "warmup",
          "train_online", "ablations", "baselines", "train_autonomy")


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_option_has_help(stage):
    import importlib

    import click

    sys.path.insert(0, str(ROOT / "stages"))
    main = importlib.import_module(stage).main
    assert main.help
    assert [p.name for p in main.params if isinstance(p, click.Option) and not p.help] == []


def test_log_progress_follows_the_runs_log_lines():
    sys.path.insert(0, str(ROOT / "stages"))
    from _common import logged_step_of, logged_steps, training_episodes

    n = 0
    for msg in ("train_online ethernet/0: learning starts with 2000 transitions",
                "train_online ethernet/0 warmup ep 0: success=False steps=600",  # a warmup top-up
                "train_online ethernet/0 ep 0 [critical]: success=True steps=120",
                "dsrl ethernet/0 ep 1: success=False steps=600 interventions=2",
                "pld ethernet/0 probe ep 3: success=False steps=600",
                "train_online ethernet/0 eval after 2 episodes [critical]: success 1/10"):
        n = training_episodes(msg, n)
    assert n == 2
    assert training_episodes("train_online ethernet/0: resuming data/x.pt at episode 10/20 (ok)", 0) == 10
    assert logged_steps("warmup ethernet ep 3: success=False steps=612 ...", 100) == 712
    assert logged_step_of("pretrain_resnet10 step 150/400: loss 2.1", 100) == 150


# --- the front page --------------------------------------------------------------------------


def test_readme_opens_with_the_two_commands_and_ci_runs_the_second():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert lines[0].strip() == "pip install -e . && python -m rlt.repro -j 2"
    assert lines[1].startswith("pip install -e ") and lines[1].strip().endswith("&& pytest")
    ci = [x.strip() for x in (ROOT / ".ci/run").read_text().splitlines()]
    assert lines[1].strip() in ci  # CI runs exactly the README's test command
    assert "[test,ray]" in lines[1]  # so tests/test_grid.py's Ray cluster test runs in CI
    assert (ROOT / "README.md").stat().st_size < 12_000


# Pages other sessions are writing; drop a name here once its page is committed.
PENDING_PAGES: set[str] = set()


@pytest.mark.parametrize("page", ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))])
def test_relative_links_resolve(page):
    import re

    text = (ROOT / page).read_text()
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        path = ((ROOT / page).parent / target).resolve()
        if str(path.relative_to(ROOT)) in PENDING_PAGES:
            continue
        assert path.exists(), f"{page}: link to {target} does not resolve"
