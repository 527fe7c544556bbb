"""Stage videos: GIFs of one evaluation episode of the base VLA and of the trained RLT actor.

    python stages/videos.py --task ethernet [--seed 0] [--episode 0]

Both policies run the same evaluation seed (eval_base's first seed by default) exactly as in
their evaluation (the base VLA re-plans every `eval_base.execute_steps` steps; RLT's actor is
deterministic), with the base camera recorded at every second control step (25 fps).
Writes reports/videos/<task>_base.gif and <task>_rlt.gif.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import torch
from PIL import Image

from _common import load_params, require_files
from rlt.envs.registry import TASKS, make_env
from rlt.eval.rollout import eval_seeds, run_episode
from rlt.eval.vla_eval import SETTING_SEED_BASE, EvalBaseConfig, RenderOnReplan
from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.online import TrainOnlineConfig, load_checkpoint, make_rollout
from rlt.rl_token.checkpoint import load_vla_and_rl_token
from rlt.vla.policy import VLAPolicy

FRAME_EVERY = 2  # 50 Hz control -> 25 fps GIF
UPSCALE = 3  # the cameras are 64 x 64


class Recorder:
    """Env proxy that keeps the base camera's frame after every `FRAME_EVERY`-th step."""

    def __init__(self, env):
        self._env, self.frames, self._n = env, [], 0

    def __getattr__(self, name):
        return getattr(self._env, name)

    def reset(self, **kw):
        self.frames, self._n = [], 0
        out = self._env.reset(**kw)
        self.frames.append(self._env.render_cameras()["base"])
        return out

    def step(self, action):
        out = self._env.step(action)
        self._n += 1
        if self._n % FRAME_EVERY == 0 or out[2] or out[3]:
            self.frames.append(self._env.render_cameras()["base"])
        return out


def write_gif(frames: list[np.ndarray], path: Path, caption_rgb=(255, 255, 255)) -> None:
    ims = [Image.fromarray(f).resize((f.shape[1] * UPSCALE, f.shape[0] * UPSCALE), Image.NEAREST) for f in frames]
    tmp = path.with_name(f".{path.name}.tmp.gif")
    ims[0].save(tmp, save_all=True, append_images=ims[1:], duration=1000 // (50 // FRAME_EVERY), loop=0)
    tmp.replace(path)


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)))
@click.option("--seed", default=0, show_default=True, type=int, help="RLT run seed whose actor is filmed")
@click.option("--episode", default=0, show_default=True, type=int, help="index of the evaluation seed")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False))
@click.option("--out-dir", default="reports/videos", show_default=True, type=click.Path(file_okay=False))
def main(task: str, seed: int, episode: int, params_path: str, out_dir: str) -> None:
    """Film the base VLA and the RLT actor on one critical-phase evaluation episode."""
    eval_cfg = load_params(params_path, "eval_base", EvalBaseConfig)
    cfg = load_params(params_path, "train_online", TrainOnlineConfig)
    vla_path, tok_path = Path("data/vla") / f"{task}.pt", Path("data/vla") / f"{task}_rl_token.pt"
    ckpt_path = Path("data/runs/rlt") / task / str(seed) / "checkpoint.pt"
    require_files(vla_path, tok_path, ckpt_path)
    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env_seed = eval_seeds(episode + 1, SETTING_SEED_BASE["critical"])[episode]
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")

    env = Recorder(make_env(task, "critical", image_size=vla.config.image_size, render=False))
    policy = RenderOnReplan(VLAPolicy(vla, execute_steps=eval_cfg.execute_steps, instruction=env.instruction), env)
    with torch.no_grad():
        row = run_episode(env, policy, env_seed, "critical")
    write_gif(env.frames, out / f"{task}_base.gif")
    click.echo(f"videos {task} base: success={row['success']} {row['seconds']:.2f} s", err=True)

    ck = load_checkpoint(ckpt_path)
    agent = RLTAgent(RLTConfig.from_dict(ck["agent"]["config"]))
    agent.load_state_dict(ck["agent"])
    ro = make_rollout(task, vla, tok, agent.cfg, "critical", cfg.env, agent=agent)
    ro.env = Recorder(ro.env)
    row = ro.episode(env_seed, "critical", "eval")
    write_gif(ro.env.frames, out / f"{task}_rlt.gif")
    click.echo(f"videos {task} rlt (run seed {seed}): success={row['success']} {row['seconds']:.2f} s", err=True)


if __name__ == "__main__":
    main()
