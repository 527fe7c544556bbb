"""Corrective data from the VLA's own rollouts (DAgger, Ross et al. 2011) for the pretraining corpus.

The operator corpus (rlt/data/corpus.py) covers the operator's own path, and DART bursts around
it did not cover what a learner does wrong (docs/findings.md). Here the *VLA* drives, at the base's
own cadence (`PhaseCadence`: every `approach_execute_steps` until the critical-phase detector
fires, a fresh chunk there, then every `execute_steps`), and the reactive operator labels what it
visits. Two ways (`mode`):
- "takeover" (HG-DAgger, Kelly et al. 2019): a first pass finds where the learner's episode ends
  (a failure, the handoff or the time limit); then, `takeovers` times per seed, its actions are
  replayed up to a step drawn in the `takeover_window` steps before that end, and the operator
  takes over from there. The operator's own continuation is recorded (cameras on its
  first `record_steps` frames, actions `chunk_size` further), so every chunk label is a plan the
  operator carried out from a state the learner led it to: recoveries from the learner's misses.
- "relabel" (the textbook DAgger label): the operator runs beside the learner every step and
  labels each visited state with its one-step action (`Teleoperator.intended`); with
  `operator_share` > 0 it drives some chunks instead (DAgger's beta). A chunk label is then the
  operator's one-step actions along the learner's path, which is not a plan anyone executed: on
  Ethernet it made the VLA hover without closing (docs/findings.md, 2026-12-21).

Episodes end as the env ends them. Seeds come from the "relabel" stream of `episode_seeds`
(disjoint from the demos', the corpus' and evaluation's). This is part of the pretraining data
(the stand-in for pi0.6's broad data), separate from the DAgger *baseline*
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


MODES = ("takeover", "relabel")


@dataclass(frozen=True)
class RelabelConfig:
    """How many learner rollouts to relabel, and how the learner and the operator share them."""

    seed: int = 0
    mode: str = "takeover"  # "takeover" (the operator's continuation from learner states) or "relabel"
    episodes_critical: int = 0  # seeds per task, from the critical-phase reset
    episodes_full: int = 100  # seeds per task, from the home pose
    takeovers: int = 3  # takeover: takeover points per seed
    takeover_window: int = 60  # takeover: steps before the learner's end the takeover is drawn in
    record_steps: int = 100  # takeover: operator frames with cameras after the takeover
    chunk_size: int = 50  # takeover: actions recorded past the last camera frame (the VLA's H)
    operator_share: float = 0.0  # relabel: chance that the operator drives a chunk (DAgger's beta)
    execute_steps: int = 10  # the learner's cadence once the critical-phase detector fired (RLT's C)
    approach_execute_steps: int = 5  # its cadence before (eval_base.approach_execute_steps)
    image_stride: int = 2  # cameras stored on every this-many-th frame
    label: str = "intended"  # the operator's action recorded: "intended" or "executed"
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    noise_scale: float = 1.0  # the learner's flow-noise temperature (VLAPolicy)
    workers: int = 1  # processes; each episode is seeded on its own and written in seed order

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {self.mode!r}")
        for k in ("takeovers", "takeover_window", "record_steps", "chunk_size"):
            if getattr(self, k) < 1:
                raise ValueError(f"{k} must be >= 1, got {getattr(self, k)}")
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


def learner_end(env: BimanualEnv, actor, env_seed: int, seed: int) -> tuple[list[np.ndarray], str]:
    """The actions the learner `actor` takes from `env.reset(seed=env_seed)` (its flow noise seeded
    by `seed`) until its episode ends or, from a reset before the critical phase, the critical-phase
    detector fires (the handoff); and how it ended ("handoff", "success", "timeout" or the
    failure's name)."""
    obs, info = env.reset(seed=env_seed)
    actor.reset(seed)
    before = not env.critical_latched
    actions = []
    while True:
        actions.append(actor.act(obs))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if before and env.critical_latched and not terminated:
            return actions, "handoff"
        if terminated or truncated:
            return actions, "success" if info["success"] else (info.get("failure_reason") or "timeout")


def run_takeover(env: BimanualEnv, learner_actions: list[np.ndarray], cfg: RelabelConfig, env_seed: int,
                 teleop_seed: int) -> EpisodeResult:
    """Replay the learner's actions (`learner_end`'s; the simulation is deterministic, so no VLA call
    or render is repeated) from `env.reset(seed=env_seed)`, then let the operator drive; returns the
    operator's continuation as an episode (its frames from the takeover: cameras on the first
    `record_steps`, actions up to `chunk_size` - 1 further)."""
    obs, info = env.reset(seed=env_seed)
    tel = make_teleop(env, cfg.teleop, seed=teleop_seed)
    for action in learner_actions:  # the operator watches (its script follows the episode), the learner drives
        tel.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            raise RuntimeError(f"seed {env_seed}: the learner's replay ended before step {len(learner_actions)}: "
                               "the simulation is not deterministic")
    stats0 = (tel.stats.critical_steps, tel.stats.retreats, tel.stats.pauses)
    proprio, actions, critical, keyframes, goals = [], [], [], [], []
    images: dict[str, list] = {cam: [] for cam in CAMERAS}
    truncated = False
    while len(actions) < cfg.record_steps + cfg.chunk_size - 1:
        k = len(actions)
        action = tel.act(obs)
        proprio.append(obs["proprio"])
        actions.append(tel.intended if cfg.label == "intended" else action)
        goals.append(tel.goal_offsets())
        critical.append(info["critical_phase"])
        if k % cfg.image_stride == 0 and k < cfg.record_steps:
            keyframes.append(k)
            frame = env.render_cameras()
            for cam in CAMERAS:
                images[cam].append(frame[cam])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    frames = EpisodeData(task=env.task_name, instruction=env.instruction, setting=env.setting,
                         proprio=np.stack(proprio), action=np.stack(actions).astype(np.float32),
                         critical=np.array(critical, bool), images={c: np.stack(v) for c, v in images.items()},
                         success=bool(info["success"]), image_frames=np.array(keyframes, np.int64),
                         goal=np.stack(goals).astype(np.float32))
    return EpisodeResult(task=env.task_name, setting=env.setting, env_seed=env_seed, teleop_seed=teleop_seed,
                         steps=len(actions), success=bool(info["success"]), failure=bool(info["failure"]),
                         truncated=bool(truncated), critical_steps=tel.stats.critical_steps - stats0[0],
                         retreats=tel.stats.retreats - stats0[1], pauses=tel.stats.pauses - stats0[2], dt=env.dt,
                         frames=frames, failure_reason=info.get("failure_reason"))


def takeover_points(cfg: RelabelConfig, end: int, teleop_seed: int) -> list[int]:
    """`cfg.takeovers` steps drawn uniformly in the `takeover_window` steps before the learner's end."""
    rng = np.random.default_rng(teleop_seed + 3)
    return sorted(max(0, end - int(rng.integers(1, cfg.takeover_window + 1))) for _ in range(cfg.takeovers))


def run_takeovers(env: BimanualEnv, actor, cfg: RelabelConfig, env_seed: int,
                  teleop_seed: int) -> list[tuple[EpisodeResult, dict]]:
    """Every takeover of one seed: [(the operator's continuation, {"takeover_at", "learner_end",
    "learner_outcome"})]."""
    actions, outcome = learner_end(env, actor, env_seed, teleop_seed + 2)
    return [(run_takeover(env, actions[:at], cfg, env_seed, teleop_seed),
             {"takeover_at": at, "learner_end": len(actions), "learner_outcome": outcome})
            for at in takeover_points(cfg, len(actions), teleop_seed)]


_WORKER: dict = {}


def _init_worker(vla_path: str, cfg: RelabelConfig) -> None:
    import torch

    from rlt.vla.checkpoint import load_vla
    from rlt.vla.policy import VLAPolicy

    torch.set_num_threads(1)
    vla = load_vla(vla_path, device="cpu")
    _WORKER.update(vla=vla, cfg=cfg, envs={},
                   policy=VLAPolicy(vla, execute_steps=cfg.execute_steps, noise_scale=cfg.noise_scale))


def _job(args) -> list[tuple[EpisodeResult, dict]]:
    import torch

    from rlt.eval.vla_eval import PhaseCadence, RenderOnReplan

    task, setting, env_seed, teleop_seed = args
    key = (task, setting)
    if key not in _WORKER["envs"]:
        _WORKER["envs"][key] = make_env(task, setting, image_size=_WORKER["vla"].config.image_size, render=False)
    env, policy, cfg = _WORKER["envs"][key], _WORKER["policy"], _WORKER["cfg"]
    policy.instruction = env.instruction
    with torch.no_grad():
        if cfg.mode == "relabel":
            return [run_relabelled_episode(env, policy, cfg, env_seed, teleop_seed)]
        policy.execute_steps = cfg.execute_steps  # PhaseCadence's critical-phase cadence
        actor = PhaseCadence(RenderOnReplan(policy, env), policy, env, cfg.approach_execute_steps)
        return run_takeovers(env, actor, cfg, env_seed, teleop_seed)


def relabel_rollouts(vla_path: Path | str, task: str, cfg: RelabelConfig, out_dir: Path | str,
                     progress: Callable[[EpisodeResult], None] | None = None) -> dict:
    """Roll out the VLA at `vla_path` on `task`, have the operator correct it (`cfg.mode`: take over
    from its states, or label every state it visits), and write the episodes to `out_dir` (the
    corpus layout, atomically); returns the report per setting."""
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
            results, learner = [], []
            # in seed order, written as they come: an episode's images are tens of MB
            for seed_results in (pool.imap(_job, jobs, chunksize=1) if pool is not None else map(_job, jobs)):
                if cfg.mode == "takeover" and seed_results:
                    learner.append(seed_results[0][1]["learner_outcome"])
                for r, extra in seed_results:
                    writer.add(r.frames, **r.summary(), failure_reason=r.failure_reason, **extra)
                    r.frames = None
                    results.append((r, extra))
                    if progress:
                        progress(r)
            n = len(results)
            rep = {"seeds": len(jobs), "episodes": n, "frames": sum(r.steps for r, _ in results),
                   # "cut": a takeover's recording ended before the episode did
                   "outcomes": dict(Counter(r.failure_reason or ("success" if r.success else
                                                                 "timeout" if r.truncated else "cut")
                                            for r, _ in results))}
            if cfg.mode == "relabel":
                rep.update(handed_over=sum(x["handed_over"] for _, x in results),
                           operator_steps=sum(x["operator_steps"] for _, x in results))
            else:  # the learner's own ends (one per seed) and where the operator took over
                rep.update(learner_outcomes=dict(Counter(learner)),
                           median_takeover_at=float(np.median([x["takeover_at"] for _, x in results])) if n else None)
            report["settings"][setting] = rep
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
