"""How well a VLA's goal head reads the task geometry from its cameras, at the reset and along the approach.

    python benchmarks/perception_check.py --vla A.pt [--vla B.pt ...] [--task ethernet] [--views 300] [--rollout 100]

For each checkpoint (a perception checkpoint of `rlt.vla.perception` or a trained VLA), the goal
head's error on held-out views of the critical phase (the seed stream after the training views'),
proprio held at the mean as in perception pretraining, right arm: median absolute error (x / y in
mm, rz in deg) and the correlation of prediction and label, on three sets: the reset views, views
along the operator's approach (1 to `--rollout` steps in), and the approach views whose goal lies
within 3 mm of the hand (the last millimetres, where the final alignment is decided).
"""

from __future__ import annotations

import click
import numpy as np
import torch

from rlt.envs.registry import TASKS
from rlt.vla.checkpoint import load_vla
from rlt.vla.perception import RIGHT_RZ as RZ
from rlt.vla.perception import RIGHT_X as X
from rlt.vla.perception import RIGHT_Y as Y
from rlt.vla.perception import goal_predictions, render_views


def summary(pred: np.ndarray, goal: np.ndarray) -> str:
    err = np.abs(pred - goal)
    corr = [np.corrcoef(pred[:, k], goal[:, k])[0, 1] for k in (X, Y, RZ)]
    return (f"x / y {1e3 * np.median(err[:, X]):.2f} / {1e3 * np.median(err[:, Y]):.2f} mm, "
            f"rz {np.degrees(np.median(err[:, RZ])):.2f} deg; corr {' / '.join(f'{c:.2f}' for c in corr)}")


@click.command()
@click.option("--vla", "paths", multiple=True, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(sorted(TASKS)))
@click.option("--views", default=300, show_default=True, type=click.IntRange(min=10))
@click.option("--rollout", default=100, show_default=True, type=click.IntRange(min=1), help="Approach views up to this many operator steps in.")
def main(paths, task, views, rollout):
    torch.set_num_threads(1)
    vlas = [load_vla(p, device="cpu") for p in paths]
    size = {v.config.image_size for v in vlas}
    if len(size) > 1:
        raise click.UsageError(f"the checkpoints take different image sizes {sorted(size)}: check them separately")
    size = size.pop()
    sets = {"reset": render_views(task, "critical", views, size, seed=1),
            "approach": render_views(task, "critical", views, size, seed=1, rollout_steps=rollout, rollout_share=1.0)}
    g = sets["approach"]["goal"]
    near = np.hypot(g[:, X], g[:, Y]) < 0.003
    print(f"{task}: {views} reset views, {views} approach views (1-{rollout} steps), {near.sum()} of them within 3 mm; "
          f"CPU {torch.backends.cpu.get_cpu_capability()}")
    for path, vla in zip(paths, vlas):
        print(path)
        for name, v in sets.items():
            pred = goal_predictions(vla, v)
            print(f"  {name:9s} {summary(pred, v['goal'])}")
            if name == "approach" and near.sum() > 2:
                print(f"  {'< 3 mm':9s} {summary(pred[near], v['goal'][near])}")


if __name__ == "__main__":
    main()
