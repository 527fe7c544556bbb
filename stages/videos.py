"""Stage videos: GIFs of one evaluation episode of the base VLA and of the trained RLT actor.

    python stages/videos.py --task ethernet [--seed 0] [--episode 0] [--size 256]

Both policies run the same critical-phase evaluation seed (eval_base's first seed by default)
exactly as in their evaluation (rlt/report/videos.py), filmed from all three cameras side by side
at every second control step (25 fps), each camera nearest-upscaled to --size px.
Writes reports/videos/<task>_base.gif and <task>_rlt.gif.
"""

from __future__ import annotations

from pathlib import Path

import click
import torch

from _common import load_params, require_files
from rlt.envs.registry import TASKS
from rlt.eval.rollout import eval_seeds
from rlt.eval.vla_eval import SETTING_SEED_BASE, EvalBaseConfig
from rlt.report.media import write_gif
from rlt.report.videos import SIZE, film_base, film_rlt
from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.online import TrainOnlineConfig, load_checkpoint
from rlt.rl_token.checkpoint import load_vla_and_rl_token


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to film.")
@click.option("--seed", default=0, show_default=True, type=int, help="RLT run seed whose actor is filmed")
@click.option("--episode", default=0, show_default=True, type=int, help="index of the evaluation seed")
@click.option("--size", default=SIZE, show_default=True, type=click.IntRange(16, 1024), help="px per camera")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its eval_base and train_online sections.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="Reads VLA_DIR/<task>.pt and its RL token.")
@click.option("--runs-dir", default="data/runs/rlt", show_default=True, type=click.Path(file_okay=False),
              help="Reads RUNS_DIR/<task>/<seed>/checkpoint.pt (the RLT policy).")
@click.option("--out-dir", default="reports/videos", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<task>_{base,rlt}.gif.")
def main(task: str, seed: int, episode: int, size: int, params_path: str, vla_dir: str, runs_dir: str,
         out_dir: str) -> None:
    """Film the base VLA and the RLT actor on one critical-phase evaluation episode of TASK."""
    eval_cfg = load_params(params_path, "eval_base", EvalBaseConfig)
    cfg = load_params(params_path, "train_online", TrainOnlineConfig)
    vla_path, tok_path = Path(vla_dir) / f"{task}.pt", Path(vla_dir) / f"{task}_rl_token.pt"
    ckpt_path = Path(runs_dir) / task / str(seed) / "checkpoint.pt"
    require_files(vla_path, tok_path, ckpt_path)
    torch.set_num_threads(1)
    out = Path(out_dir)
    env_seed = eval_seeds(episode + 1, SETTING_SEED_BASE["critical"])[episode]
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")

    frames, row = film_base(vla, task, env_seed, eval_cfg.execute_steps, size)
    write_gif(frames, out / f"{task}_base.gif")
    click.echo(f"videos {task} base: success={row['success']} {row['seconds']:.2f} s", err=True)

    ck = load_checkpoint(ckpt_path)
    agent = RLTAgent(RLTConfig.from_dict(ck["agent"]["config"]))
    agent.load_state_dict(ck["agent"])
    frames, row = film_rlt(vla, tok, agent, task, env_seed, cfg.env, size)
    write_gif(frames, out / f"{task}_rlt.gif")
    click.echo(f"videos {task} rlt (run seed {seed}): success={row['success']} {row['seconds']:.2f} s", err=True)


if __name__ == "__main__":
    main()
