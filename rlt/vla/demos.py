"""Demo datasets (rlt.data.demos layout) -> in-memory training episodes for `ChunkDataset`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rlt.data.demos import decode_images, image_frames, load_dataset, stack_vectors
from rlt.vla.model import CAMERAS


def load_training_episodes(root: Path | str, settings: tuple[str, ...] = ("critical", "full")) -> list[dict]:
    """Every demo episode of `root` (whose setting is in `settings`) as a ChunkDataset episode dict."""
    ds = load_dataset(root)
    episodes = []
    for _, meta in ds.episodes.iterrows():
        if meta["setting"] not in settings:
            continue
        df = ds.load_episode(int(meta["episode"]))
        images = np.stack([decode_images(df, cam) for cam in CAMERAS], axis=1)  # (K, 3, H, W, 3)
        frames = image_frames(df)
        episodes.append({
            "images": images,
            # frames that carry images (a corpus recorded with an image stride); every frame in demos
            **({"image_frames": frames} if len(frames) < len(df) else {}),
            # the operator's goal offsets at the frames with images (the auxiliary pretraining target)
            **({"goal": stack_vectors(df, "goal")[frames]} if "goal" in df.columns else {}),
            "proprio": stack_vectors(df, "proprio"),
            "actions": stack_vectors(df, "action"),
            "instruction": str(df["instruction"].iloc[0]),
            "setting": str(meta["setting"]),
            "task": str(df["task"].iloc[0]),
        })
    if not episodes:
        raise ValueError(f"{root}: no demo episodes with setting in {settings}")
    return episodes


def split_heldout(episodes: list[dict], heldout_frac: float, seed: int = 0) -> tuple[list[dict], list[dict]]:
    """Hold out whole episodes (not frames: neighbouring frames are near duplicates)."""
    if not 0.0 <= heldout_frac < 1.0:
        raise ValueError(f"heldout_frac must be in [0, 1), got {heldout_frac}")
    n_held = int(round(heldout_frac * len(episodes)))
    if heldout_frac > 0 and n_held == 0 and len(episodes) > 1:
        n_held = 1
    order = np.random.default_rng(seed).permutation(len(episodes))
    held = set(order[:n_held].tolist())
    return ([e for i, e in enumerate(episodes) if i not in held], [e for i, e in enumerate(episodes) if i in held])
