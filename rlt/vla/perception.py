"""Perception pretraining: teach the VLA's backbone to read the task geometry from its cameras.

pi0.6's backbone starts from a vision-language model whose pretraining includes spatial grounding
(where things are, how they are oriented); ours starts from nothing, and behaviour cloning alone did
not make it read the Ethernet port's yaw from the cameras: every VLA rotated the plug from the hand's
pose (proprio) instead, and its goal head read the yaw on unseen resets no better than proprio did
(docs/findings.md, issue 18). The pixels do carry it: a small CNN trained for that target alone reads
it to under a degree. This stage is the stand-in for that grounding, in simulation, where labels are
free:

- **Views.** Many cheap reset renders per task (a reset and a render, no episode: ~10 ms each), from
  the critical-phase reset and the full-task one, on seeds of their own ("perception" stream of
  `episode_seeds`, disjoint from the demos', the corpus' and every evaluation's). With
  `rollout_steps` > 0 a share `rollout_share` of them is instead taken a uniformly drawn 1 to
  `rollout_steps` operator steps into the operator's episode from that reset (unrendered steps,
  ~2 ms each with the operator), so the views also cover the last millimetres above the connector,
  where the reset's views never go and where a policy's final alignment is decided; the rest stay
  at the reset, where the first and largest correction (the yaw) is read. On single-task Ethernet they did
  not help (docs/findings.md, 2026-12-21): the VLA's own goal loss already teaches the last
  millimetres. Off by default.
- **Grasp views** (`grasp_views` > 0). The operator's approach from the full-task reset, stopped
  once its hand is over the part and 15-50 mm above it, the hand (with its drive target) then moved
  sideways by up to `grasp_offset` along x and y: the views a learner that drifts off the part
  produces, which the operator's own data never shows (it is aligned there: its offsets near the
  grasp spread ~2 mm). A VLA trained on demos and corpus did not read that offset on its own
  rollouts (corr <= 0.15), while a backbone trained on such views reads it to ~1 mm
  (docs/findings.md, 2026-12-21). On seeds of their own ("grasp_views" stream). Off by default.
- **Labels.** The scripted operator's goal offsets at that state (`Teleoperator.goal_offsets`: where
  it commands each hand, relative to the hand's drive target, position and rotation), the same
  target as the VLA's auxiliary goal head (`VLA.goal_loss`).
- **Objective.** The backbone and the goal head, images and instruction only: proprio is held at its
  mean (a zero normalized token), so the geometry can only come from the cameras. No actions, no
  flow loss; the action expert is untouched.

The VLA's pretraining (`rlt.vla.train.pretrain`) then starts from these weights; with `keep_batch`
the views also stay in its goal loss (`view_batches`), so learning to act does not wash out what only
they teach. Nothing here sees
an action, a demonstration or an evaluation seed.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, Iterator, Mapping

import mujoco
import numpy as np
import torch
from tqdm.auto import tqdm

from rlt.data.collect import episode_seeds
from rlt.envs.base import CAMERAS
from rlt.envs.geometry import euler_to_quat
from rlt.envs.registry import TASKS, make_env, make_teleop
from rlt.utils import config_from_dict, set_seed
from rlt.vla.model import GOAL_CLIP, GOAL_SCALE, VLA
from rlt.vla.train import HistoryLogger, TrainConfig, clip_grad, lr_factor, param_groups, sample_indices


@dataclass
class PerceptionConfig:
    """`pretrain_vla.perception` in params.yaml: off while `steps` is 0."""

    resets_critical: int = 6000  # views per task from the critical-phase reset
    resets_full: int = 0  # views per task from the full-task (home) reset
    rollout_steps: int = 0  # views up to this many operator steps after their reset (0: at the reset)
    rollout_share: float = 0.5  # the share of views taken along the approach when rollout_steps > 0
    grasp_views: int = 0  # views per task just before a grasp, the hand moved sideways off the part
    grasp_offset: float = 0.015  # m: the largest sideways move of the hand in grasp views, along x and y
    # rad: the largest turn of the hand about the vertical in grasp views (0: not turned). Over the
    # part the operator's hand is already turned to it, so without a turn no view labels the yaw a
    # grasp must correct: a full-task VLA closed its jaws 13 deg off the plug's sides (median; the
    # operator 0.3) and missed the squaring limit in 1 of 20 (docs/findings.md, 2026-12-24).
    grasp_yaw: float = 0.0
    # views per step of the VLA's own training that keep the goal loss on these views while it
    # learns to act (`rlt.vla.train.pretrain(goal_batches=)`): the demos' goal labels hardly vary
    # where only these views do (at the grasp), so the action training can forget the reading.
    # 0 = off; needs the goal loss on (train.goal_weight > 0)
    keep_batch: int = 0
    # views per task just above the opening, the opening moved off the held part (`mouth_views`):
    # where the insertion is decided the demos' labels hardly vary (the operator is aligned by
    # then): perception on reset views alone read these views to 7 mm in y and 3 deg, with them
    # to 0.5 mm and 0.5 deg (docs/findings.md, 2026-12-21, evening). Only the tasks with an
    # opening have them (MOUTH_TASKS: Ethernet, charger).
    mouth_views: int = 0
    mouth_offset: float = 0.003  # m: the largest sideways move of the opening, along x and y
    mouth_yaw: float = 0.05  # rad: the largest turn of the opening about its axis
    steps: int = 0  # optimizer steps on the goal loss; 0 = no perception pretraining
    batch_size: int = 64
    lr: float = 1e-3  # peak AdamW lr (linear warmup, cosine to min_lr_ratio * lr)
    weight_decay: float = 1e-4
    warmup_frac: float = 0.05
    min_lr_ratio: float = 0.05
    seed: int = 0  # seeds the views' stream and the data order

    def __post_init__(self):
        for name in ("resets_critical", "resets_full", "rollout_steps", "grasp_views", "mouth_views", "keep_batch", "steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"PerceptionConfig.{name} must be an int >= 0, got {v!r}")
        if (self.steps > 0 or self.keep_batch > 0) and self.resets_critical + self.resets_full + self.grasp_views + self.mouth_views == 0:
            raise ValueError("PerceptionConfig: steps > 0 or keep_batch > 0 needs views "
                             "(resets_critical + resets_full + grasp_views + mouth_views > 0)")
        if not 0.0 < self.mouth_offset <= 0.01:
            raise ValueError(f"PerceptionConfig.mouth_offset must be in (0, 0.01] m, got {self.mouth_offset!r}")
        if not 0.0 <= self.mouth_yaw <= 0.3:
            raise ValueError(f"PerceptionConfig.mouth_yaw must be in [0, 0.3] rad, got {self.mouth_yaw!r}")
        if not 0.0 < self.grasp_offset <= 0.05:
            raise ValueError(f"PerceptionConfig.grasp_offset must be in (0, 0.05] m, got {self.grasp_offset!r}")
        if not 0.0 <= self.grasp_yaw <= 0.8:
            raise ValueError(f"PerceptionConfig.grasp_yaw must be in [0, 0.8] rad, got {self.grasp_yaw!r}")
        if not 0.0 <= self.rollout_share <= 1.0:
            raise ValueError(f"PerceptionConfig.rollout_share must be in [0, 1], got {self.rollout_share!r}")
        if not (isinstance(self.batch_size, int) and self.batch_size > 0):
            raise ValueError(f"PerceptionConfig.batch_size must be a positive int, got {self.batch_size!r}")
        if not self.lr > 0:
            raise ValueError(f"PerceptionConfig.lr must be > 0, got {self.lr!r}")
        for name in ("warmup_frac", "min_lr_ratio"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"PerceptionConfig.{name} must be in [0, 1), got {getattr(self, name)!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PerceptionConfig":
        return config_from_dict(cls, d)

    @property
    def enabled(self) -> bool:
        return self.steps > 0


def render_views(task: str, setting: str, n: int, image_size: int, seed: int = 0,
                 rollout_steps: int = 0, rollout_share: float = PerceptionConfig.rollout_share) -> dict[str, Any]:
    """`n` views of `task` in `setting`: {"images" uint8 (n, 3, S, S, 3), "goal" float32 (n, 12),
    "proprio" float32 (n, P), "instruction" str}, each at its reset or, with `rollout_steps`, with probability
    `rollout_share` a uniformly drawn 1 to `rollout_steps` operator steps after it (fewer where the
    episode ends first). Deterministic given the arguments."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known: {sorted(TASKS)}")
    env = make_env(task, setting, image_size=image_size, render=False)  # render only the view itself
    images = np.empty((n, len(CAMERAS), image_size, image_size, 3), np.uint8)
    goals = np.empty((n, 12), np.float32)
    proprio = np.empty((n, env.observation_space["proprio"].shape[0]), np.float32)
    try:
        for i, (env_seed, teleop_seed) in enumerate(episode_seeds(seed, task, setting, "perception", n)):
            obs, _ = env.reset(seed=env_seed)
            teleop = make_teleop(env, seed=teleop_seed)
            rng = np.random.default_rng(teleop_seed)
            k = int(rng.integers(1, rollout_steps + 1)) if rollout_steps and rng.random() < rollout_share else 0
            for _ in range(k):
                obs, _, terminated, truncated, _ = env.step(teleop.act(obs))
                if terminated or truncated:
                    break
            teleop.act(obs)  # its command here is the goal it servoes to
            goals[i] = teleop.goal_offsets()
            proprio[i] = env.proprio()
            frames = env.render_cameras()
            images[i] = np.stack([frames[c] for c in CAMERAS])
        instruction = env.instruction
    finally:
        env.close()
    return {"images": images, "goal": goals, "proprio": proprio, "instruction": instruction}


NEAR = 0.012  # m: sideways distance of the hand's grasp site from the part's that counts as "over it"
GRASP_HEIGHTS = (0.015, 0.05)  # m: grasp views stop this far above the part's grasp site (drawn per view)


def approach_until(env, tel, obs, side: str, body: str, height: float):
    """Let the operator `tel` drive until `side`'s grasp site is within NEAR of `body`'s sideways
    and less than `height` above it; returns that site offset, or None if it never gets there."""
    for _ in range(env.time_limit_steps):
        d = env.site_pos(f"{side}_grasp") - env.site_pos(f"{body}_grasp")
        if np.hypot(d[0], d[1]) < NEAR and d[2] < height:
            return d
        obs, _, terminated, truncated, _ = env.step(tel.act(obs))
        if terminated or truncated:
            return None
    return None


def views_after(env, seeds, n: int, place, what: str) -> dict[str, Any]:
    """`n` views of `env`, one per (env_seed, teleop_seed) of `seeds` for which `place(env, tel, obs,
    rng)` gets there (it drives the operator `tel` from the reset and moves something off its path;
    False if it never got there): the cameras, proprio and the operator's goal offsets in the moved
    state, its command there being the goal it would servo to. Raises (naming `what`) if `seeds` run
    out first."""
    images, goals, proprio = [], [], []
    for env_seed, teleop_seed in seeds:
        if len(goals) == n:
            break
        obs, _ = env.reset(seed=env_seed)
        tel = make_teleop(env, seed=teleop_seed)
        if not place(env, tel, obs, np.random.default_rng(teleop_seed)):
            continue
        mujoco.mj_forward(env.model, env.data)
        tel.act()
        frame = env.render_cameras()
        images.append(np.stack([frame[c] for c in CAMERAS]))
        goals.append(tel.goal_offsets())
        proprio.append(env.proprio())
    if len(goals) < n:
        raise RuntimeError(f"{what} in only {len(goals)} of the seeds, {n} asked")
    return {"images": np.stack(images), "goal": np.stack(goals).astype(np.float32),
            "proprio": np.stack(proprio).astype(np.float32), "instruction": env.instruction}


def grasp_views(env, seeds, n: int, max_offset: float = PerceptionConfig.grasp_offset,
                move: str = "hand", max_yaw: float = PerceptionConfig.grasp_yaw) -> dict[str, Any]:
    """`n` views of `env` (full-task setting) just before a grasp (`views_after`): the operator
    drives until its hand is over a graspable part and a height drawn in GRASP_HEIGHTS above it,
    then the hand and its drive target (`move` "hand": the part stays on its stand, so only the
    hand-part relation says where it is) or the part ("part") are moved sideways by up to
    `max_offset` along x and y, with `move` "hand" also turned by up to `max_yaw` about the
    vertical, and the operator's goal offsets there are the label."""
    if move not in ("hand", "part"):
        raise ValueError(f"move must be 'hand' or 'part', got {move!r}")

    def place(env, tel, obs, rng) -> bool:
        part = env.graspables[int(rng.integers(len(env.graspables)))]
        if approach_until(env, tel, obs, part.side, part.body, rng.uniform(*GRASP_HEIGHTS)) is None:
            return False
        shift = rng.uniform(-max_offset, max_offset, 2)
        if move == "hand":
            env.shift_hand(part.side, shift)
            if max_yaw > 0:  # drawn only then: the views without a turn stay what they were
                env.turn_hand(part.side, rng.uniform(-max_yaw, max_yaw))
        else:
            env.shift_body(part.body, shift)
        return True

    return views_after(env, seeds, n, place, "grasp_views: the operator got over the part")


def render_grasp_views(task: str, n: int, image_size: int, seed: int = 0,
                       max_offset: float = PerceptionConfig.grasp_offset,
                       max_yaw: float = PerceptionConfig.grasp_yaw) -> dict[str, Any]:
    """`n` grasp views of `task` (`grasp_views`, the hand moved) on the "grasp_views" seed stream.
    Deterministic given the arguments."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known: {sorted(TASKS)}")
    env = make_env(task, "full", image_size=image_size, render=False)
    try:  # the operator gets over the part in nearly every episode: 2n + 10 seeds leave a margin
        return grasp_views(env, episode_seeds(seed, task, "full", "grasp_views", 2 * n + 10), n, max_offset,
                           max_yaw=max_yaw)
    finally:
        env.close()


MOUTH_HEIGHTS = (0.001, 0.012)  # m: mouth views stop with the plug tip this far above the mouth (drawn per view)
# task -> (the opening's body, the env's attributes holding its xy and yaw, the part's height above
# the opening): the connector tasks, whose opening a mouth view moves (`move_opening`)
OPENINGS = {
    "ethernet": ("port", "port_xy", "port_yaw", lambda env: env.plug_tip_in_port()[2]),
    "charger": ("strip", "socket_xy", "socket_yaw", lambda env: env.prong_tips()[:, 2].max()),  # the higher prong's tip
}
MOUTH_TASKS = tuple(OPENINGS)  # tasks with mouth views


def move_opening(env, shift, turn: float) -> None:
    """Move the task's opening (Ethernet's port, the charger's socket strip) by `shift` (world x, y;
    m) and turn it by `turn` (rad) about its axis, the model and the env's own record of it (what
    the operator and task_state read) alike; call mujoco.mj_forward before reading or rendering.
    The next reset places it anew."""
    if env.task_name not in OPENINGS:
        raise ValueError(f"move_opening knows {MOUTH_TASKS}, not {env.task_name!r}")
    name, xy_attr, yaw_attr, _ = OPENINGS[env.task_name]
    body = env.model.body(name).id
    setattr(env, xy_attr, np.asarray(getattr(env, xy_attr), dtype=float) + np.asarray(shift, dtype=float))
    setattr(env, yaw_attr, float(getattr(env, yaw_attr) + turn))
    env.model.body_pos[body, :2] = getattr(env, xy_attr)
    env.model.body_quat[body] = euler_to_quat(0, 0, getattr(env, yaw_attr))


def mouth_views(env, seeds, n: int, max_offset: float = PerceptionConfig.mouth_offset,
                max_yaw: float = PerceptionConfig.mouth_yaw) -> dict[str, Any]:
    """`n` views of `env` (critical setting) just above the opening (`views_after`): the operator
    drives from the critical reset until the plug's tip (the charger's: both prongs') is a height
    drawn in MOUTH_HEIGHTS above the mouth (by then it is aligned: its funnel), then the opening is
    moved sideways by up to `max_offset` along x and y and turned by up to `max_yaw`
    (`move_opening`), and the operator's goal offsets there are the label: the millimetres that
    decide the insertion, which the demos' aligned approach never labels."""

    above = OPENINGS[env.task_name][3]

    def place(env, tel, obs, rng) -> bool:
        height = rng.uniform(*MOUTH_HEIGHTS)
        for _ in range(env.time_limit_steps):
            if above(env) < height:
                move_opening(env, rng.uniform(-max_offset, max_offset, 2), rng.uniform(-max_yaw, max_yaw))
                return True
            obs, _, terminated, truncated, _ = env.step(tel.act(obs))
            if terminated or truncated:
                return False
        return False

    return views_after(env, seeds, n, place, "mouth_views: the operator got above the mouth")


def render_mouth_views(task: str, n: int, image_size: int, seed: int = 0, max_offset: float = PerceptionConfig.mouth_offset,
                       max_yaw: float = PerceptionConfig.mouth_yaw) -> dict[str, Any]:
    """`n` mouth views of `task` (`mouth_views`) on the "mouth_views" seed stream. Deterministic
    given the arguments."""
    if task not in MOUTH_TASKS:
        raise ValueError(f"mouth views exist for {MOUTH_TASKS}, not {task!r}")
    env = make_env(task, "critical", image_size=image_size, render=False)
    try:
        return mouth_views(env, episode_seeds(seed, task, "critical", "mouth_views", 2 * n + 10), n, max_offset, max_yaw)
    finally:
        env.close()


def collect_views(tasks, cfg: PerceptionConfig, image_size: int, workers: int = 1) -> list[dict[str, Any]]:
    """Every task's views (one dict per task and kind of view: critical resets, full-task resets,
    grasp views, mouth views (tasks with an opening)), in that order. With `workers` > 1 the kinds
    render in as many processes at once (each kind is deterministic on its own, so the views are the
    same for any `workers`)."""
    jobs = [partial(render_views, task, setting, n, image_size, cfg.seed, cfg.rollout_steps, cfg.rollout_share)
            for task in tasks for setting, n in (("critical", cfg.resets_critical), ("full", cfg.resets_full)) if n > 0]
    if cfg.grasp_views:
        jobs += [partial(render_grasp_views, task, cfg.grasp_views, image_size, cfg.seed, cfg.grasp_offset,
                         cfg.grasp_yaw) for task in tasks]
    if cfg.mouth_views:  # the tasks with an opening (MOUTH_TASKS); the others have no mouth views
        jobs += [partial(render_mouth_views, task, cfg.mouth_views, image_size, cfg.seed, cfg.mouth_offset, cfg.mouth_yaw)
                 for task in tasks if task in MOUTH_TASKS]
    if workers <= 1 or len(jobs) <= 1:
        return [job() for job in jobs]
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        return pool.map(_call, jobs, chunksize=1)


def _call(job):
    return job()


def _batch(vla: VLA, views: list[dict[str, Any]], picks, own_proprio: bool = False) -> dict[str, Any]:
    """The VLA batch of views `picks` ((view, index) pairs), proprio at the VLA's mean: normalized,
    exactly zero, so only the cameras (and the instruction) say anything; with `own_proprio` the
    views' own (their "proprio"), as the VLA sees it when it acts."""
    proprio = (torch.from_numpy(np.stack([views[v]["proprio"][i] for v, i in picks])).float() if own_proprio
               else vla.proprio_mean.expand(len(picks), -1).clone())
    return {"images": torch.from_numpy(np.stack([views[v]["images"][i] for v, i in picks])),
            "proprio": proprio,
            "instruction": [views[v]["instruction"] for v, _ in picks],
            "goal": torch.from_numpy(np.stack([views[v]["goal"][i] for v, i in picks])),
            "goal_mask": torch.ones(len(picks), dtype=torch.bool)}


def _index(views: list[dict[str, Any]]) -> list[tuple[int, int]]:
    """Every (view set, view) pair of `views`: what the samplers draw from."""
    return [(v, i) for v, view in enumerate(views) for i in range(len(view["goal"]))]


def train_perception(vla: VLA, views: list[dict[str, Any]], cfg: PerceptionConfig, progress: bool = False) -> dict[str, list]:
    """Train `vla`'s backbone and goal head on the goal loss over `views`, proprio held at the VLA's
    mean (the cameras must carry the geometry). Returns history {"step", "lr", "goal_loss"}."""
    if not cfg.enabled:
        raise ValueError("train_perception: PerceptionConfig.steps is 0 (perception pretraining is off)")
    if not views:
        raise ValueError("train_perception needs views (collect_views)")
    set_seed(cfg.seed)
    # the schedule, data order and loss history of the VLA's own training loops
    loop = TrainConfig(steps=cfg.steps, batch_size=cfg.batch_size, lr=cfg.lr, weight_decay=cfg.weight_decay,
                       warmup_frac=cfg.warmup_frac, min_lr_ratio=cfg.min_lr_ratio, seed=cfg.seed, progress=progress)
    modules = torch.nn.ModuleList([vla.backbone, vla.goal_head])
    # proprio's projection only ever sees a zero input here: leave it out (AdamW would still decay it)
    opt = torch.optim.AdamW(param_groups(modules, cfg.lr, cfg.weight_decay, exclude=vla.backbone.proprio_proj.parameters()),
                            lr=cfg.lr)
    index = _index(views)
    log = HistoryLogger(loop, ("goal_loss",))
    bar = tqdm(range(cfg.steps), desc="perception", disable=not progress)
    vla.train()
    for step, idx in zip(bar, sample_indices(len(index), loop)):
        f = lr_factor(step, loop)
        for g in opt.param_groups:
            g["lr"] = g["peak_lr"] * f
        loss = vla.goal_loss(_batch(vla, views, [index[int(k)] for k in idx]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        clip_grad(modules, loop.grad_clip)
        opt.step()
        log.add(step, cfg.lr * f, bar, goal_loss=loss.item())
    return log.history


def view_batches(vla: VLA, views: list[dict[str, Any]], batch_size: int, seed: int = 0) -> Iterator[dict[str, Any]]:
    """Endless goal-loss batches of `batch_size` views drawn uniformly from `views` (seeded), proprio
    at the VLA's mean as in train_perception: `rlt.vla.train.pretrain(goal_batches=)`."""
    if not views or batch_size < 1:
        raise ValueError("view_batches needs views and batch_size >= 1")
    index = _index(views)
    rng = np.random.default_rng(seed)
    while True:
        yield _batch(vla, views, [index[int(k)] for k in rng.integers(len(index), size=batch_size)])


@torch.no_grad()
def read_goal(vla: VLA, batch: dict[str, Any]) -> torch.Tensor:
    """The goal head's (B, 12) reading of a VLA batch, in the labels' units (the head predicts them
    scaled by `goal_scale`)."""
    return vla.predict_goal(vla.embed(batch), vla._valid(batch)) / vla.goal_scale


@torch.no_grad()
def goal_predictions(vla: VLA, views: dict[str, Any], own_proprio: bool = False) -> np.ndarray:
    """The goal head's (n, 12) predictions on `views` (one task and setting), in the labels' units,
    with proprio held at the mean (as trained here) or, `own_proprio`, the views' own."""
    was = vla.training
    vla.eval()
    preds = []
    for s in range(0, len(views["goal"]), 128):
        preds.append(read_goal(vla, _batch(vla, [views], [(0, i) for i in range(s, min(s + 128, len(views["goal"])))],
                                           own_proprio)))
    vla.train(was)
    return torch.cat(preds).numpy()


RIGHT_X, RIGHT_Y, RIGHT_RZ = 6, 7, 11  # the right arm's x, y, rz among the 12 goal offsets


def goal_errors(vla: VLA, views: dict[str, Any]) -> dict[str, float]:
    """Median absolute error of the goal head on `views`, right arm: x / y in mm, rz in deg."""
    err = np.abs(goal_predictions(vla, views) - views["goal"])
    return {"x_mm": float(np.median(err[:, RIGHT_X]) * 1e3), "y_mm": float(np.median(err[:, RIGHT_Y]) * 1e3),
            "rz_deg": float(np.degrees(np.median(err[:, RIGHT_RZ])))}


GOAL_BINS = ((0.0, 0.01), (0.01, 0.02), (0.02, 0.05))  # m: distance of the right hand from its goal


def inside_clip(goal: np.ndarray) -> np.ndarray:
    """Which (n, 12) goal labels have the right hand's position inside the goal head's clip
    (GOAL_CLIP, 5 cm an axis): beyond it the head is not asked for the value."""
    return np.all(np.abs(goal[:, RIGHT_X:RIGHT_X + 3]) < GOAL_CLIP / GOAL_SCALE[0], axis=1)


def goal_reading(vla: VLA, views: dict[str, Any], bins=GOAL_BINS, own_proprio: bool = False) -> dict[str, dict]:
    """How well the goal head reads the right hand's sideways goal on `views`, per band of the
    label's distance `bins` ((lo, hi) m; views whose label is beyond the goal clip, 5 cm on an
    axis, are left out): views, median |error| x / y (mm), corr(prediction, label) x / y and the
    labels' y spread (mm). Correlation, not error alone, says whether the head reads the offset:
    a head that predicts a constant has a small error where the labels hardly vary. Proprio at the
    mean, or with `own_proprio` the views' own (what a VLA that acts sees)."""
    g, p = views["goal"], goal_predictions(vla, views, own_proprio)
    d = np.linalg.norm(g[:, RIGHT_X:RIGHT_X + 3], axis=1)
    inside = inside_clip(g)
    out = {}
    for lo, hi in bins:
        k = inside & (d >= lo) & (d < hi)
        if k.sum() < 3:
            continue
        row = {"views": int(k.sum())}
        for name, j in (("x", RIGHT_X), ("y", RIGHT_Y)):
            row[f"{name}_mm"] = round(1e3 * float(np.median(np.abs(p[k, j] - g[k, j]))), 1)
            row[f"corr_{name}"] = round(float(np.corrcoef(p[k, j], g[k, j])[0, 1]), 2)
        row["label_y_spread_mm"] = round(1e3 * float(g[k, RIGHT_Y].std()), 1)
        out[f"{lo * 1e3:.0f}-{hi * 1e3:.0f} mm"] = row
    return out


def run_perception(cfg: PerceptionConfig, model, tasks, out_path, held_out: int = 200, progress: bool = False,
                   views: list[dict[str, Any]] | None = None) -> dict:
    """Perception-pretrain a fresh VLA of config `model` on `tasks`' views and save it (a VLA
    checkpoint whose expert is untrained) to `out_path`; returns a report with the goal head's
    held-out errors (`held_out` critical views per task, drawn as the training views on another seed
    stream, and as many grasp views "TASK/grasp" and mouth views "TASK/mouth" when there are such
    views) before and after.
    `views` are `collect_views(tasks, cfg, model.image_size)` when the caller has them already."""
    from rlt.vla.checkpoint import save_vla  # checkpoint imports the model only; keep this module light

    if not cfg.enabled:
        raise ValueError("run_perception: PerceptionConfig.steps is 0 (perception pretraining is off)")
    t0 = time.perf_counter()
    views = collect_views(tasks, cfg, model.image_size) if views is None else views
    tests = {task: render_views(task, "critical", held_out, model.image_size, cfg.seed + 1, cfg.rollout_steps,
                                cfg.rollout_share) for task in tasks}
    if cfg.grasp_views:  # and as many grasp views, where the hand is off the part
        tests.update({f"{task}/grasp": render_grasp_views(task, held_out, model.image_size, cfg.seed + 1,
                                                          cfg.grasp_offset, cfg.grasp_yaw) for task in tasks})
    if cfg.mouth_views:  # and mouth views, the opening moved off the plug
        tests.update({f"{task}/mouth": render_mouth_views(task, held_out, model.image_size, cfg.seed + 1, cfg.mouth_offset,
                                                          cfg.mouth_yaw) for task in tasks})
    t_render = time.perf_counter() - t0
    set_seed(cfg.seed)
    vla = VLA(model)
    before = {task: goal_errors(vla, v) for task, v in tests.items()}
    history = train_perception(vla, views, cfg, progress=progress)
    after = {task: goal_errors(vla, v) for task, v in tests.items()}
    h = save_vla(vla, out_path, meta={"stage": "perception", "tasks": list(tasks)})
    return {"vla_hash": h, "tasks": list(tasks), "views": sum(len(v["goal"]) for v in views), "steps": cfg.steps,
            "goal_loss_final": history["goal_loss"][-1], "held_out_before": before, "held_out_after": after,
            "render_seconds": round(t_render, 1), "wall_seconds": round(time.perf_counter() - t0, 1)}


def load_perception(vla: VLA, path) -> None:
    """Copy a perception-pretrained backbone and goal head (run_perception's checkpoint) into `vla`;
    the architectures must match."""
    from rlt.vla.checkpoint import load_vla

    src = load_vla(path, device="cpu")
    for name in ("backbone", "goal_head"):
        try:
            getattr(vla, name).load_state_dict(getattr(src, name).state_dict())
        except RuntimeError as e:
            raise ValueError(f"{path}: its {name} does not match this VLA's config ({e})") from None
