"""Teleoperated episodes: demonstrations for the VLA and the teleoperator's own statistics.

`generate_demos(task, config, out_dir)` does two things per setting ("critical", "full"):
1. *stats* episodes, run without rendering (fast): the teleoperator's success rate, speed
   (critical-phase seconds) and hesitation (retreats, pauses) -- the "human teleop" baseline
   of the paper's speed comparison;
2. *demo* episodes, rendered with all three cameras and saved in the LeRobot-like layout of
   `rlt.data.demos`. Only successful episodes are kept as demonstrations (as a human operator
   would discard a botched take); the discarded count is recorded.
Stats and demo episodes draw their seeds from disjoint streams derived from one base seed,
so the statistics are measured on episodes the VLA never sees.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from rlt.config import to_dict
from rlt.data.demos import DatasetWriter, EpisodeData
from rlt.envs.base import CAMERAS, SETTINGS, BimanualEnv
from rlt.envs.registry import TASKS, env_class, make_env, make_teleop
from rlt.envs.teleop import TeleopConfig

LABELS = ("intended", "executed")  # which of the operator's actions a recorded frame holds
PURPOSES = ("stats", "demos", "corpus", "perception", "relabel", "grasp_views", "mouth_views")  # appended only: an index seeds a stream


def check_recording_config(cfg, counts: tuple[str, ...]) -> None:
    """The checks DemosConfig and the corpus' CorpusConfig share (label, tasks, counts, workers, size)."""
    if cfg.label not in LABELS:
        raise ValueError(f"label must be one of {list(LABELS)}, got {cfg.label!r}")
    unknown = [t for t in cfg.tasks if t not in TASKS]
    if unknown:
        raise ValueError(f"tasks: unknown task(s) {unknown}; known: {list(TASKS)}")
    for k in counts:
        if getattr(cfg, k) < 0:
            raise ValueError(f"{k} must be >= 0, got {getattr(cfg, k)}")
    if cfg.workers < 1:
        raise ValueError(f"workers must be >= 1, got {cfg.workers}")
    if not 16 <= cfg.image_size <= 512:
        raise ValueError(f"image_size must be in [16, 512], got {cfg.image_size}")


@dataclass(frozen=True)
class DemosConfig:
    """`generate_demos` section of params.yaml."""

    tasks: tuple[str, ...] = tuple(TASKS)  # tasks the stage runs for (dvc.yaml foreach)
    seed: int = 0  # base seed; every episode's seeds derive from it
    image_size: int = 64  # square RGB images per camera in saved demos
    episodes_critical: int = 40  # successful demos to save from the critical-phase reset
    episodes_full: int = 10  # successful demos to save from the full-task (home) reset
    stats_episodes: int = 50  # teleop-statistics episodes per setting (not rendered, not saved)
    max_attempts_factor: float = 3.0  # give up after this many x the requested demo episodes
    workers: int = 2  # episode processes (rendering dominates: two cores halve the wall time)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)  # overrides of the operator's defaults
    # recorded action: "intended" (the operator's motion before its hand's noise; cloned better,
    # docs/findings.md "The ceiling of behaviour cloning") or "executed" (what the hand did)
    label: str = "intended"

    def __post_init__(self):
        check_recording_config(self, ("episodes_critical", "episodes_full", "stats_episodes"))
        if self.max_attempts_factor < 1.0:
            raise ValueError(f"max_attempts_factor must be >= 1, got {self.max_attempts_factor}")

    def demo_episodes(self, setting: str) -> int:
        return self.episodes_critical if setting == "critical" else self.episodes_full


@dataclass
class EpisodeResult:
    """One teleop episode: outcome, operator statistics and (if recorded) its frames."""

    task: str
    setting: str
    env_seed: int
    teleop_seed: int
    steps: int
    success: bool
    failure: bool
    truncated: bool
    critical_steps: int
    retreats: int
    pauses: int
    dt: float
    frames: EpisodeData | None = None
    failure_reason: str | None = None

    @property
    def seconds(self) -> float:
        return self.steps * self.dt

    @property
    def critical_seconds(self) -> float:
        return self.critical_steps * self.dt

    def summary(self) -> dict:
        """The per-episode line of meta/episodes.jsonl (beyond episode/length/success/setting)."""
        return {"seed": self.env_seed, "teleop_seed": self.teleop_seed, "seconds": round(self.seconds, 4),
                "critical_seconds": round(self.critical_seconds, 4), "retreats": self.retreats,
                "pauses": self.pauses, "failure": self.failure, "truncated": self.truncated}


def episode_seeds(base_seed: int, task: str, setting: str, purpose: str, n: int) -> list[tuple[int, int]]:
    """`n` (env_seed, teleop_seed) pairs for one (task, setting, purpose) stream.

    Derived with numpy's SeedSequence from (base seed, task, setting, purpose, index): streams
    for different purposes (stats vs demos), settings or tasks never share seeds by construction
    of the entropy, and a stream's prefix does not change when `n` grows.
    """
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {PURPOSES}, got {purpose!r}")
    key = [base_seed, zlib.crc32(task.encode()), SETTINGS.index(setting), PURPOSES.index(purpose)]
    out = []
    for i in range(n):
        s = np.random.SeedSequence(key + [i]).generate_state(2)
        out.append((int(s[0] & 0x7FFFFFFF), int(s[1] & 0x7FFFFFFF)))
    return out


@dataclass(frozen=True)
class DartConfig:
    """DART (Laskey et al., 2017): noise injected into the *executed* action while the operator's
    own action is what gets recorded. The reactive operator then corrects from states off its own
    path, so the data holds recoveries from the kind of drift a learner makes. The noise comes in
    bursts (a drift for `burst_seconds`, then none until the next): constant noise as large as a
    learner's drift keeps the operator from ever finishing the fine alignment. Off (0) for the task
    demos; the pretraining corpus uses it."""

    noise_std: float = 0.0  # std of the perturbation within a burst, normalized action units (0 = off)
    tau: float = 0.1  # seconds: correlation time (an OU process: a drift, not white jitter)
    burst_rate: float = 0.5  # bursts started per second (Poisson)
    burst_seconds: float = 0.3  # length of a burst
    contact_scale: float = 0.5  # multiplier once in the critical phase (a person steadies near contact)

    def __post_init__(self):
        for k in ("noise_std", "tau", "burst_rate", "burst_seconds", "contact_scale"):
            if getattr(self, k) < 0:
                raise ValueError(f"dart.{k} must be >= 0, got {getattr(self, k)}")


class Perturbation:
    """The burst perturbation of one episode (motion dims only; the grippers are never perturbed)."""

    def __init__(self, cfg: DartConfig, dt: float, seed: int):
        self.cfg, self.rng, self.dt = cfg, np.random.default_rng(seed), dt
        self.decay = float(np.exp(-dt / max(cfg.tau, 1e-6)))
        self.state = np.zeros(14)
        self.left = 0  # steps left in the current burst
        self.mask = np.ones(14)
        self.mask[[6, 13]] = 0.0

    def __call__(self, critical: bool) -> np.ndarray:
        cfg, d = self.cfg, self.decay
        if self.left == 0 and self.rng.random() < cfg.burst_rate * self.dt:
            self.left = max(1, round(cfg.burst_seconds / self.dt))
            self.state = self.rng.standard_normal(14)
        if self.left == 0:
            return np.zeros(14)
        self.left -= 1
        self.state = d * self.state + np.sqrt(1 - d * d) * self.rng.standard_normal(14)
        return cfg.noise_std * (cfg.contact_scale if critical else 1.0) * self.state * self.mask


def run_teleop_episode(env: BimanualEnv, teleop_config: TeleopConfig, env_seed: int, teleop_seed: int,
                       record: bool = False, dart: DartConfig | None = None, image_stride: int = 1,
                       label: str = "executed") -> EpisodeResult:
    """Run the scripted operator from `env.reset(seed=env_seed)` until success, failure or timeout.

    With `record`, keep every frame (observation at t, the operator's action from it and its goal
    offsets, `Teleoperator.goal_offsets`) and the
    cameras every `image_stride`-th frame (stride 1: the env must render; above 1 it may run
    unrendered, and the cameras are rendered just at those frames). With `dart` the executed
    action is the operator's plus a perturbation (seeded from `teleop_seed`); the recorded one is
    the operator's. `label` says which of the operator's actions is recorded: "intended", the
    motion it means (Teleoperator.intended: before its hand's white noise and drift), or
    "executed", what its hand did. Either way the env executes the noisy one.
    """
    if label not in LABELS:
        raise ValueError(f"label must be one of {LABELS}, got {label!r}")
    if image_stride < 1:
        raise ValueError(f"image_stride must be >= 1, got {image_stride}")
    obs, info = env.reset(seed=env_seed)
    tel = make_teleop(env, teleop_config, seed=teleop_seed)
    perturb = Perturbation(dart, env.dt, teleop_seed + 1) if dart is not None and dart.noise_std > 0 else None
    proprio, actions, critical, keyframes, goals = [], [], [], [], []
    images: dict[str, list] = {cam: [] for cam in CAMERAS}
    while True:
        action = tel.act(obs)
        if record:
            t = len(actions)
            proprio.append(obs["proprio"])
            actions.append(tel.intended if label == "intended" else action)
            goals.append(tel.goal_offsets())
            critical.append(info["critical_phase"])
            if t % image_stride == 0:
                keyframes.append(t)
                frame = obs if CAMERAS[0] in obs else env.render_cameras()
                for cam in CAMERAS:
                    images[cam].append(frame[cam])
        executed = action if perturb is None else np.clip(action + perturb(info["critical_phase"]), -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(executed.astype(np.float32))
        if terminated or truncated:
            break
    frames = None
    if record:
        frames = EpisodeData(task=env.task_name, instruction=env.instruction, setting=env.setting,
                             proprio=np.stack(proprio), action=np.stack(actions).astype(np.float32),
                             critical=np.array(critical, bool), images={c: np.stack(v) for c, v in images.items()},
                             success=bool(info["success"]),
                             image_frames=None if image_stride == 1 else np.array(keyframes, np.int64),
                             goal=np.stack(goals).astype(np.float32))
    return EpisodeResult(task=env.task_name, setting=env.setting, env_seed=env_seed, teleop_seed=teleop_seed,
                         steps=info["step"], success=bool(info["success"]), failure=bool(info["failure"]),
                         truncated=bool(truncated), critical_steps=tel.stats.critical_steps,
                         retreats=tel.stats.retreats, pauses=tel.stats.pauses, dt=env.dt, frames=frames,
                         failure_reason=info.get("failure_reason"))


_WORKER_ENVS: dict[tuple, BimanualEnv] = {}


def _episode_job(args) -> EpisodeResult:
    """One teleop episode in a worker process (envs are built once per process and reused)."""
    task, setting, image_size, render, teleop_config, env_seed, teleop_seed, record, dart, image_stride, label = args
    key = (task, setting, image_size, render)
    if key not in _WORKER_ENVS:
        _WORKER_ENVS[key] = make_env(task, setting, image_size=image_size, render=render)
    return run_teleop_episode(_WORKER_ENVS[key], teleop_config, env_seed, teleop_seed, record=record,
                              dart=dart, image_stride=image_stride, label=label)


class EpisodeRunner:
    """Runs batches of seeded episodes, in order, on `workers` processes (or inline for 1).

    Results come back in seed order whatever the worker count, so outputs are identical for
    any `workers` value.
    """

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None

    def run(self, jobs: list[tuple]) -> list[EpisodeResult]:
        if self._pool is None:
            return [_episode_job(j) for j in jobs]
        return self._pool.map(_episode_job, jobs, chunksize=1)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
        _WORKER_ENVS.clear()


def teleop_statistics(results: list[EpisodeResult]) -> dict:
    """Success rate and speed/hesitation statistics of a list of teleop episodes.

    Speeds (seconds) are over successful episodes: the time a successful operator takes.
    """
    n = len(results)
    ok = [r for r in results if r.success]

    def stat(fn, xs):
        return round(float(fn(xs)), 4) if len(xs) else None

    return {
        "episodes": n,
        "successes": len(ok),
        "success_rate": round(len(ok) / n, 4) if n else None,
        "failures": sum(r.failure for r in results),
        "timeouts": sum(r.truncated for r in results),
        "median_critical_seconds": stat(np.median, [r.critical_seconds for r in ok]),
        "mean_critical_seconds": stat(np.mean, [r.critical_seconds for r in ok]),
        "median_episode_seconds": stat(np.median, [r.seconds for r in ok]),
        "mean_retreats": stat(np.mean, [r.retreats for r in results]),
        "median_retreats": stat(np.median, [r.retreats for r in results]),
        "mean_pauses": stat(np.mean, [r.pauses for r in results]),
    }


def generate_demos(task: str, config: DemosConfig, out_dir: Path | str,
                   progress: Callable[[str, EpisodeResult], None] | None = None) -> dict:
    """Teleop statistics and successful demonstrations for `task`; writes the dataset to `out_dir`.

    Returns the report (per setting: teleop statistics over the stats episodes and demo counts).
    `progress(kind, result)` is called after every episode (kind: "stats" or "demos").
    """
    t0 = time.perf_counter()
    report: dict = {"task": task, "seed": config.seed, "settings": {}}
    runner = EpisodeRunner(config.workers)
    writer = None
    try:
        for setting in SETTINGS:
            # Statistics: unrendered (~0.5 ms/step), so cheap.
            seeds = episode_seeds(config.seed, task, setting, "stats", config.stats_episodes)
            results = runner.run([(task, setting, config.image_size, False, config.teleop, e, t, False, None, 1,
                                   "executed") for e, t in seeds])
            if progress:
                for r in results:
                    progress("stats", r)
            env = env_class(task)(setting=setting, render=False)
            report["instruction"] = env.instruction
            report["settings"][setting] = {"time_limit_seconds": env.time_limit_steps * env.dt,
                                           **teleop_statistics(results)}
            if writer is None:
                writer = DatasetWriter(out_dir, task, env.instruction, fps=1.0 / env.dt, image_size=config.image_size)
            env.close()

        for setting in SETTINGS:
            want = config.demo_episodes(setting)
            saved = attempts = frames = 0
            seeds = episode_seeds(config.seed, task, setting, "demos", int(np.ceil(want * config.max_attempts_factor)))
            # Batches of `workers` episodes in seed order; the first `want` successes are kept,
            # so the saved demos do not depend on the worker count.
            for i in range(0, len(seeds), config.workers):
                if saved >= want:
                    break
                batch = [(task, setting, config.image_size, True, config.teleop, e, t, True, None, 1, config.label)
                         for e, t in seeds[i:i + config.workers]]
                for r in runner.run(batch):
                    if saved >= want:
                        break
                    attempts += 1
                    if r.success:  # a botched take is discarded, as a human operator would
                        writer.add(r.frames, **r.summary())
                        saved += 1
                        frames += r.steps
                    if progress:
                        progress("demos", r)
            if saved < want:
                warnings.warn(f"{task}/{setting}: only {saved} of {want} demos succeeded in {attempts} attempts")
            report["settings"][setting].update(
                {"demos_requested": want, "demos_saved": saved, "demos_discarded": attempts - saved,
                 "demo_frames": frames, "demo_success_rate": round(saved / attempts, 4) if attempts else None})
        report["demo_episodes"] = len(writer.episodes)
        report["demo_frames"] = writer.total_frames
        writer.close(seed=config.seed, teleop=to_dict(config.teleop), label=config.label,
                     discarded_episodes={s: report["settings"][s]["demos_discarded"] for s in SETTINGS})
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        runner.close()
    report["wall_seconds"] = round(time.perf_counter() - t0, 2)
    return report


def aggregate_reports(reports: dict[str, dict]) -> dict:
    """All tasks' teleop reports in one metrics document (task -> setting -> statistics)."""
    keys = ("success_rate", "median_critical_seconds", "mean_retreats", "median_retreats", "episodes",
            "demos_saved", "demos_discarded")
    out = {"tasks": {}}
    for task, rep in sorted(reports.items()):
        out["tasks"][task] = {s: {k: v.get(k) for k in keys} for s, v in rep["settings"].items()}
        out["tasks"][task]["demo_frames"] = rep.get("demo_frames")
        out["tasks"][task]["wall_seconds"] = rep.get("wall_seconds")
    return out
