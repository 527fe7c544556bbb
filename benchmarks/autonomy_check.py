"""The learned handoff and the learned reward on held-out episodes (issue 21, part 1).

    python benchmarks/autonomy_check.py --vla data/vla/ethernet.pt --task ethernet \
        --train 20,10 --heldout 10,5 --near-miss 10,5 --out autonomy.json [--demos data/demos/ethernet]

Records operator episodes (full task and critical-phase resets; seeds from the teleop-statistics
stream, which the demos and so the VLA never saw) and near-miss episodes of deliberately bad
scripted policies (push_only; lateral_servo where the task has one), or reads the operator's
episodes from a demos dir (split by whole episodes). Trains both classifiers on the frozen VLA's
features, then measures on the held-out episodes: the handoff's timing error against the
privileged critical-phase detector and the reward's precision, recall and false-positive rate;
and runs the checks an RL run would (check_handoff, check_precision). Prints a summary and writes
everything (with per-episode rows) as JSON to --out. Exit code 0 unless --strict and a check failed.
The train_autonomy stage runs the same code (rlt.autonomy.pipeline) on params.yaml's `autonomy` section.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click
import torch

from rlt.autonomy.classifiers import ClassifierConfig, episodes_from_demos
from rlt.autonomy.handoff import HandoffConfig
from rlt.autonomy.pipeline import measure, record_split, save_models, summary_lines
from rlt.autonomy.reward import RewardConfig
from rlt.envs.registry import TASKS
from rlt.vla.checkpoint import load_vla
from rlt.vla.demos import split_heldout
from vla_single_task import pair  # benchmarks/ is on the path when run as a script


@click.command()
@click.option("--vla", "vla_path", type=click.Path(exists=True, dir_okay=False), required=True)
@click.option("--task", type=click.Choice(sorted(TASKS)), required=True)
@click.option("--demos", "demos_dir", type=click.Path(exists=True, file_okay=False), default=None,
              help="Read the operator's episodes from this demos dir instead of recording them.")
@click.option("--heldout-frac", type=click.FloatRange(0.0, 1.0, max_open=True), default=0.3, show_default=True,
              help="With --demos: share of its episodes held out.")
@click.option("--train", "train_counts", default="20,10", show_default=True,
              help="Operator episodes to train on: full task, critical-phase reset.")
@click.option("--heldout", "held_counts", default="10,5", show_default=True,
              help="Held-out operator episodes: full task, critical-phase reset.")
@click.option("--near-miss", default="10,5", show_default=True, help="Near-miss episodes: train, held out.")
@click.option("--stride", type=click.IntRange(1), default=5, show_default=True,
              help="Control steps between frames: the base VLA's re-plan cadence the handoff is checked at.")
@click.option("--hold-steps", type=click.IntRange(0), default=25, show_default=True,
              help="Steps the hands hold still after a success (its positive frames).")
@click.option("--steps", type=click.IntRange(1), default=500, show_default=True, help="Training steps per classifier.")
@click.option("--consecutive", type=click.IntRange(1), default=3, show_default=True,
              help="Handoff hysteresis (re-plans).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=click.IntRange(1), default=1, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write the measurements as JSON here.")
@click.option("--save", "save_dir", type=click.Path(file_okay=False), default=None,
              help="Save the two classifiers (handoff.pt, reward.pt) here.")
@click.option("--strict", is_flag=True, help="Exit non-zero when a check fails.")
def main(vla_path, task, demos_dir, heldout_frac, train_counts, held_counts, near_miss, stride, hold_steps, steps,
         consecutive, seed, threads, out, save_dir, strict):
    torch.set_num_threads(threads)
    train_n, held_n, near_n = (pair(train_counts, "--train"), pair(held_counts, "--heldout"),
                               pair(near_miss, "--near-miss"))
    vla = load_vla(vla_path, device="cpu").eval()
    t0 = time.perf_counter()
    counts = {"full": (train_n[0], held_n[0]), "critical": (train_n[1], held_n[1])}
    if demos_dir:
        counts = {}  # only the near misses are recorded
    train, held = record_split(task, vla.config.image_size, counts, near_n, seed, stride, hold_steps)
    if demos_dir:
        demo_train, demo_held = split_heldout(episodes_from_demos(demos_dir, stride), heldout_frac, seed)
        train, held = demo_train + train, demo_held + held
    t_record = time.perf_counter() - t0
    cfg = ClassifierConfig(steps=steps, seed=seed)
    handoff, reward, result = measure(vla, task, train, held, cfg, HandoffConfig(consecutive=consecutive),
                                      RewardConfig())
    result = {**result, "vla": str(vla_path), "demos": demos_dir, "threads": threads, "seed": seed, "stride": stride}
    result["seconds"]["record"] = round(t_record, 2)
    if save_dir:
        save_models(save_dir, handoff, reward, result, cfg)
    for line in summary_lines(result):
        click.echo(line)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
    if strict and any(v != "ok" for v in result["checks"].values()):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
