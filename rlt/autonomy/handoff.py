"""The learned handoff: "hand over to the RL actor now" from the cameras and proprio.

The paper's complete system has the VLA "additionally predict when to hand over execution to the
RL policy". Here a frame classifier (rlt.autonomy.classifiers) learns it from the demos' phase
labels (full-task episodes: "pre_critical" before the critical-phase detector fired, "critical"
after), and `HandoffDetector` turns its per-re-plan probabilities into one decision with a small
hysteresis. At test time nothing reads info["critical_phase"]; it only scores the detector.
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

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


@dataclass(frozen=True)
class HandoffConfig:
    """When the learned handoff fires, and what a usable one must do on held-out episodes."""

    threshold: float = 0.5  # a re-plan counts as positive when P(critical) exceeds this
    # consecutive positive re-plans before firing: one noisy frame must not hand a half-grasped part
    # to RL; the price is (consecutive - 1) re-plans of lag
    consecutive: int = 3
    max_never_share: float = 0.2  # check_handoff: at most this share of episodes may never fire
    max_early_share: float = 0.2  # check_handoff: at most this share may fire early (below)
    # an early fire: before the grasp, or (where the grasp step is unknown, e.g. demos) more than
    # this many control steps before the privileged detector
    max_early_steps: int = 50

    def __post_init__(self):
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"HandoffConfig.threshold must be in (0, 1), got {self.threshold!r}")
        if not isinstance(self.consecutive, int) or isinstance(self.consecutive, bool) or self.consecutive < 1:
            raise ValueError(f"HandoffConfig.consecutive must be an int >= 1, got {self.consecutive!r}")
        for k in ("max_never_share", "max_early_share"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ValueError(f"HandoffConfig.{k} must be in [0, 1], got {getattr(self, k)!r}")
        if not isinstance(self.max_early_steps, int) or self.max_early_steps < 0:
            raise ValueError(f"HandoffConfig.max_early_steps must be an int >= 0, got {self.max_early_steps!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "HandoffConfig":
        """From params; an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)


def handoff_labels(ep: LabeledEpisode) -> np.ndarray:
    """(T,) bool: the critical phase has begun at the frame (the demos' phase == "critical")."""
    return np.asarray(ep.critical, bool)


def train_handoff(vla: VLA, episodes: list[LabeledEpisode], config: ClassifierConfig,
                  name: str = "handoff") -> FrameClassifier:
    """The handoff classifier, trained on the full-task episodes among `episodes` (a critical-phase
    reset starts inside the phase: it holds no handover)."""
    full = [ep for ep in episodes if ep.setting == "full"]
    if not full:
        raise ValueError(f"{name}: no full-task episodes to learn the handover from")
    return train_classifier(name, vla, full, handoff_labels, config)


class HandoffDetector:
    """Fires once P(critical) stays above `threshold` for `consecutive` re-plans in a row, then
    stays fired until `reset()`. Call it at each re-plan of the base VLA (`model` None: only
    `observe` probabilities computed elsewhere)."""

    def __init__(self, model: FrameModel | None, threshold: float = 0.5, consecutive: int = 3):
        HandoffConfig(threshold=threshold, consecutive=consecutive)  # validates both, naming the key
        self.model, self.threshold, self.consecutive = model, threshold, consecutive
        self.reset()

    def reset(self) -> None:
        self.run, self.fired = 0, False

    def observe(self, p: float) -> bool:
        """Feed one re-plan's probability; True from the re-plan at which the detector fires on."""
        self.run = self.run + 1 if p > self.threshold else 0
        self.fired = self.fired or self.run >= self.consecutive
        return self.fired

    def __call__(self, obs: Mapping[str, np.ndarray], instruction: str) -> bool:
        """One re-plan's observation (cameras + proprio): has the handover happened?"""
        return self.observe(float(np.asarray(self.model.prob(obs_to_batch(obs, instruction))).reshape(-1)[0]))


def fire_frame(probs: np.ndarray, threshold: float, consecutive: int) -> int | None:
    """Index of the frame at which a HandoffDetector fed `probs` fires (None: never)."""
    det = HandoffDetector(None, threshold, consecutive)
    for i, p in enumerate(probs):
        if det.observe(float(p)):
            return i
    return None


def timing_rows(probs: list[np.ndarray], episodes: list[LabeledEpisode], config: HandoffConfig) -> list[dict]:
    """Per full-task episode: where the detector fed `probs` fires vs the privileged detector.
    `error_steps` = fire step - critical step (negative: early), in control steps."""
    rows = []
    for p, ep in zip(probs, episodes):
        i = fire_frame(p, config.threshold, config.consecutive)
        fire = None if i is None else int(ep.steps[i])
        crit = ep.critical_step
        if fire is None:
            early = False
        elif ep.grasp_step is not None:
            early = fire < ep.grasp_step
        else:
            early = crit is None or fire < crit - config.max_early_steps
        rows.append({"task": ep.task, "fire_step": fire, "critical_step": crit, "grasp_step": ep.grasp_step,
                     "error_steps": None if fire is None or crit is None else fire - crit, "early": bool(early)})
    return rows


def summarize_timing(rows: list[dict]) -> dict:
    """Share never fired / fired early, and the timing error's median and quantiles (steps)."""
    n = len(rows)
    err = np.array([r["error_steps"] for r in rows if r["error_steps"] is not None], float)
    fired = [r for r in rows if r["fire_step"] is not None]
    out = {"episodes": n, "fired": len(fired),
           "never_fired_share": (n - len(fired)) / n if n else None,
           "early_share": sum(r["early"] for r in rows) / n if n else None,
           "before_detector_share": float(np.mean(err < 0)) if len(err) else None,
           "after_detector_share": float(np.mean(err > 0)) if len(err) else None}
    for q in QUANTILES:
        out[f"error_steps_q{int(q * 100)}"] = float(np.quantile(err, q)) if len(err) else None
    out["abs_error_steps_median"] = float(np.median(np.abs(err))) if len(err) else None
    return out


def handoff_metrics(model: FrameModel, episodes: list[LabeledEpisode], config: HandoffConfig) -> dict:
    """Timing of `model`'s handoff on the full-task episodes among `episodes` (held out), per
    task and over all: {"all": summary, "<task>": summary, "rows": per-episode rows}."""
    full = [ep for ep in episodes if ep.setting == "full"]
    rows = timing_rows([episode_probs(model, ep) for ep in full], full, config)
    out = {"model": model.name, "all": summarize_timing(rows)}
    for task in sorted({r["task"] for r in rows}):
        out[task] = summarize_timing([r for r in rows if r["task"] == task])
    out["rows"] = rows
    return out


def check_handoff(model: FrameModel, episodes: list[LabeledEpisode], config: HandoffConfig) -> dict:
    """handoff_metrics, or ValueError naming `model` if it is unusable before any RL run uses it:
    it never fires on too many held-out episodes, or fires early (before the grasp) on too many
    (what a classifier that always says "hand over" does)."""
    m = handoff_metrics(model, episodes, config)
    s = m["all"]
    if not s["episodes"]:
        raise ValueError(f"handoff model {model.name!r}: no held-out full-task episodes to check it on")
    if s["never_fired_share"] > config.max_never_share:
        raise ValueError(f"handoff model {model.name!r} never fires on {s['never_fired_share']:.0%} of "
                         f"{s['episodes']} held-out episodes (max_never_share {config.max_never_share:.0%})")
    if s["early_share"] > config.max_early_share:
        raise ValueError(f"handoff model {model.name!r} fires early (before the grasp) on {s['early_share']:.0%} "
                         f"of {s['episodes']} held-out episodes (max_early_share {config.max_early_share:.0%})")
    return m
