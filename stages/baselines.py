"""Stage baselines: one run of a baseline (HIL-SERL, PLD, DSRL, DAgger) on a task and seed.

    python stages/baselines.py --method dsrl --task ethernet --seed 0 [--params params.yaml]

Writes data/runs/baselines/<method>/<task>/<seed>/: episodes.parquet (training episodes),
eval.parquet (evaluation rounds on eval_base's seeds), metrics.json, and policy.pt (the trained
agent's state, or DAgger's fine-tuned VLA). Same schema as train_online's, so `evaluate` and
`report` treat every method alike. The run itself is rlt.runs.run_baseline, which `rlt grid`
calls too.
"""

from __future__ import annotations

import click
import torch

from _common import LogProgress, load_params, training_episodes
from rlt.baselines.runner import METHODS, BaselinesConfig
from rlt.envs.registry import TASKS
from rlt.runs import RunError, run_baseline


@click.command()
@click.option("--method", required=True, type=click.Choice(METHODS), help="Baseline to run.")
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to train on.")
@click.option("--seed", required=True, type=int, help="Run seed.")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its baselines section.")
@click.option("--out-dir", default="data/runs/baselines", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<method>/<task>/<seed>/.")
def main(method: str, task: str, seed: int, params_path: str, out_dir: str) -> None:
    """Train and evaluate one baseline run."""
    episodes = load_params(params_path, "baselines", BaselinesConfig).config(method).episodes_critical
    try:
        with LogProgress(f"{method} {task}/{seed}", episodes, training_episodes) as log:
            run_baseline(method, task, seed, params_path, out_dir=out_dir, log=log)
    except RunError as e:
        raise click.ClickException(str(e)) from None


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
