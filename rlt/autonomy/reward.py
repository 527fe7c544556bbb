"""The learned reward: a success classifier that gives RL its sparse +1 and ends the episode.

On a robot there is no info["success"]; the paper names reward models as the way to a fully
autonomous pipeline. A frame classifier (rlt.autonomy.classifiers) learns the env's success from
the three cameras and the proprio. Its dangerous error is a false success: RL gets +1 for a plug
pressed on the rim and learns to stop there. So its negatives include near misses (frames of a
deliberately bad scripted policy, the operator's frames just before seating) and `check_precision`
stops a classifier whose precision on held-out episodes is below a floor before any RL run uses it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from rlt.autonomy.classifiers import (
    ClassifierConfig,
    FrameClassifier,
    FrameModel,
    LabeledEpisode,
    episode_probs,
    train_classifier,
)
from rlt.utils import config_from_dict
from rlt.vla.model import VLA
from rlt.vla.policy import obs_to_batch


@dataclass(frozen=True)
class RewardConfig:
    """When the learned reward says "success", and what a usable one must score on held-out frames."""

    threshold: float = 0.5  # a frame is a success when P(success) exceeds this
    min_precision: float = 0.9  # check_precision: a false +1 is what breaks RL
    min_recall: float = 0.5  # check_precision: a reward that never comes teaches nothing either

    def __post_init__(self):
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"RewardConfig.threshold must be in (0, 1), got {self.threshold!r}")
        for k in ("min_precision", "min_recall"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ValueError(f"RewardConfig.{k} must be in [0, 1], got {getattr(self, k)!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RewardConfig":
        """From params; an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)


def reward_labels(ep: LabeledEpisode) -> np.ndarray:
    """(T,) bool: the env's success holds at the frame."""
    return np.asarray(ep.success, bool)


def train_reward(vla: VLA, episodes: list[LabeledEpisode], config: ClassifierConfig,
                 name: str = "reward") -> FrameClassifier:
    """The success classifier, trained on every frame of `episodes` (both settings, every source)."""
    return train_classifier(name, vla, episodes, reward_labels, config)


class SuccessReward:
    """The sparse reward from a success classifier: (1.0, True) at a frame it calls a success, else
    (0.0, False); the bool is "done", as info["success"] ends an episode."""

    def __init__(self, model: FrameModel, threshold: float = 0.5):
        RewardConfig(threshold=threshold)  # validates it, naming the key
        self.model, self.threshold = model, threshold

    def __call__(self, obs: Mapping[str, np.ndarray], instruction: str) -> tuple[float, bool]:
        return self._decide(self.model.prob(obs_to_batch(obs, instruction)))

    def from_embedding(self, batch: Mapping[str, Any], z) -> tuple[float, bool]:
        """The same decision from `batch`'s embeddings z = model.vla.embed(batch), computed elsewhere
        (a learned FrameClassifier only)."""
        return self._decide(self.model.prob_embedding(z, batch))

    def _decide(self, prob) -> tuple[float, bool]:
        p = float(np.asarray(prob).reshape(-1)[0])
        return (1.0, True) if p > self.threshold else (0.0, False)


def confusion(probs: list[np.ndarray], episodes: list[LabeledEpisode], threshold: float) -> dict:
    """Frame-level precision, recall and false-positive rate, and two episode-level counts: false
    successes (an episode that never succeeds, where the reward would have fired: RL gets a +1 for
    a failure) and premature ones (a successful episode where it fires before the true success)."""
    pred = [p > threshold for p in probs]
    y = np.concatenate([reward_labels(ep) for ep in episodes]) if episodes else np.zeros(0, bool)
    yhat = np.concatenate(pred) if pred else np.zeros(0, bool)
    tp, fp = int((y & yhat).sum()), int((~y & yhat).sum())
    fn, tn = int((y & ~yhat).sum()), int((~y & ~yhat).sum())
    failed = [(ph, ep) for ph, ep in zip(pred, episodes) if not ep.success.any()]
    succeeded = [(ph, ep) for ph, ep in zip(pred, episodes) if ep.success.any()]
    return {"frames": len(y), "positives": int(y.sum()), "tp": tp, "fp": fp, "fn": fn, "tn": tn,
            "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None,
            "false_positive_rate": fp / (fp + tn) if fp + tn else None,
            "failed_episodes": len(failed), "false_success_episodes": sum(bool(ph.any()) for ph, _ in failed),
            "successful_episodes": len(succeeded),
            "premature_success_episodes": sum(bool(ph[: int(np.argmax(ep.success))].any()) for ph, ep in succeeded)}


def reward_metrics(model: FrameModel, episodes: list[LabeledEpisode], threshold: float) -> dict:
    """`confusion` of `model` on held-out `episodes`, over all and per task."""
    probs = [episode_probs(model, ep) for ep in episodes]
    out = {"model": model.name, "threshold": threshold, "all": confusion(probs, episodes, threshold)}
    for task in sorted({ep.task for ep in episodes}):
        keep = [i for i, ep in enumerate(episodes) if ep.task == task]
        out[task] = confusion([probs[i] for i in keep], [episodes[i] for i in keep], threshold)
    return out


def check_precision(model: FrameModel, episodes: list[LabeledEpisode], config: RewardConfig) -> dict:
    """reward_metrics, or ValueError naming `model` and what it measured when its precision on the
    held-out `episodes` is below `config.min_precision` (e.g. a classifier that always says
    "success"), it never says success (precision undefined), or its recall is below `min_recall`."""
    m = reward_metrics(model, episodes, config.threshold)
    s = m["all"]
    if not s["positives"]:
        raise ValueError(f"reward model {model.name!r}: the {s['frames']} held-out frames hold no success, "
                         "so its precision and recall cannot be measured")
    if s["precision"] is None:
        raise ValueError(f"reward model {model.name!r} never says success on {s['frames']} held-out frames "
                         f"({s['positives']} successes): precision undefined, recall 0")
    if s["precision"] < config.min_precision:
        raise ValueError(f"reward model {model.name!r}: precision {s['precision']:.3f} on held-out frames "
                         f"({s['fp']} false successes, {s['tp']} true) is below min_precision {config.min_precision}")
    if s["recall"] < config.min_recall:
        raise ValueError(f"reward model {model.name!r}: recall {s['recall']:.3f} on held-out frames "
                         f"is below min_recall {config.min_recall}")
    return m
