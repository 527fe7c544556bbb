"""The autonomous loop's learned parts (issue 21): a handoff and a success reward that read the
cameras and proprio through the frozen VLA, in place of the env's privileged detectors, and the
measures that decide whether they are safe to use."""

from rlt.autonomy.classifiers import (
    ClassifierConfig,
    FrameClassifier,
    FrameModel,
    LabeledEpisode,
    episodes_from_demos,
    load_classifier,
    record_episode,
    save_classifier,
    train_classifier,
)
from rlt.autonomy.handoff import HandoffConfig, HandoffDetector, check_handoff, handoff_metrics, train_handoff
from rlt.autonomy.pipeline import AutonomyConfig, load_handoff, load_reward, save_models, train_autonomy
from rlt.autonomy.reward import RewardConfig, SuccessReward, check_precision, reward_metrics, train_reward

__all__ = ["AutonomyConfig", "ClassifierConfig", "FrameClassifier", "FrameModel", "HandoffConfig", "HandoffDetector",
           "LabeledEpisode", "RewardConfig", "SuccessReward", "check_handoff", "check_precision", "episodes_from_demos",
           "handoff_metrics", "load_classifier", "load_handoff", "load_reward", "record_episode", "reward_metrics",
           "save_classifier", "save_models", "train_autonomy", "train_classifier", "train_handoff", "train_reward"]
