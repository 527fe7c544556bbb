"""Stage task_stills: a picture of each task's critical phase, rendered by the env itself.

    python stages/task_stills.py [--tasks ethernet,charger,screw,zip_tie] [--size 256] [--seed 0]

Resets each task in the critical-phase setting (the state RL starts from) with `--seed` and
renders its three cameras with MuJoCo at --size px (rlt.report.media.render_task_stills). Writes
reports/tasks/<task>.png (the cameras side by side) and reports/tasks/tasks.png (every task, one
row each: the report's "The tasks" figure).
"""

from __future__ import annotations

import os
from pathlib import Path

import click
import matplotlib.pyplot as plt
from PIL import Image

from rlt.envs.registry import TASKS
from rlt.report.figures import fig_tasks
from rlt.report.media import compose_frame, render_task_stills


@click.command()
@click.option("--tasks", default=",".join(TASKS), show_default=True, help="comma-separated task names")
@click.option("--size", default=256, show_default=True, type=click.IntRange(16, 512), help="px per camera")
@click.option("--seed", default=0, show_default=True, type=int, help="seed of the critical-phase reset")
@click.option("--out-dir", default="reports/tasks", show_default=True, type=click.Path(file_okay=False))
def main(tasks: str, size: int, seed: int, out_dir: str) -> None:
    """Render each task's critical-phase reset from its three cameras."""
    names = [t.strip() for t in tasks.split(",") if t.strip()]
    unknown = [t for t in names if t not in TASKS]
    if unknown or not names:
        raise click.BadParameter(f"unknown or no tasks {unknown or names}; known: {sorted(TASKS)}", param_hint="--tasks")
    stills, instructions = render_task_stills(names, size=size, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for task, cams in stills.items():
        tmp = out / f".{task}.tmp.png"
        Image.fromarray(compose_frame(cams, size)).save(tmp)
        os.replace(tmp, out / f"{task}.png")
    fig = fig_tasks(stills, instructions)
    fig.savefig(out / ".tasks.tmp.png", dpi=110)
    plt.close(fig)
    os.replace(out / ".tasks.tmp.png", out / "tasks.png")
    click.echo(f"task_stills: {', '.join(names)} -> {out}", err=True)


if __name__ == "__main__":
    main()
