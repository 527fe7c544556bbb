"""Action-chunk samples from in-memory episodes (independent of any file format).

An episode is a dict of numpy arrays
    "images":  uint8   (T, 3, H, W, 3)   cameras in CAMERAS order
    "proprio": float32 (T, 28)
    "actions": float32 (T, 14)
    "instruction": str
    "image_frames": int64 (K,)   optional: the frames that carry images (then images is (K, ...));
                                 only those frames are samples (a corpus with an image stride)
    "goal":    float32 (K, 12)   optional: the operator's goal offsets at those frames (the
                                 auxiliary pretraining target); samples without it get zeros
                                 and goal_mask False
Sample i is one frame t of one episode with the chunk a_t..a_{t+H-1}; steps past the episode end
are padded with the episode's last action and marked False in "action_mask". `collate_chunks`
stacks samples into the batch format documented in rlt/vla/model.py.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from rlt.vla.model import ACTION_DIM, CAMERAS, GOAL_DIM, PROPRIO_DIM


def _check_episode(i: int, ep: dict[str, Any]) -> int:
    for key in ("images", "proprio", "actions", "instruction"):
        if key not in ep:
            raise KeyError(f"episode {i} has no {key!r}")
    T = len(ep["actions"])
    im, pr, ac = np.asarray(ep["images"]), np.asarray(ep["proprio"]), np.asarray(ep["actions"])
    if T == 0:
        raise ValueError(f"episode {i} is empty")
    frames = episode_image_frames(ep)
    if len(frames) == 0 or np.any(np.diff(frames) <= 0) or frames[0] < 0 or frames[-1] >= T:
        raise ValueError(f"episode {i}: image_frames must be increasing frame indices in [0, {T})")
    K = len(frames)
    if im.dtype != np.uint8 or im.ndim != 5 or im.shape[:2] != (K, len(CAMERAS)) or im.shape[-1] != 3:
        raise ValueError(f"episode {i}: images must be uint8 ({K}, {len(CAMERAS)}, H, W, 3), got {im.dtype} {im.shape}")
    if pr.shape != (T, PROPRIO_DIM):
        raise ValueError(f"episode {i}: proprio must be (T={T}, {PROPRIO_DIM}), got {pr.shape}")
    if ac.shape != (T, ACTION_DIM):
        raise ValueError(f"episode {i}: actions must be (T={T}, {ACTION_DIM}), got {ac.shape}")
    if not isinstance(ep["instruction"], str):
        raise TypeError(f"episode {i}: instruction must be a str")
    return T


def episode_image_frames(ep: dict[str, Any]) -> np.ndarray:
    """The frame indices of an episode that carry images (all frames unless "image_frames" says)."""
    if "image_frames" in ep:
        return np.asarray(ep["image_frames"], dtype=np.int64)
    return np.arange(len(ep["actions"]), dtype=np.int64)


class ChunkDataset(Dataset):
    """Every frame of every episode that has images, each with its (padded, masked) action chunk."""

    def __init__(self, episodes: Sequence[dict[str, Any]], chunk_size: int = 50):
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        self.episodes = list(episodes)
        self.chunk_size = chunk_size
        for i, ep in enumerate(self.episodes):
            _check_episode(i, ep)
        # (episode, frame, row of the frame's images)
        self.index = np.array([(e, t, k) for e, ep in enumerate(self.episodes)
                               for k, t in enumerate(episode_image_frames(ep))], dtype=np.int64).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, Any]:
        e, t, k = self.index[i]
        ep = self.episodes[e]
        actions = np.asarray(ep["actions"], dtype=np.float32)
        T, H = len(actions), self.chunk_size
        n = min(H, T - t)
        chunk = np.empty((H, actions.shape[1]), dtype=np.float32)
        chunk[:n] = actions[t : t + n]
        chunk[n:] = actions[-1]  # pad with the last action (the robot holds still)
        mask = np.zeros(H, dtype=bool)
        mask[:n] = True
        goal = ep.get("goal")
        return {"images": np.asarray(ep["images"][k]), "proprio": np.asarray(ep["proprio"][t], dtype=np.float32),
                "instruction": ep["instruction"], "actions": chunk, "action_mask": mask,
                "goal": np.zeros(GOAL_DIM, np.float32) if goal is None else np.asarray(goal[k], dtype=np.float32),
                "goal_mask": goal is not None}


def collate_chunks(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack samples into the VLA batch format (torch tensors + list of instructions)."""
    return {
        "images": torch.from_numpy(np.stack([s["images"] for s in samples])),
        "proprio": torch.from_numpy(np.stack([s["proprio"] for s in samples])),
        "instruction": [s["instruction"] for s in samples],
        "actions": torch.from_numpy(np.stack([s["actions"] for s in samples])),
        "action_mask": torch.from_numpy(np.stack([s["action_mask"] for s in samples])),
        "goal": torch.from_numpy(np.stack([s["goal"] for s in samples])),
        "goal_mask": torch.tensor([bool(s["goal_mask"]) for s in samples]),
    }


def normalization_stats(episodes: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-dimension mean/std of proprio and actions over all frames (for `VLA.set_normalization`)."""
    pr = np.concatenate([np.asarray(ep["proprio"], dtype=np.float64) for ep in episodes])
    ac = np.concatenate([np.asarray(ep["actions"], dtype=np.float64) for ep in episodes])
    return {"proprio_mean": pr.mean(0).astype(np.float32), "proprio_std": pr.std(0).astype(np.float32),
            "action_mean": ac.mean(0).astype(np.float32), "action_std": ac.std(0).astype(np.float32)}
