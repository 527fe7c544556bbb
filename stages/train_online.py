"""Stage train_online: one RLT run (Alg. 1) for a task and seed, resumable.

    python stages/train_online.py --task ethernet --seed 0 [--params params.yaml]

Writes data/runs/rlt/<task>/<seed>/: checkpoint.pt (agent, replay, RNG, counters, rows; keyed
by the run's params hash), episodes.parquet (one row per warmup/training episode),
eval.parquet (periodic deterministic evaluation rows) and metrics.json. The Parquet and json
are rewritten at every checkpoint. Rerunning after a kill resumes from the checkpoint if its
params hash matches; otherwise the run starts fresh and says so (never a silent resume).
With train_online.handoff / reward: learned it also reads data/autonomy/<task>/handoff.pt /
reward.pt (stage train_autonomy) and refuses a missing model or one that failed its check.
The run itself is rlt.runs.run_rlt, which `rlt grid` calls too.
"""

from __future__ import annotations

import click

from _common import LogProgress, load_params, training_episodes
from rlt.envs.registry import TASKS
from rlt.rl.online import TrainOnlineConfig
from rlt.runs import RunError, run_rlt


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to train on.")
@click.option("--seed", required=True, type=int, help="Run seed (actor-critic init, batches, exploration).")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its train_online section.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="Reads VLA_DIR/<task>.pt and <task>_rl_token.pt.")
@click.option("--warmup-dir", default="data/warmup", show_default=True, type=click.Path(file_okay=False),
              help="Reads WARMUP_DIR/<task>/buffer.pt.")
@click.option("--out-dir", default="data/runs/rlt", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<task>/<seed>/.")
@click.option("--autonomy-dir", default="data/autonomy", show_default=True, type=click.Path(file_okay=False),
              help="Reads AUTONOMY_DIR/<task>/handoff.pt / reward.pt when train_online.handoff / reward is learned.")
def main(task: str, seed: int, params_path: str, vla_dir: str, warmup_dir: str, out_dir: str,
         autonomy_dir: str) -> None:
    """Train the RLT actor-critic online on one task with one seed."""
    episodes = len(load_params(params_path, "train_online", TrainOnlineConfig).schedule(task))
    try:
        with LogProgress(f"train_online {task}/{seed}", episodes, training_episodes) as log:
            run_rlt(task, seed, params_path, vla_dir=vla_dir, warmup_dir=warmup_dir, out_dir=out_dir, log=log,
                    autonomy_dir=autonomy_dir)
    except RunError as e:
        raise click.ClickException(str(e)) from None


if __name__ == "__main__":
    main()
