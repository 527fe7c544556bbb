"""The `rlt` command: one entry point for the tools beside the DVC stages.

    rlt check                 validate params.yaml (every section, every task name) before any work
    rlt repro -j 2            the pipeline, two independent stages at a time (= python -m rlt.repro)
    rlt grid --dry-run        the experiment grid, locally or on a Ray cluster
    rlt rollout --task ethernet --policy base --checkpoint data/vla/ethernet.pt --video base.gif
    rlt profiles              the params profiles and what each is for

Each subcommand is a thin wrapper over a library module (rlt/check.py, rlt/repro.py,
rlt/grid.py, rlt/rollout.py, rlt/profiles.py); the DVC stages stay `python stages/<stage>.py`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from rlt.envs.registry import TASKS
from rlt.grid import grid
from rlt.repro import repro


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """RL Token (RLT) reproduction in MuJoCo: pipeline, grid, checks and rollouts."""


cli.add_command(repro)
cli.add_command(grid)


@cli.command()
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="The params file to check.")
@click.option("--profile", default=None, help="Check the params with this profile (profiles/<name>.yaml) on top.")
def check(params_path: str, profile: str | None) -> None:
    """Validate every params section through its stage's typed config, and every task name.

    Lists every problem, each naming its key; exit status 1 if there is any."""
    from rlt.check import check_file

    try:
        problems = check_file(params_path, profile)
    except SystemExit as e:  # load_profile's unknown-profile message
        raise click.ClickException(str(e)) from None
    where = params_path + (f" + profile {profile}" if profile else "")
    if problems:
        click.echo(f"{len(problems)} problem(s):", err=True)
        for p in problems:
            click.echo(f"  {p}", err=True)
        sys.exit(1)
    click.echo(f"{where}: ok")


@cli.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="The task to roll out on.")
@click.option("--policy", required=True, type=click.Choice(["base", "rlt"]),
              help="base: a fine-tuned VLA; rlt: an RLT run's actor on its task's VLA and RL token.")
@click.option("--checkpoint", required=True, type=click.Path(dir_okay=False),
              help="base: data/vla/<task>.pt; rlt: data/runs/rlt/<task>/<seed>/checkpoint.pt.")
@click.option("--video", required=True, type=click.Path(dir_okay=False),
              help="Output video, .gif (pillow) or .mp4 (needs imageio-ffmpeg).")
@click.option("--episodes", default=1, show_default=True, type=click.IntRange(min=1),
              help="Episodes, on the setting's first evaluation seeds, one after another in the video.")
@click.option("--setting", default="critical", show_default=True, type=click.Choice(["critical", "full"]),
              help="critical: reset just before the critical phase; full: the whole task from home.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="rlt: where the task's VLA and RL token are.")
@click.option("--execute-steps", default=10, show_default=True, type=click.IntRange(min=1),
              help="base: chunk steps executed before re-planning once the critical phase started (eval_base.execute_steps).")
@click.option("--approach-execute-steps", default=None, type=click.IntRange(1, 50),
              help="base: the same before the critical-phase detector fires (eval_base.approach_execute_steps; "
                   "default: --execute-steps). An RLT run's base uses the run's own.")
def rollout(task, policy, checkpoint, video, episodes, setting, vla_dir, execute_steps, approach_execute_steps) -> None:
    """Roll out a checkpoint on a task and save a video of the three cameras."""
    from tqdm import tqdm

    from rlt.rollout import RolloutError, check_inputs, check_video_path, record, save_video

    try:
        check_video_path(video)  # before minutes of simulation
        check_inputs(task, policy, checkpoint, episodes, setting, vla_dir)
        with tqdm(total=episodes, desc=f"rollout {policy} {task}/{setting}", unit="ep", file=sys.stderr) as bar:
            def on_episode(row):
                bar.update(1)
                tqdm.write(f"episode {bar.n - 1} (seed {row['seed']}): success={row['success']} "
                           f"{row['seconds']:.2f} s", file=sys.stderr)

            frames, rows = record(task, policy, checkpoint, episodes, setting, vla_dir, execute_steps,
                                  approach_execute_steps=approach_execute_steps, on_episode=on_episode)
        path = save_video(frames, video)
    except RolloutError as e:
        raise click.ClickException(str(e)) from None
    wins = sum(r["success"] for r in rows)
    click.echo(f"{path}: {len(frames)} frames, {wins}/{len(rows)} successes")


@cli.command()
def profiles() -> None:
    """List the params profiles (profiles/*.yaml) with a one-line description each."""
    from rlt.profiles import PROFILES_DIR, describe

    paths = sorted(PROFILES_DIR.glob("*.yaml"))
    width = max((len(p.stem) for p in paths), default=0)
    for p in paths:
        click.echo(f"{p.stem.ljust(width)}  {describe(p)}")
    click.echo(f"\nuse: dvc exp run $(python -m rlt.profiles <name>)   (each is {_rel(PROFILES_DIR)}/<name>.yaml,"
               f" an overlay of params.yaml)")


def _rel(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


if __name__ == "__main__":
    cli()
