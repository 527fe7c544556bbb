"""Stage train_online: one RLT run (Alg. 1) for a task and seed, resumable.

    python stages/train_online.py --task ethernet --seed 0 [--params params.yaml]

Writes data/runs/rlt/<task>/<seed>/: checkpoint.pt (agent, replay, RNG, counters, rows; keyed
by the run's params hash), episodes.parquet (one row per warmup/training episode),
eval.parquet (periodic deterministic evaluation rows) and metrics.json. The Parquet and json
are rewritten at every checkpoint. Rerunning after a kill resumes from the checkpoint if its
params hash matches; otherwise the run starts fresh and says so (never a silent resume).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import click
import pandas as pd

from _common import load_params, require_files, write_json
from rlt.envs.registry import TASKS
from rlt.rl.online import TrainOnlineConfig, load_checkpoint, summarize_run, train_online
from rlt.vla.checkpoint import load_vla_and_rl_token


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".parquet.tmp")
    os.close(fd)
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)))
@click.option("--seed", required=True, type=int)
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False))
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False))
@click.option("--warmup-dir", default="data/warmup", show_default=True, type=click.Path(file_okay=False))
@click.option("--out-dir", default="data/runs/rlt", show_default=True, type=click.Path(file_okay=False))
def main(task: str, seed: int, params_path: str, vla_dir: str, warmup_dir: str, out_dir: str) -> None:
    """Train the RLT actor-critic online on one task with one seed."""
    cfg = load_params(params_path, "train_online", TrainOnlineConfig)
    vla_path, tok_path = Path(vla_dir) / f"{task}.pt", Path(vla_dir) / f"{task}_rl_token.pt"
    warmup_path = Path(warmup_dir) / task / "buffer.pt"
    require_files(vla_path, tok_path, warmup_path)
    out = Path(out_dir) / task / str(seed)
    out.mkdir(parents=True, exist_ok=True)
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
    warmup = load_checkpoint(warmup_path)

    def write_outputs(result: dict) -> None:
        write_parquet(pd.DataFrame(result["rows"]), out / "episodes.parquet")
        write_parquet(pd.DataFrame(result["eval_rows"]), out / "eval.parquet")
        write_json(out / "metrics.json", summarize_run(result))

    try:
        result = train_online(cfg, task, seed, vla, tok, out / "checkpoint.pt", warmup=warmup,
                              on_checkpoint=write_outputs, log=lambda m: click.echo(m, err=True))
    except FloatingPointError as e:
        raise click.ClickException(f"train_online {task}/{seed} diverged: {e}. The last good checkpoint "
                                   f"{out / 'checkpoint.pt'} is intact; lower the learning rates or fix the "
                                   f"cause, then rerun") from None
    write_outputs(result)
    s = summarize_run(result)
    click.echo(f"train_online {task}/{seed}: {s.get('final_eval')} robot s / wall s = "
               f"{s.get('robot_seconds_per_wall_second', float('nan')):.2f}", err=True)


if __name__ == "__main__":
    main()
