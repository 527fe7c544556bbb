"""The pretraining corpus: many cheap teleoperated sim episodes, perturbed DART-style.

It stands in for pi0.6's broad robot-data pretraining (the paper's base is a generalist trained on
far more data than any one task's demonstrations). Per task it holds `episodes_critical` episodes
from the critical-phase reset and `episodes_full` from the home pose (approach, grasp and transport
included), run by the same scripted operator as the demos but with DART noise on the executed
actions (`rlt.data.collect.DartConfig`), so the corpus covers states off the operator's own path
and the operator's corrections from them. The task fine-tuning set stays the small demo set
(`generate_demos`); the DAgger baseline keeps its own budget (rlt/baselines/dagger.py).

Every episode is kept, failed or not: the recorded action is the operator's at that state, a
correct label whatever the perturbation did afterwards. Cameras are stored every `image_stride`-th
frame (rendering is most of an episode's cost); every frame keeps its proprio and action, so each
stored image still gets its full 50-step chunk. Same layout as the demos (rlt/data/demos.py),
seeds from the "corpus" stream of `episode_seeds` (disjoint from the demos' and the statistics').
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from rlt.config import to_dict
from rlt.data.collect import DartConfig, EpisodeResult, EpisodeRunner, check_recording_config, episode_seeds
from rlt.data.demos import DatasetWriter
from rlt.envs.base import SETTINGS
from rlt.envs.registry import TASKS, env_class
from rlt.envs.teleop import TeleopConfig


@dataclass(frozen=True)
class CorpusConfig:
    """`generate_corpus` section of params.yaml."""

    tasks: tuple[str, ...] = tuple(TASKS)
    seed: int = 0
    image_size: int = 64
    episodes_critical: int = 200  # per task, from the critical-phase reset
    episodes_full: int = 50  # per task, from the home pose
    image_stride: int = 2  # cameras on every this-many-th frame
    dart: DartConfig = field(default_factory=lambda: DartConfig(noise_std=0.3))
    teleop: TeleopConfig = field(default_factory=TeleopConfig)  # the same operator as the demos
    # recorded action: "intended" (the operator's motion before its hand's noise; cloned better,
    # docs/findings.md "The ceiling of behaviour cloning") or "executed" (what the hand did)
    label: str = "intended"
    workers: int = 2  # outputs are identical for any value

    def __post_init__(self):
        check_recording_config(self, ("episodes_critical", "episodes_full"))
        if self.image_stride < 1:
            raise ValueError(f"image_stride must be >= 1, got {self.image_stride}")

    def episodes(self, setting: str) -> int:
        return self.episodes_critical if setting == "critical" else self.episodes_full


def generate_corpus(task: str, config: CorpusConfig, out_dir: Path | str,
                    progress: Callable[[EpisodeResult], None] | None = None) -> dict:
    """Record `task`'s corpus into `out_dir` (atomically); returns the report per setting."""
    t0 = time.perf_counter()
    env = env_class(task)(setting="critical", render=False)
    writer = DatasetWriter(out_dir, task, env.instruction, fps=1.0 / env.dt, image_size=config.image_size)
    env.close()
    report: dict = {"task": task, "seed": config.seed, "image_stride": config.image_stride,
                    "dart": to_dict(config.dart), "settings": {}}
    # Unrendered envs: the cameras are rendered only at the stored frames.
    render = config.image_stride == 1
    # no worker processes to start for an empty corpus (the default: the corpus is off)
    runner = EpisodeRunner(config.workers if any(config.episodes(s) for s in SETTINGS) else 1)
    try:
        for setting in SETTINGS:
            seeds = episode_seeds(config.seed, task, setting, "corpus", config.episodes(setting))
            jobs = [(task, setting, config.image_size, render, config.teleop, e, t, True, config.dart,
                     config.image_stride, config.label) for e, t in seeds]
            results = []
            for i in range(0, len(jobs), 8 * config.workers):  # batches, so progress moves
                for r in runner.run(jobs[i:i + 8 * config.workers]):
                    writer.add(r.frames, **r.summary(), failure_reason=r.failure_reason)
                    results.append(r)
                    if progress:
                        progress(r)
            n = len(results)
            report["settings"][setting] = {
                "episodes": n, "operator_success_rate": round(sum(r.success for r in results) / n, 4) if n else None,
                "outcomes": dict(Counter(r.failure_reason or ("success" if r.success else "timeout")
                                         for r in results)),
                "frames": sum(r.steps for r in results)}
        report["episodes"] = len(writer.episodes)
        report["frames"] = writer.total_frames
        report["image_frames"] = writer.image_frames
        writer.close(seed=config.seed, kind="corpus", image_stride=config.image_stride,
                     dart=to_dict(config.dart), teleop=to_dict(config.teleop), label=config.label)
    except BaseException:
        writer.abort()
        raise
    finally:
        runner.close()
    report["wall_seconds"] = round(time.perf_counter() - t0, 1)
    return report
