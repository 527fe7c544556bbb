"""The train_autonomy stage's work, and what a learned RL run loads from it (issue 21).

    train_autonomy(task, vla, cfg)          record episodes, train both heads, measure and check them
    save_models(out_dir, handoff, reward, result, cfg)   <out_dir>/{handoff,reward}.pt with their verdicts
    load_handoff(path, vla) / load_reward(path, vla)     the HandoffDetector / SuccessReward of an RL run

Episodes (`record_split`): the operator's full-task and critical-phase episodes on seeds of the
teleop-statistics stream (never rendered into the demos, so the VLA never saw them) and near
misses of deliberately bad scripted policies from other resets; the first ones of each kind train,
the rest are held out. A failed check is a result, not an error: its message is the verdict,
saved in the model file and in the report, and a learned RL run refuses that model before any work.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from rlt.autonomy.classifiers import (
    ClassifierConfig,
    FrameClassifier,
    LabeledEpisode,
    classifier_meta,
    load_classifier,
    record_episode,
    save_classifier,
)
from rlt.autonomy.handoff import HandoffConfig, HandoffDetector, check_handoff, handoff_metrics, train_handoff
from rlt.autonomy.reward import RewardConfig, SuccessReward, check_precision, reward_metrics, train_reward
from rlt.config import check_ints
from rlt.data.collect import episode_seeds
from rlt.envs.registry import make_env
from rlt.utils import config_from_dict
from rlt.vla.model import VLA

OK = "ok"  # a passed check's verdict; a failed one's is the check's error message


@dataclass
class AutonomyConfig:
    """`autonomy` section of params.yaml: the learned handoff and reward of each task (stage
    train_autonomy), and the checks an RL run with `train_online.handoff / reward: learned` needs."""

    tasks: list[str] = field(default_factory=lambda: ["ethernet"])  # dvc.yaml foreach
    seed: int = 0  # episode seeds (the teleop-statistics stream; near misses from seed + 1)
    # operator episodes to train on / held out, per setting, and near misses (push_only; lateral_servo
    # where the task has one) from critical-phase resets
    train_full: int = 20
    train_critical: int = 10
    heldout_full: int = 10
    heldout_critical: int = 5
    near_miss_train: int = 10
    near_miss_heldout: int = 5
    # control steps between frames: the handoff is checked at this re-plan cadence, so it must be the
    # run's (train_online.approach_execute_steps), and the RL segment's reward looks every rlt.stride
    stride: int = 2
    hold_steps: int = 25  # steps the hands hold still after a success (its positive frames)
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)  # both heads' training
    handoff: HandoffConfig = field(default_factory=HandoffConfig)  # threshold, hysteresis, check limits
    reward: RewardConfig = field(default_factory=RewardConfig)  # threshold, precision / recall floors
    threads: int = 1

    def __post_init__(self):
        if not self.tasks:  # dvc.yaml's train_online depends on data/autonomy, which these stages make
            raise ValueError("AutonomyConfig.tasks must name at least one task")
        check_ints(self, 0, "train_full", "train_critical", "heldout_full", "heldout_critical", "near_miss_train",
                   "near_miss_heldout", "hold_steps")
        check_ints(self, 1, "stride", "threads")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AutonomyConfig":
        """From params; an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)


def record_split(task: str, image_size: int, counts: dict[str, tuple[int, int]], near_miss: tuple[int, int],
                 seed: int, stride: int, hold_steps: int) -> tuple[list[LabeledEpisode], list[LabeledEpisode]]:
    """(train, held-out) labelled episodes: `counts[setting]` = (train, held out) operator episodes
    per setting, then `near_miss` = (train, held out) near misses."""
    train, held = [], []
    for setting, (n_train, n_held) in counts.items():
        if n_train + n_held == 0:
            continue
        env = make_env(task, setting, image_size=image_size, render=False)
        for i, (e, t) in enumerate(episode_seeds(seed, task, setting, "stats", n_train + n_held)):
            (train if i < n_train else held).append(record_episode(env, "teleop", e, t, stride, hold_steps))
        env.close()
    if sum(near_miss):
        policies = ["push_only", "lateral_servo"] if task in ("ethernet", "charger") else ["push_only"]
        env = make_env(task, "critical", image_size=image_size, render=False)
        # Another base seed: the near misses start from other resets than the operator's episodes.
        for i, (e, _) in enumerate(episode_seeds(seed + 1, task, "critical", "stats", sum(near_miss))):
            # Bad policies end pressed on the rim within ~50 steps (or stall to the 12 s timeout): cap them.
            ep = record_episode(env, policies[i % len(policies)], e, stride=max(1, stride // 2), max_steps=100)
            (train if i < near_miss[0] else held).append(ep)
        env.close()
    return train, held


def verdict(check: Callable[..., Any], *args) -> str:
    """OK, or the check's error message (what a learned RL run refuses)."""
    try:
        check(*args)
        return OK
    except ValueError as e:
        return str(e)


def measure(vla: VLA, task: str, train: list[LabeledEpisode], held: list[LabeledEpisode], classifier: ClassifierConfig,
            handoff_cfg: HandoffConfig, reward_cfg: RewardConfig) -> tuple[FrameClassifier, FrameClassifier, dict]:
    """Train both heads on `train`, measure them on `held` and run the checks an RL run relies on:
    (handoff, reward, result) with the handoff's timing error against the privileged detector, the
    reward's precision / recall / false-positive rate and false-success episodes, and each verdict."""
    t0 = time.perf_counter()
    handoff, reward = train_handoff(vla, train, classifier), train_reward(vla, train, classifier)
    t_train = time.perf_counter() - t0
    result = {
        "task": task, "vla_hash": getattr(vla, "checkpoint_hash", None), "cpu": torch.backends.cpu.get_cpu_capability(),
        "classifier": asdict(classifier), "handoff_config": asdict(handoff_cfg), "reward_config": asdict(reward_cfg),
        "episodes": {split: {"full": sum(e.setting == "full" for e in eps), "frames": sum(len(e) for e in eps),
                             "near_miss": sum(e.source not in ("teleop", "demos") for e in eps), "total": len(eps)}
                     for split, eps in (("train", train), ("heldout", held))},
        "handoff": handoff_metrics(handoff, held, handoff_cfg),
        "reward": reward_metrics(reward, held, reward_cfg.threshold),
        "checks": {"handoff": verdict(check_handoff, handoff, held, handoff_cfg),
                   "reward": verdict(check_precision, reward, held, reward_cfg)},
        "seconds": {"train": round(t_train, 2)},
    }
    return handoff, reward, result


def train_autonomy(task: str, vla: VLA, cfg: AutonomyConfig, log: Callable[[str], None] = print
                   ) -> tuple[FrameClassifier, FrameClassifier, dict]:
    """The train_autonomy stage: record_split with cfg's counts, then `measure`; result["seconds"]
    has the recording's and the training's wall time."""
    t0 = time.perf_counter()
    counts = {"full": (cfg.train_full, cfg.heldout_full), "critical": (cfg.train_critical, cfg.heldout_critical)}
    train, held = record_split(task, vla.config.image_size, counts, (cfg.near_miss_train, cfg.near_miss_heldout),
                               cfg.seed, cfg.stride, cfg.hold_steps)
    t_record = time.perf_counter() - t0
    log(f"train_autonomy {task}: recorded {len(train)} train / {len(held)} held-out episodes in {t_record:.0f} s")
    handoff, reward, result = measure(vla, task, train, held, cfg.classifier, cfg.handoff, cfg.reward)
    result["seed"], result["stride"] = cfg.seed, cfg.stride
    result["seconds"]["record"] = round(t_record, 2)
    return handoff, reward, result


def summary_lines(result: dict) -> list[str]:
    """The measures and verdicts in three lines (stage log, benchmark output)."""
    h, r, n = result["handoff"]["all"], result["reward"]["all"], result["episodes"]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
    sec = result["seconds"]
    return [f"{result['task']}: {n['train']['total']} train / {n['heldout']['total']} held-out episodes, "
            f"CPU {result['cpu']}, record {sec.get('record', 0):.0f} s, train {sec['train']:.0f} s",
            f"handoff: {h['episodes']} held-out full-task episodes, never fired {fmt(h['never_fired_share'])}, "
            f"early {fmt(h['early_share'])}, error steps median {fmt(h['error_steps_q50'])} "
            f"[q10 {fmt(h['error_steps_q10'])}, q90 {fmt(h['error_steps_q90'])}]; check: {result['checks']['handoff']}",
            f"reward: precision {fmt(r['precision'])}, recall {fmt(r['recall'])}, false-positive rate "
            f"{fmt(r['false_positive_rate'])} ({r['positives']} of {r['frames']} frames positive), false-success "
            f"episodes {r['false_success_episodes']}/{r['failed_episodes']}; check: {result['checks']['reward']}"]


def save_models(out_dir: str | os.PathLike, handoff: FrameClassifier, reward: FrameClassifier, result: dict,
                classifier: ClassifierConfig) -> None:
    """<out_dir>/handoff.pt and reward.pt, each with its verdict and the thresholds it was checked
    at (and the frame stride): an RL run uses those thresholds, so it runs the model the check measured."""
    h, r = result["handoff_config"], result["reward_config"]
    common = {"task": result["task"], "stride": result.get("stride")}
    save_classifier(handoff, Path(out_dir) / "handoff.pt", classifier,
                    meta={**common, "check": result["checks"]["handoff"], "threshold": h["threshold"],
                          "consecutive": h["consecutive"]})
    save_classifier(reward, Path(out_dir) / "reward.pt", classifier,
                    meta={**common, "check": result["checks"]["reward"], "threshold": r["threshold"]})


def checked_meta(path: str | os.PathLike) -> dict:
    """The saved model's meta, or ValueError when the file is missing or its check failed (an RL
    run must not train on a reward that pays for near misses, nor hand over before the grasp)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"missing learned model {path} (run the train_autonomy stage for this task: "
                         f"dvc repro train_autonomy, with the task in autonomy.tasks)")
    meta = classifier_meta(path)
    if meta.get("check") != OK:
        raise ValueError(f"{path} failed its check in the train_autonomy stage, so no RL run uses it: "
                         f"{meta.get('check', 'no verdict saved')}")
    return meta


def load_handoff(path: str | os.PathLike, vla: VLA) -> HandoffDetector:
    """The checked learned handoff at `path` on `vla`, at the threshold and hysteresis it was checked at."""
    meta = checked_meta(path)
    return HandoffDetector(load_classifier(path, vla), meta["threshold"], meta["consecutive"])


def load_reward(path: str | os.PathLike, vla: VLA) -> SuccessReward:
    """The checked learned reward at `path` on `vla`, at the threshold it was checked at."""
    meta = checked_meta(path)
    return SuccessReward(load_classifier(path, vla), meta["threshold"])
