"""Films of evaluation episodes for the report: the base VLA and the trained RLT actor on one
critical-phase evaluation seed, exactly as they were evaluated (the base VLA re-plans every
`execute_steps`; RLT's actor is deterministic), recorded with rlt.report.media.CameraRecorder.

    film_policy(env, policy, env_seed, title)         any `act(obs)` policy (tests use a fake one)
    film_base(vla, task, env_seed, execute_steps)     the base VLA
    film_rlt(vla, rl_token, agent, task, env_seed)    RLT's actor on the frozen VLA + RL token
Each returns (frames, episode row).
"""

from __future__ import annotations

import numpy as np

from rlt.report.media import CameraRecorder

SIZE = 256  # px per camera in the GIFs (the cameras are the VLA's 64 x 64, nearest-upscaled)


def film_policy(env, policy, env_seed: int, title: str, setting: str = "critical",
                size: int = SIZE) -> tuple[list[np.ndarray], dict]:
    """One episode of `policy` on `env` (reset with `env_seed`), filmed; (frames, row)."""
    from rlt.eval.rollout import run_episode

    rec = CameraRecorder(env, size=size, title=title)
    row = run_episode(rec, policy, env_seed, setting)
    return rec.frames, row


def film_base(vla, task: str, env_seed: int, execute_steps: int, size: int = SIZE) -> tuple[list[np.ndarray], dict]:
    """The base VLA on one critical-phase evaluation seed, as eval_base runs it."""
    import torch

    from rlt.envs.registry import make_env
    from rlt.eval.vla_eval import RenderOnReplan
    from rlt.vla.policy import VLAPolicy

    env = make_env(task, "critical", image_size=vla.config.image_size, render=False)
    try:
        policy = RenderOnReplan(VLAPolicy(vla, execute_steps=execute_steps, instruction=env.instruction), env)
        with torch.no_grad():
            return film_policy(env, policy, env_seed, f"{task}: base VLA", size=size)
    finally:
        env.close()


def film_rlt(vla, rl_token, agent, task: str, env_seed: int, env_overrides: dict | None = None,
             size: int = SIZE) -> tuple[list[np.ndarray], dict]:
    """RLT's deterministic actor on one critical-phase evaluation seed, as its evaluation rounds run it."""
    from rlt.rl.online import make_rollout

    ro = make_rollout(task, vla, rl_token, agent.cfg, "critical", env_overrides or {}, agent=agent)
    rec = CameraRecorder(ro.env, size=size, title=f"{task}: RLT")
    ro.env = rec
    try:
        row = ro.episode(env_seed, "critical", "eval")
    finally:
        rec.close()
    return rec.frames, row
