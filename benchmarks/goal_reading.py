"""Does a VLA's goal head read the hand-part offset where the grasp is decided? On grasp views and on
the VLA's own rollout states.

    python benchmarks/goal_reading.py --vla PATH [--vla PATH ...] [--task ethernet]
        [--grasp-views 300] [--resets 300] [--mouth 300] [--learner DIR] [--out FILE.jsonl]

For each checkpoint (a VLA or a perception checkpoint), `rlt.vla.perception.goal_reading` on
- `--grasp-views` grasp views (`rlt.vla.perception.render_grasp_views`: the operator stopped over the
  part 15-50 mm above it, the hand moved sideways by up to 15 mm and, with `--grasp-yaw`, turned by
  up to that many rad, read also for the turn: median |error| of rz and its correlation with the
  label) on seed stream 1, which no training here uses (training views use stream 0);
- `--resets` critical-phase reset views (`render_views`, seed stream 1), read as perception
  pretraining's held-out check reads them (`goal_errors`: median error x / y mm, rz deg), so a
  recipe that teaches the grasp can be checked for what it does to the reading at the critical phase;
- `--mouth` mouth views (`render_mouth_views`, seed stream 1; Ethernet and charger): the plug just above the
  port, the port moved off it by up to 3 mm and 0.05 rad, where the insertion is decided (goal_errors
  and goal_reading's correlation: the labels span only millimetres there);
- with `--learner`, a dataset that `benchmarks/vla_relabel.py --mode relabel --operator-share 0`
  recorded (its `OUT/data/<task>`): the learner's own full-task frames before the handoff, labelled
  by the operator (`vla_relabel.learner_views`), in bands of distance from the goal.
Each with proprio held at its mean, as perception pretraining trains the head (the cameras alone),
and with the views' own proprio ("..._own_proprio"), as the VLA sees them when it acts. One JSON
line per checkpoint is printed (and appended to `--out`).
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import torch

from rlt.envs.registry import TASKS, env_class
from rlt.vla.checkpoint import load_vla
from rlt.vla.perception import (MOUTH_TASKS, RIGHT_RZ, goal_errors, goal_predictions, goal_reading, render_grasp_views,
                                render_mouth_views, render_views)
from vla_relabel import learner_views  # benchmarks/ is on the path when run as a script
from vla_single_task import emit


def rz_reading(vla, views: dict) -> dict:
    """The goal head's reading of the right hand's turn on `views`: median |error| (deg), the
    labels' spread (deg) and corr(prediction, label)."""
    pred, label = goal_predictions(vla, views)[:, RIGHT_RZ], views["goal"][:, RIGHT_RZ]
    return {"views": len(label), "rz_deg": round(float(np.degrees(np.median(np.abs(pred - label)))), 2),
            "label_rz_spread_deg": round(float(np.degrees(label.std())), 2),
            "corr_rz": round(float(np.corrcoef(pred, label)[0, 1]), 2)}


@click.command()
@click.option("--vla", "paths", multiple=True, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(sorted(TASKS)))
@click.option("--grasp-views", default=300, show_default=True, type=click.IntRange(min=0))
@click.option("--grasp-yaw", default=0.0, show_default=True, type=click.FloatRange(0.0, 0.8),
              help="Turn the hand in the grasp views by up to this (rad) and read the turn too.")
@click.option("--resets", default=0, show_default=True, type=click.IntRange(min=0),
              help="Critical-phase reset views (seed stream 1) read with goal_errors.")
@click.option("--mouth", default=0, show_default=True, type=click.IntRange(min=0),
              help="Mouth views (the opening moved off the plug just above it; seed stream 1): Ethernet, charger.")
@click.option("--learner", default=None, type=click.Path(exists=True, file_okay=False),
              help="The learner's relabelled frames: vla_relabel.py --mode relabel's OUT/data/<task>.")
@click.option("--out", default=None, type=click.Path(dir_okay=False), help="Append the results here (JSON lines).")
def main(paths, task, grasp_views, grasp_yaw, resets, mouth, learner, out):
    torch.set_num_threads(1)
    if mouth and task not in MOUTH_TASKS:
        raise click.BadParameter(f"mouth views exist for {list(MOUTH_TASKS)}, not {task!r}", param_hint="--mouth")
    vlas = {p: load_vla(p, device="cpu") for p in paths}  # before any rendering: a bad checkpoint fails first
    sizes = {v.config.image_size for v in vlas.values()}
    if len(sizes) > 1:
        raise click.BadParameter(f"the checkpoints' image sizes differ: {sorted(sizes)}", param_hint="--vla")
    (size,) = sizes
    instruction = env_class(task).instruction
    grasp = render_grasp_views(task, grasp_views, size, seed=1, max_yaw=grasp_yaw) if grasp_views else None
    critical = render_views(task, "critical", resets, size, seed=1) if resets else None
    near = render_mouth_views(task, mouth, size, seed=1) if mouth else None
    own = learner_views(Path(learner), instruction) if learner else None
    if own is not None and own["images"].shape[-2] != size:
        raise click.BadParameter(f"{learner}: frames of {own['images'].shape[-2]} px, the VLA takes {size}",
                                 param_hint="--learner")
    for path, vla in vlas.items():
        row = {"vla": path, "task": task,
               "grasp_views": goal_reading(vla, grasp, bins=((0.0, 0.05),)) if grasp else None,
               "grasp_views_own_proprio": goal_reading(vla, grasp, bins=((0.0, 0.05),), own_proprio=True) if grasp else None,
               "grasp_views_rz": rz_reading(vla, grasp) if grasp and grasp_yaw else None,
               "critical_resets": {"views": resets, **goal_errors(vla, critical)} if critical else None,
               "mouth_views": {"views": mouth, **goal_errors(vla, near), **goal_reading(vla, near, bins=((0.0, 0.02),))}
               if near else None,
               "mouth_views_own_proprio": goal_reading(vla, near, bins=((0.0, 0.02),), own_proprio=True) if near else None,
               "learner": {"dir": learner, **goal_reading(vla, own)} if own is not None else None,
               "learner_own_proprio": goal_reading(vla, own, own_proprio=True) if own is not None else None}
        emit(row, out)


if __name__ == "__main__":
    main()
