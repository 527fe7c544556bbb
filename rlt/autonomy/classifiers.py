"""Frame classifiers on the frozen VLA's embeddings: the shared part of the learned handoff and
the learned reward (issue 21; the paper's "The Complete System" and its future work).

A *labelled episode* is a list of frames (three cameras + proprio, every `stride` control steps)
with the privileged flags the env knew at each frame: `critical` (the critical-phase detector's
latched flag) and `success`. Those flags are labels for training and measuring only; a classifier
at test time sees what a robot has, the cameras and the proprio.

Features of a frame: the mean of the frozen VLA's final-layer embeddings z_1..z_M over the image
and proprio tokens (language dropped, as the RL token drops it: one fixed instruction per task)
concatenated with the proprio as the VLA normalizes it. A small MLP reads them; the VLA is never
trained here, so its embeddings are computed once per frame and the head trains in seconds.

Any object with `name` and `prob(batch) -> (B,) probabilities` (`FrameModel`) can be measured and
checked (rlt.autonomy.handoff, rlt.autonomy.reward): a learned `FrameClassifier` or a constant
one in a test.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from rlt.data.demos import decode_images, image_frames, load_dataset, stack_vectors
from rlt.envs.base import BimanualEnv
from rlt.envs.registry import make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.eval.probes import lateral_servo, push_only
from rlt.utils import atomic_torch_save, config_from_dict, state_dict_hash
from rlt.vla.checkpoint import FORMAT_VERSION, read_checkpoint, vla_hash
from rlt.vla.model import CAMERAS, VLA

# Who drives a recorded episode: the operator (demos-like, succeeds) or a deliberately bad scripted
# policy whose episodes end pressed on the rim, never seated: the near-miss negatives of the reward.
POLICIES: dict[str, Callable[[BimanualEnv], np.ndarray] | None] = {
    "teleop": None, "push_only": push_only, "lateral_servo": lateral_servo}
MOTION_DIMS = [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]  # every action dim but the two grippers


# --- labelled episodes ---------------------------------------------------------------------


@dataclass
class LabeledEpisode:
    """Frames of one episode with the privileged flags at each (labels, never classifier inputs)."""

    task: str
    setting: str  # "critical" or "full"
    instruction: str
    source: str  # who drove it: a POLICIES name or "demos"
    steps: np.ndarray  # (T,) int: the control step of each frame (0 = the reset's observation)
    images: np.ndarray  # (T, 3, H, W, 3) uint8, cameras in CAMERAS order
    proprio: np.ndarray  # (T, 28) float32
    critical: np.ndarray  # (T,) bool: the critical-phase detector's latched flag at the frame
    success: np.ndarray  # (T,) bool: the env's success holds at the frame
    critical_step: int | None  # first control step at which the detector fired (None: never)
    grasp_step: int | None  # first control step with a part held (None: never or unknown)
    # episode_features per VLA (id -> (vla, features)): the handoff and the reward read the same
    # frames through the same frozen VLA, so its embeddings are computed once per episode
    _features: dict = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.steps)

    def batch(self, rows: slice | np.ndarray) -> dict:
        """Frames `rows` in the VLA batch format."""
        n = len(self.steps[rows])
        return {"images": torch.from_numpy(np.ascontiguousarray(self.images[rows])),
                "proprio": torch.from_numpy(np.ascontiguousarray(self.proprio[rows])),
                "instruction": [self.instruction] * n}


def record_episode(env: BimanualEnv, policy: str, env_seed: int, teleop_seed: int = 0, stride: int = 5,
                   hold_steps: int = 0, max_steps: int | None = None,
                   teleop: TeleopConfig | None = None) -> LabeledEpisode:
    """Run `policy` (a POLICIES name) from `env.reset(seed=env_seed)` and keep a frame every
    `stride` control steps and at the last one. The env may run unrendered: cameras are rendered
    only at kept frames. After a success the hands hold still (grippers as they were) for
    `hold_steps` more steps, labelled by the env: the env ends an episode at success, so without
    them a success classifier would see one positive frame per episode. `max_steps` cuts an
    episode short (a bad policy's 12 s timeout is not worth rendering)."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {sorted(POLICIES)}, got {policy!r}")
    if stride < 1 or hold_steps < 0:
        raise ValueError(f"stride must be >= 1 and hold_steps >= 0, got {stride}, {hold_steps}")
    obs, info = env.reset(seed=env_seed)
    tel = make_teleop(env, teleop, seed=teleop_seed) if policy == "teleop" else None
    rows: dict[str, list] = {k: [] for k in ("steps", "images", "proprio", "critical", "success")}
    first: dict[str, int | None] = {"critical": None, "grasp": None}

    def note(step: int, keep: bool) -> None:
        if first["critical"] is None and info["critical_phase"]:
            first["critical"] = step
        if first["grasp"] is None and info["phase"] in ("transport", "critical"):
            first["grasp"] = step
        if keep:
            cams = env.render_cameras()
            rows["steps"].append(step)
            rows["images"].append(np.stack([cams[c] for c in CAMERAS]))
            rows["proprio"].append(np.asarray(obs["proprio"], np.float32))
            rows["critical"].append(bool(info["critical_phase"]))
            rows["success"].append(bool(info["success"]))

    step, done, action = 0, False, np.zeros(14, np.float32)
    note(0, True)
    while not done:
        action = (tel.act(obs) if tel is not None else POLICIES[policy](env)).astype(np.float32)
        obs, _, term, trunc, info = env.step(action)
        step += 1
        done = term or trunc or (max_steps is not None and step >= max_steps)
        note(step, done or step % stride == 0)
    if info["success"] and hold_steps:
        hold = action.copy()
        hold[MOTION_DIMS] = 0.0
        for i in range(1, hold_steps + 1):
            obs, _, _, _, info = env.step(hold)
            note(step + i, i == hold_steps or i % stride == 0)
    return LabeledEpisode(task=env.task_name, setting=env.setting, instruction=env.instruction, source=policy,
                          **{k: np.asarray(v) for k, v in rows.items()},
                          critical_step=first["critical"], grasp_step=first["grasp"])


def episodes_from_demos(root: Path | str, stride: int = 1,
                        settings: tuple[str, ...] = ("critical", "full")) -> list[LabeledEpisode]:
    """A demo dataset (rlt.data.demos layout) as labelled episodes, every `stride`-th frame and the
    last. `critical` is the frame's `phase` column; `success` is `next.reward` > 0, which the
    recorder puts on an episode's last frame when it succeeded: that frame is the observation
    *before* the seating step (the env ends the episode on success, and the state it reached is not
    saved), one step off the true success state. The grasp step is not recorded in demos (None)."""
    ds = load_dataset(root)
    out = []
    for _, meta in ds.episodes.iterrows():
        if meta["setting"] not in settings:
            continue
        df = ds.load_episode(int(meta["episode"]))
        if len(image_frames(df)) != len(df):
            raise ValueError(f"{root}: episode {meta['episode']} lacks images on some frames (a strided corpus?)")
        keep = np.unique(np.r_[np.arange(0, len(df), stride), len(df) - 1])
        critical = (df["phase"] == "critical").to_numpy()
        out.append(LabeledEpisode(
            task=str(df["task"].iloc[0]), setting=str(meta["setting"]), instruction=str(df["instruction"].iloc[0]),
            source="demos", steps=keep, images=np.stack([decode_images(df.iloc[keep], c) for c in CAMERAS], axis=1),
            proprio=stack_vectors(df, "proprio")[keep], critical=critical[keep],
            success=(df["next.reward"] > 0).to_numpy()[keep],
            critical_step=int(np.argmax(critical)) if critical.any() else None, grasp_step=None))
    return out


# --- the classifier --------------------------------------------------------------------------


class FrameModel(Protocol):
    """What the handoff and reward measures need: a name for messages and per-frame probabilities."""

    name: str

    def prob(self, batch: Mapping[str, Any]) -> np.ndarray: ...


@torch.no_grad()
def frame_features(vla: VLA, batch: Mapping[str, Any]) -> torch.Tensor:
    """(B, d_model + proprio_dim): mean of z over image and proprio tokens, and normalized proprio."""
    return embedding_features(vla, vla.embed(batch), batch)


@torch.no_grad()
def embedding_features(vla: VLA, z: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
    """frame_features from `batch`'s embeddings z = vla.embed(batch), for a caller that has them
    already (the RL rollout computes them for the RL token)."""
    keep = vla.token_indices(drop_language=True).to(z.device)
    proprio = torch.as_tensor(batch["proprio"], dtype=torch.float32, device=vla.device)
    return torch.cat([z[:, keep].mean(1), (proprio - vla.proprio_mean) / vla.proprio_std], dim=1).float().cpu()


def episode_features(vla: VLA, ep: LabeledEpisode, batch_size: int = 64) -> torch.Tensor:
    """frame_features of every frame of `ep` (T, F), computed once per (VLA, episode)."""
    hit = ep._features.get(id(vla))
    if hit is None or hit[0] is not vla:
        hit = ep._features[id(vla)] = (vla, torch.cat([frame_features(vla, ep.batch(slice(i, i + batch_size)))
                                                       for i in range(0, len(ep), batch_size)]))
    return hit[1]


@dataclass(frozen=True)
class ClassifierConfig:
    """Training of one frame classifier's head (the VLA stays frozen)."""

    hidden: int = 128  # MLP hidden width
    steps: int = 500  # Adam steps on minibatches of frames
    batch_size: int = 256  # frames per step
    lr: float = 1e-3
    weight_decay: float = 1e-4
    # Positives are rare (success: a few frames per episode): weight them by negatives/positives,
    # capped, so an untrained head does not settle on "never".
    max_pos_weight: float = 20.0
    seed: int = 0

    def __post_init__(self):
        for k in ("hidden", "steps", "batch_size"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"ClassifierConfig.{k} must be a positive int, got {v!r}")
        for k in ("lr", "max_pos_weight"):
            if not getattr(self, k) > 0:
                raise ValueError(f"ClassifierConfig.{k} must be > 0, got {getattr(self, k)!r}")
        if not self.weight_decay >= 0:
            raise ValueError(f"ClassifierConfig.weight_decay must be >= 0, got {self.weight_decay!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ClassifierConfig":
        """From params; an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)


class Head(nn.Module):
    """Standardize the features (statistics of the training frames), then an MLP to one logit."""

    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        self.mlp = nn.Sequential(nn.Linear(in_dim, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
                                 nn.Linear(hidden, 1))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp((features - self.mean) / self.std).squeeze(-1)


class FrameClassifier:
    """A head on one frozen VLA's frame features: P(label | cameras, proprio)."""

    def __init__(self, name: str, vla: VLA, head: Head):
        self.name, self.vla, self.head = name, vla, head.eval()

    @torch.no_grad()
    def prob_features(self, features: torch.Tensor) -> np.ndarray:
        return torch.sigmoid(self.head(features)).numpy()

    def prob(self, batch: Mapping[str, Any]) -> np.ndarray:
        return self.prob_features(frame_features(self.vla, batch))

    def prob_embedding(self, z: torch.Tensor, batch: Mapping[str, Any]) -> np.ndarray:
        """`prob` from `batch`'s embeddings z = self.vla.embed(batch), computed elsewhere."""
        return self.prob_features(embedding_features(self.vla, z, batch))


def episode_probs(model: FrameModel, ep: LabeledEpisode, batch_size: int = 64) -> np.ndarray:
    """model.prob of every frame of `ep` (T,); a learned head reads the episode's cached features."""
    if isinstance(model, FrameClassifier):
        return model.prob_features(episode_features(model.vla, ep, batch_size)).astype(np.float64)
    return np.concatenate([np.asarray(model.prob(ep.batch(slice(i, i + batch_size))), np.float64).reshape(-1)
                           for i in range(0, len(ep), batch_size)])


def train_classifier(name: str, vla: VLA, episodes: list[LabeledEpisode],
                     labels: Callable[[LabeledEpisode], np.ndarray], config: ClassifierConfig) -> FrameClassifier:
    """Fit a head on `episodes`' frames with `labels(ep)` (T,) bool, by weighted cross-entropy."""
    if not episodes:
        raise ValueError(f"{name}: no training episodes")
    x = torch.cat([episode_features(vla.eval(), ep) for ep in episodes])
    y = torch.from_numpy(np.concatenate([np.asarray(labels(ep), bool) for ep in episodes])).float()
    n_pos = int(y.sum())
    if n_pos == 0 or n_pos == len(y):
        raise ValueError(f"{name}: the {len(y)} training frames are all {'negative' if n_pos == 0 else 'positive'}; "
                         "a classifier needs both labels")
    gen = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    head = Head(x.shape[1], config.hidden)
    head.mean.copy_(x.mean(0))
    head.std.copy_(x.std(0).clamp_min(1e-3))  # a constant feature must not blow up
    pos_weight = torch.tensor(min((len(y) - n_pos) / n_pos, config.max_pos_weight))
    opt = torch.optim.AdamW(head.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    head.train()
    for _ in range(config.steps):
        idx = torch.randint(len(y), (min(config.batch_size, len(y)),), generator=gen)
        loss = F.binary_cross_entropy_with_logits(head(x[idx]), y[idx], pos_weight=pos_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return FrameClassifier(name, vla, head)


# --- checkpoints -----------------------------------------------------------------------------


def save_classifier(model: FrameClassifier, path: str | os.PathLike, config: ClassifierConfig,
                    meta: dict | None = None) -> str:
    """Write the head with the hash of the VLA it reads (and `meta`: e.g. its check's verdict and
    the thresholds it was checked at); returns the head's content hash."""
    sd = {k: v.detach().cpu().clone() for k, v in model.head.state_dict().items()}
    h = state_dict_hash(sd)
    atomic_torch_save({"kind": "frame_classifier", "format_version": FORMAT_VERSION, "name": model.name,
                       "config": asdict(config), "in_dim": int(model.head.mean.numel()), "state_dict": sd, "hash": h,
                       "vla_hash": vla_hash(model.vla), "meta": meta or {}}, path)
    return h


def classifier_meta(path: str | os.PathLike) -> dict:
    """The `meta` a classifier was saved with (no VLA needed: readable before any work)."""
    return read_checkpoint(path, "frame_classifier").get("meta") or {}


def load_classifier(path: str | os.PathLike, vla: VLA) -> FrameClassifier:
    """A saved head on `vla`; refuses a VLA other than the one it was trained on (its embeddings
    would mean something else, silently). The classifier carries its `checkpoint_hash` and `meta`."""
    ckpt = read_checkpoint(path, "frame_classifier")
    if ckpt["vla_hash"] != vla_hash(vla):
        raise ValueError(f"{path}: classifier {ckpt['name']!r} was trained on VLA {ckpt['vla_hash'][:12]}, "
                         f"not on this one ({vla_hash(vla)[:12]})")
    head = Head(ckpt["in_dim"], ClassifierConfig.from_dict(ckpt["config"]).hidden)
    head.load_state_dict(ckpt["state_dict"])
    model = FrameClassifier(ckpt["name"], vla, head)
    model.checkpoint_hash, model.meta = ckpt["hash"], ckpt.get("meta") or {}
    return model
