"""Roll out a checkpoint on a task and save a video: what `rlt rollout` does.

    rlt rollout --task ethernet --policy base --checkpoint data/vla/ethernet.pt --video base.gif
    rlt rollout --task ethernet --policy rlt --checkpoint data/runs/rlt/ethernet/0/checkpoint.pt \\
        --video rlt.gif --episodes 3 --setting full

Episode i runs evaluation seed i of the setting (the seeds `eval_base` and the online runs'
evaluation rounds use), exactly as in evaluation: the base VLA re-plans every
`approach_execute_steps` steps until the critical-phase detector fires and every `execute_steps`
after (`PhaseCadence`, eval_base's cadences); the RLT actor is deterministic and, in the full task, takes over from the base VLA when
the critical phase starts. Every `frame_every`-th control step the three cameras are rendered
side by side (base, left wrist, right wrist), upscaled UPSCALE times under a caption
(rlt.report.media.CameraRecorder, the recorder of the report's GIFs too).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Callable

import numpy as np

POLICIES = ("base", "rlt")
FRAME_EVERY = 2  # 50 Hz control -> 25 fps video
UPSCALE = 4  # 64x64 cameras -> 256x256 each


class RolloutError(ValueError):
    """Bad input to a rollout (the message names it); raised before any simulation."""


def check_video_path(video: str | Path) -> Path:
    """The video path, if its format can be written here (GIF always, MP4 with imageio-ffmpeg)."""
    video = Path(video)
    suffix = video.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise RolloutError(f"--video {video}: use a .gif or .mp4 file name")
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise RolloutError(f"--video {video}: writing MP4 needs imageio-ffmpeg, which is not installed "
                           f"(pip install imageio-ffmpeg), or save a .gif instead")
    return video


def check_inputs(task: str, policy: str, checkpoint: str | Path, episodes: int = 1, setting: str = "critical",
                 vla_dir: str | Path = "data/vla") -> None:
    """Raise RolloutError naming the bad argument or missing file, before anything is loaded."""
    from rlt.envs.base import SETTINGS
    from rlt.envs.registry import TASKS

    checkpoint = Path(checkpoint)
    if task not in TASKS:
        raise RolloutError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
    if policy not in POLICIES:
        raise RolloutError(f"unknown policy {policy!r}; known: {list(POLICIES)}")
    if setting not in SETTINGS:
        raise RolloutError(f"unknown setting {setting!r}; known: {list(SETTINGS)}")
    if episodes < 1:
        raise RolloutError(f"episodes must be >= 1, got {episodes}")
    if not checkpoint.is_file():
        example = f"data/vla/{task}.pt" if policy == "base" else f"data/runs/rlt/{task}/0/checkpoint.pt"
        raise RolloutError(f"checkpoint {checkpoint} not found (--policy {policy} takes e.g. {example}; "
                           f"run its stage first: dvc repro)")
    if policy == "rlt":
        for p in (Path(vla_dir) / f"{task}.pt", Path(vla_dir) / f"{task}_rl_token.pt"):
            if not p.is_file():
                raise RolloutError(f"{p} not found: an RLT actor acts on its task's VLA and RL token "
                                   f"(run `dvc repro finetune_vla@{task}`, or pass --vla-dir)")


def record(task: str, policy: str, checkpoint: str | Path, episodes: int = 1, setting: str = "critical",
           vla_dir: str | Path = "data/vla", execute_steps: int = 10, frame_every: int = FRAME_EVERY,
           approach_execute_steps: int | None = None, on_episode: Callable[[dict], None] | None = None) -> tuple[list[np.ndarray], list[dict]]:
    """Frames and one result row (success, steps, seconds, ...) per episode of `policy` on `task`.

    base: `checkpoint` is a fine-tuned VLA (data/vla/<task>.pt). rlt: `checkpoint` is an RLT run's
    checkpoint.pt; its VLA and RL token are read from `vla_dir`/<task>.pt and <task>_rl_token.pt."""
    import torch

    from rlt.eval.rollout import eval_seeds, run_episode
    from rlt.eval.vla_eval import SETTING_SEED_BASE, base_actor
    from rlt.envs.registry import make_env
    from rlt.report.media import CameraRecorder

    check_inputs(task, policy, checkpoint, episodes, setting, vla_dir)
    checkpoint = Path(checkpoint)
    vla_path, tok_path = Path(vla_dir) / f"{task}.pt", Path(vla_dir) / f"{task}_rl_token.pt"
    torch.set_num_threads(1)
    seeds = eval_seeds(episodes, SETTING_SEED_BASE[setting])
    frames: list[np.ndarray] = []
    rows = []
    with torch.no_grad():
        if policy == "base":
            from rlt.vla.checkpoint import load_vla
            from rlt.vla.policy import VLAPolicy

            vla = _load(load_vla, checkpoint, "a VLA")
            n = vla.config.image_size
            env = CameraRecorder(make_env(task, setting, image_size=n, render=False), UPSCALE * n,
                                 f"base {task}/{setting}", frame_every)
            actor = base_actor(VLAPolicy(vla, execute_steps=execute_steps, instruction=env.instruction), env,
                               approach_execute_steps)
            for seed in seeds:
                rows.append(run_episode(env, actor, seed, setting))
                frames += env.frames  # the recorder starts a new clip at every reset
                if on_episode:
                    on_episode(rows[-1])
        else:
            from rlt.rl.agent import RLTAgent
            from rlt.rl.config import RLTConfig
            from rlt.rl.online import load_checkpoint, make_rollout
            from rlt.rl_token.checkpoint import load_vla_and_rl_token

            ck = _load(load_checkpoint, checkpoint, "an RLT run checkpoint")
            if not isinstance(ck, dict) or "agent" not in ck:
                raise RolloutError(f"{checkpoint} is not an RLT run checkpoint (no agent in it)")
            if ck.get("task") not in (None, task):
                raise RolloutError(f"{checkpoint} was trained on {ck['task']!r}, not {task!r}")
            vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
            agent = RLTAgent(RLTConfig.from_dict(ck["agent"]["config"]))
            agent.load_state_dict(ck["agent"])
            run_cfg = ck.get("config") or {}
            ro = make_rollout(task, vla, tok, agent.cfg, setting, run_cfg.get("env") or {},
                              # the base's cadence before the handoff, as the run had it (train_online)
                              execute_steps=run_cfg.get("approach_execute_steps") or run_cfg.get("execute_steps", execute_steps),
                              agent=agent)
            n = ro.env.config.image_size
            ro.env = CameraRecorder(ro.env, UPSCALE * n, f"rlt {task}/{setting}", frame_every)
            for seed in seeds:
                rows.append(ro.episode(seed, setting, "eval"))
                frames += ro.env.frames
                if on_episode:
                    on_episode(rows[-1])
    return frames, rows


def _load(fn, path: Path, what: str):
    try:
        return fn(path)
    except Exception as e:  # noqa: BLE001  (a wrong file: say which and what was expected)
        raise RolloutError(f"{path} cannot be loaded as {what}: {type(e).__name__}: {e}") from None


def save_video(frames: list[np.ndarray], path: str | Path, fps: float = 50 / FRAME_EVERY) -> Path:
    """Write composed frames (H x W x 3 uint8) as a GIF (rlt.report.media.write_gif) or an MP4
    (imageio-ffmpeg), atomically."""
    from rlt.report.media import write_gif

    path = check_video_path(path)
    if not frames:
        raise RolloutError("no frames to save")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        return write_gif(frames, path, fps)
    import imageio_ffmpeg

    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=fps, macro_block_size=1)
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    tmp.replace(path)
    return path
