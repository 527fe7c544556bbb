"""Pictures of the tasks for the report: a still of each task's critical-phase reset and GIFs of
evaluation episodes (all three cameras side by side, upscaled to a readable size).

    render_task_stills(tasks, size=256)        {task: {camera: HxWx3 uint8}} from the env itself
    CameraRecorder(env)                        env proxy that keeps a composed frame every few steps
    compose_frame(cameras, size, caption)      the three cameras side by side, nearest-upscaled
    write_gif(frames, path)                    atomic GIF write

The videos film what the policy saw: the env's own camera images (the VLA's 64 x 64), upscaled by
nearest neighbour, so a GIF shows exactly the pixels the policy acted on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

CAMERAS = ("base", "left_wrist", "right_wrist")
FRAME_EVERY = 2  # 50 Hz control -> 25 fps GIF
CAPTION_PX = 14


def render_task_stills(tasks, size: int = 256, seed: int = 0, setting: str = "critical"
                       ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, str]]:
    """Each task's cameras right after `env.reset(seed=seed)` in `setting` (the critical-phase
    reset RL starts from), rendered by MuJoCo at `size` x `size`; also returns the instructions."""
    from rlt.envs.registry import make_env

    stills, instructions = {}, {}
    for task in tasks:
        env = make_env(task, setting, image_size=size, render=False)
        try:
            env.reset(seed=seed)
            stills[task] = {c: np.asarray(img).copy() for c, img in env.render_cameras().items()}
            instructions[task] = env.instruction
        finally:
            env.close()
    return stills, instructions


def compose_frame(cameras: dict[str, np.ndarray], size: int = 256, caption: str | None = None) -> np.ndarray:
    """The cameras side by side (CAMERAS order), each nearest-upscaled to `size` x `size`, under an
    optional caption strip."""
    tiles = []
    for c in CAMERAS:
        img = np.asarray(cameras[c], dtype=np.uint8)
        if img.shape[0] != size or img.shape[1] != size:
            img = np.asarray(Image.fromarray(img).resize((size, size), Image.NEAREST))
        tiles.append(img)
    frame = np.concatenate(tiles, axis=1)
    if caption is None:
        return frame
    strip = Image.new("RGB", (frame.shape[1], CAPTION_PX), (255, 255, 255))
    ImageDraw.Draw(strip).text((4, 1), caption, fill=(0, 0, 0))
    return np.concatenate([np.asarray(strip), frame], axis=0)


class CameraRecorder:
    """Env proxy that keeps a composed frame (all three cameras) at reset, after every
    `every`-th step and after the last step, captioned with `title` and the episode time."""

    def __init__(self, env, size: int = 256, title: str = "", every: int = FRAME_EVERY):
        self._env, self.size, self.title, self.every = env, size, title, every
        self.frames: list[np.ndarray] = []
        self._n = 0

    def __getattr__(self, name):
        return getattr(self._env, name)

    def _grab(self) -> None:
        t = self._n * float(self._env.dt)
        caption = f"{self.title}   t = {t:5.2f} s   (cameras: base | left wrist | right wrist)"
        self.frames.append(compose_frame(self._env.render_cameras(), self.size, caption))

    def reset(self, **kw):
        self.frames, self._n = [], 0
        out = self._env.reset(**kw)
        self._grab()
        return out

    def step(self, action):
        out = self._env.step(action)
        self._n += 1
        if self._n % self.every == 0 or out[2] or out[3]:
            self._grab()
        return out


def write_gif(frames: list[np.ndarray], path: Path | str, fps: float = 50 / FRAME_EVERY) -> Path:
    """Write `frames` as a looping GIF at `fps`, atomically (a temp file, then rename)."""
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # One palette for the whole clip and no dithering: dithered noise differs from frame to frame
    # and defeats GIF's compression (the files came out ~3x larger).
    palette = Image.fromarray(np.concatenate(frames[:: max(1, len(frames) // 8)], axis=0)).quantize(
        colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    ims = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    tmp = path.with_name(f".{path.name}.tmp.gif")
    ims[0].save(tmp, save_all=True, append_images=ims[1:], duration=round(1000 / fps), loop=0)
    os.replace(tmp, path)
    return path
