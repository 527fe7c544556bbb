"""Relabelled learner rollouts (DAgger, Ross et al. 2011) for the pretraining corpus.

The operator corpus (rlt/data/corpus.py) covers the operator's own path, and DART bursts around
it did not cover what a learner does wrong (docs/findings.md). Here the *VLA* drives, at the base's
own cadence (`PhaseCadence`: every `approach_execute_steps` until the critical-phase detector
fires, a fresh chunk there, then every `execute_steps`), while the reactive operator runs beside it
every step and labels each visited state with what it would do there (`Teleoperator.intended`, its
goal offsets). With `operator_share` > 0 the operator drives some chunks instead (DAgger's beta
mixture, per chunk), so an episode whose learner is stuck still moves on through the task.

Episodes end as the env ends them (a learner failure such as hand_under_table included): the
states up to the failure are the ones the learner needs labels for. Cameras are stored every
`image_stride`-th frame, like the corpus. Seeds come from the "relabel" stream of
`episode_seeds` (disjoint from the demos', the corpus' and evaluation's). This is part of the
pretraining data (the stand-in for pi0.6's broad data), separate from the DAgger *baseline*
(rlt/baselines/dagger.py), which keeps its own budget of interventions.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from rlt.config import to_dict
from rlt.data.collect import LABELS, EpisodeResult, episode_seeds
from rlt.data.demos import DatasetWriter, EpisodeData
from rlt.envs.base import CAMERAS, SETTINGS, BimanualEnv
from rlt.envs.registry import TASKS, make_env, make_teleop
from rlt.envs.teleop import TeleopConfig


@dataclass(frozen=True)
class RelabelConfig:
    """How many learner rollouts to relabel, and how the learner and the operator share them."""

    seed: int = 0
    episodes_critical: int = 0  # per task, from the critical-phase reset
    episodes_full: int = 100  # per task, from the home pose
    operator_share: float = 0.0  # chance that the operator drives a chunk (DAgger's beta); 0: the learner only
    execute_steps: int = 10  # the learner's cadence once the critical-phase detector fired (RLT's C)
    approach_execute_steps: int = 5  # its cadence before (eval_base.approach_execute_steps)
    image_stride: int = 2  # cameras stored on every this-many-th frame
    label: str = "intended"  # the operator's action recorded: "intended" or "executed"
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    noise_scale: float = 1.0  # the learner's flow-noise temperature (VLAPolicy)
    workers: int = 1  # outputs are identical for any value

    def __post_init__(self):
        if self.label not in LABELS:
            raise ValueError(f"label must be one of {list(LABELS)}, got {self.label!r}")
        if self.episodes_critical < 0 or self.episodes_full < 0:
            raise ValueError("episodes_critical and episodes_full must be >= 0")
        if not 0.0 <= self.operator_share <= 1.0:
            raise ValueError(f"operator_share must be in [0, 1], got {self.operator_share}")
        for k in ("execute_steps", "approach_execute_steps"):
            if not 1 <= getattr(self, k) <= 50:
                raise ValueError(f"{k} must be in [1, 50], got {getattr(self, k)}")
        if self.image_stride < 1 or self.workers < 1:
            raise ValueError("image_stride and workers must be >= 1")
        if not self.noise_scale >= 0:
            raise ValueError(f"noise_scale must be >= 0, got {self.noise_scale}")

    def episodes(self, setting: str) -> int:
        return self.episodes_critical if setting == "critical" else self.episodes_full


def run_relabelled_episode(env: BimanualEnv, policy, cfg: RelabelConfig, env_seed: int,
                           teleop_seed: int) -> tuple[EpisodeResult, dict]:
    """One learner rollout from `env.reset(seed=env_seed)` with the operator's labels on every frame.

    `policy` is a VLAPolicy; returns (the episode, with its frames; {"operator_steps": steps the
    operator drove, "handed_over": whether the critical-phase detector fired})."""
    obs, info = env.reset(seed=env_seed)
    tel = make_teleop(env, cfg.teleop, seed=teleop_seed)
    policy.reset(seed=teleop_seed + 2)
    share_rng = np.random.default_rng(teleop_seed + 3)
    proprio, actions, critical, keyframes, goals = [], [], [], [], []
    images: dict[str, list] = {cam: [] for cam in CAMERAS}
    left, operator_drives, was_critical, operator_steps = 0, False, False, 0
    while True:
        t = len(actions)
        operator = tel.act(obs)  # every step, so the operator's script follows the episode
        latched = bool(env.critical_latched)
        policy.execute_steps = cfg.execute_steps if latched else cfg.approach_execute_steps
        if left == 0 or (latched and not was_critical):  # a chunk boundary, or the handoff
            operator_drives = share_rng.random() < cfg.operator_share
            left = policy.execute_steps
            policy.reset()  # the learner plans a fresh chunk when it drives next
        was_critical = latched
        need_images = t % cfg.image_stride == 0 or (not operator_drives and policy.chunk is None)
        frame = env.render_cameras() if need_images else {}
        proprio.append(obs["proprio"])
        actions.append(tel.intended if cfg.label == "intended" else operator)
        goals.append(tel.goal_offsets())
        critical.append(info["critical_phase"])
        if t % cfg.image_stride == 0:
            keyframes.append(t)
            for cam in CAMERAS:
                images[cam].append(frame[cam])
        if operator_drives:
            executed = operator
            operator_steps += 1
        else:
            executed = policy.act({**obs, **frame})
        left -= 1
        obs, _, terminated, truncated, info = env.step(np.asarray(executed, np.float32))
        if terminated or truncated:
            break
    handed_over = bool(env.critical_latched)
    frames = EpisodeData(task=env.task_name, instruction=env.instruction, setting=env.setting,
                         proprio=np.stack(proprio), action=np.stack(actions).astype(np.float32),
                         critical=np.array(critical, bool), images={c: np.stack(v) for c, v in images.items()},
                         success=bool(info["success"]),
                         image_frames=None if cfg.image_stride == 1 else np.array(keyframes, np.int64),
                         goal=np.stack(goals).astype(np.float32))
    result = EpisodeResult(task=env.task_name, setting=env.setting, env_seed=env_seed, teleop_seed=teleop_seed,
                           steps=info["step"], success=bool(info["success"]), failure=bool(info["failure"]),
                           truncated=bool(truncated), critical_steps=tel.stats.critical_steps,
                           retreats=tel.stats.retreats, pauses=tel.stats.pauses, dt=env.dt, frames=frames,
                           failure_reason=info.get("failure_reason"))
    return result, {"operator_steps": operator_steps, "handed_over": handed_over}


_WORKER: dict = {}


def _init_worker(vla_path: str, cfg: RelabelConfig) -> None:
    import torch

    from rlt.vla.checkpoint import load_vla
    from rlt.vla.policy import VLAPolicy

    torch.set_num_threads(1)
    vla = load_vla(vla_path, device="cpu")
    _WORKER.update(vla=vla, cfg=cfg, envs={},
                   policy=VLAPolicy(vla, execute_steps=cfg.execute_steps, noise_scale=cfg.noise_scale))


def _job(args) -> tuple[EpisodeResult, dict]:
    import torch

    task, setting, env_seed, teleop_seed = args
    key = (task, setting)
    if key not in _WORKER["envs"]:
        _WORKER["envs"][key] = make_env(task, setting, image_size=_WORKER["vla"].config.image_size, render=False)
    env = _WORKER["envs"][key]
    _WORKER["policy"].instruction = env.instruction
    with torch.no_grad():
        return run_relabelled_episode(env, _WORKER["policy"], _WORKER["cfg"], env_seed, teleop_seed)


def relabel_rollouts(vla_path: Path | str, task: str, cfg: RelabelConfig, out_dir: Path | str,
                     progress: Callable[[EpisodeResult], None] | None = None) -> dict:
    """Roll out the VLA at `vla_path` on `task`, relabel every frame with the operator, and write the
    episodes to `out_dir` (the corpus layout, atomically); returns the report per setting."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known: {list(TASKS)}")
    if not Path(vla_path).is_file():
        raise FileNotFoundError(f"no VLA checkpoint at {vla_path}")
    from rlt.vla.checkpoint import load_vla

    t0 = time.perf_counter()
    model = load_vla(vla_path, device="cpu").config
    if max(cfg.execute_steps, cfg.approach_execute_steps) > model.chunk_size:
        raise ValueError(f"execute_steps {cfg.execute_steps} / approach_execute_steps {cfg.approach_execute_steps}: "
                         f"the VLA at {vla_path} plans chunks of {model.chunk_size}")
    image_size = model.image_size
    env = make_env(task, "critical", render=False)
    report: dict = {"task": task, "vla": str(vla_path), "config": to_dict(cfg), "settings": {}}
    writer = None
    pool = None
    try:
        if cfg.workers > 1:
            pool = mp.get_context("spawn").Pool(cfg.workers, _init_worker, (str(vla_path), cfg))
        else:
            _init_worker(str(vla_path), cfg)
        writer = DatasetWriter(out_dir, task, env.instruction, fps=1.0 / env.dt, image_size=image_size)
        for setting in SETTINGS:
            jobs = [(task, setting, e, t) for e, t in episode_seeds(cfg.seed, task, setting, "relabel",
                                                                     cfg.episodes(setting))]
            results = []
            # in seed order, written as they come: an episode's images are tens of MB
            for r, extra in (pool.imap(_job, jobs, chunksize=1) if pool is not None else map(_job, jobs)):
                writer.add(r.frames, **r.summary(), failure_reason=r.failure_reason, **extra)
                r.frames = None
                results.append((r, extra))
                if progress:
                    progress(r)
            n = len(results)
            report["settings"][setting] = {
                "episodes": n,
                "success_rate": round(sum(r.success for r, _ in results) / n, 4) if n else None,
                "handed_over": sum(x["handed_over"] for _, x in results),
                "outcomes": dict(Counter(r.failure_reason or ("success" if r.success else "timeout")
                                         for r, _ in results)),
                "frames": sum(r.steps for r, _ in results),
                "operator_steps": sum(x["operator_steps"] for _, x in results)}
        writer.close(seed=cfg.seed, kind="relabel", vla=str(vla_path), relabel=to_dict(cfg))
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        env.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        _WORKER.clear()
    report["wall_seconds"] = round(time.perf_counter() - t0, 1)
    return report
