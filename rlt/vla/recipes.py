"""The pretrain_vla stage's work as a library function: the base VLAs.

    pretrain_vla@generalist   all tasks' demos + corpus -> one base VLA   (multi-task, language-conditioned)
    pretrain_vla@<task>       that task's demos + corpus -> its own base VLA

`PretrainConfig.bases` says which are made: the generalist (pi0's recipe: one policy pretrained on
every task, each fine-tuned briefly) and/or one base per task (the single-task recipe: on Ethernet
a single-task base seated more plugs than the four-task generalist, at about a training run per
task; docs/findings.md, issue 18). A base's pretraining set is its tasks' demos plus, with `use_corpus`,
their pretraining corpus (rlt/data/corpus.py: many teleop episodes, pi0.6's broad data in
miniature); fine-tuning (rlt.rl_token.finetune) then starts each task from its own base when there
is one (`base_for`), else from the generalist, and sees that task's demos only.

It writes its checkpoint atomically and returns a small report dict (losses, sizes, timings) that
the stage saves under reports/vla/. Fine-tuning with the RL token (the finetune_vla stage) is
rlt.rl_token.finetune.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from rlt.utils import num_params, set_seed
from rlt.vla.checkpoint import save_vla
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes
from rlt.vla.model import VLA, VLAConfig
from rlt.vla.perception import MOUTH_TASKS, PerceptionConfig, collect_views, load_perception, train_perception, view_batches
from rlt.vla.train import TrainConfig, pretrain

TASK_NAMES = ("ethernet", "charger", "screw", "zip_tie")
GENERALIST = "generalist"  # the base pretrained on every task of PretrainConfig.tasks


@dataclass
class PretrainConfig:
    """`pretrain_vla` section of params.yaml."""

    tasks: tuple[str, ...] = TASK_NAMES  # demos (and corpus) of these tasks form the multi-task pretraining set
    # the base VLAs made (dvc.yaml runs one pretrain_vla stage per entry): GENERALIST, on every task
    # above, and/or task names, each on its own demos and corpus alone (same recipe, same steps)
    bases: tuple[str, ...] = (GENERALIST,)
    use_corpus: bool = False  # also train on data/corpus/<task> (generate_corpus); False: the demos alone
    model: VLAConfig = field(default_factory=VLAConfig)  # architecture (fixed for fine-tuning)
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=1500))
    # first train the backbone and goal head to read the goal geometry from the cameras alone, on
    # reset views of every task (rlt.vla.perception; off while its steps are 0)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    threads: int = 2  # torch CPU threads

    def __post_init__(self):
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if unknown or not self.tasks:
            raise ValueError(f"tasks: unknown or empty {list(self.tasks)}; known: {list(TASK_NAMES)}")
        self.bases = tuple(self.bases)
        bad = [b for b in self.bases if b != GENERALIST and b not in self.tasks]
        if bad or not self.bases or len(set(self.bases)) < len(self.bases):
            raise ValueError(f"bases: {list(self.bases)} must be distinct entries of {GENERALIST!r} and tasks "
                             f"{list(self.tasks)}" + (f"; {bad} are neither" if bad else ""))
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.perception.keep_batch and not self.train.goal_weight > 0:
            raise ValueError("perception.keep_batch adds goal-loss batches: train.goal_weight must be > 0, "
                             f"got {self.train.goal_weight!r}")
        # tasks without an opening (a base of one: all its tasks) just have no mouth views
        if self.perception.mouth_views and not set(self.tasks) & set(MOUTH_TASKS):
            raise ValueError(f"perception.mouth_views: mouth views exist for {list(MOUTH_TASKS)}, none of tasks "
                             f"{list(self.tasks)}")
        if self.model.goal_conditioning and not self.train.goal_weight > 0:  # pretrain() refuses it too, later
            raise ValueError("model.goal_conditioning needs the goal head trained: train.goal_weight must be > 0, "
                             f"got {self.train.goal_weight!r}")

    def base_tasks(self, base: str) -> tuple[str, ...]:
        """The tasks whose demos (and corpus) pretrain `base`."""
        return tuple(self.tasks) if base == GENERALIST else (base,)

    def base_for(self, task: str) -> str:
        """The base `task` is fine-tuned from: its own when `bases` has one, else the generalist."""
        if task in self.bases:
            return task
        if GENERALIST in self.bases:
            return GENERALIST
        raise ValueError(f"pretrain_vla.bases {list(self.bases)} has no base for {task!r} (add it or {GENERALIST!r})")


def loss_summary(history: dict, key: str) -> dict:
    vals = history.get(key, [])
    return {f"{key}_first": vals[0] if vals else None, f"{key}_final": vals[-1] if vals else None}


def run_pretrain(cfg: PretrainConfig, demo_root: Path | str, out_path: Path | str,
                 corpus_root: Path | str | None = None, perception_path: Path | str | None = None,
                 views: list | None = None, raw_path: Path | str | None = None,
                 base: str = GENERALIST) -> tuple[dict, dict]:
    """Pretrain the base VLA `base` (one of `cfg.bases`: the generalist on all `cfg.tasks`, or one
    task's own) on its tasks' demos (and corpus, from `corpus_root`, if `cfg.use_corpus`); returns
    (report, history). With `cfg.perception` enabled its backbone and goal
    head are first perception-pretrained on the tasks' views; `perception_path` starts from
    such weights made elsewhere instead (rlt.vla.perception.run_perception). With
    `cfg.perception.keep_batch` the views stay in the goal loss of the VLA's training; `views` are
    `collect_views` of `cfg.perception` when the caller rendered them already (else they are
    rendered here, when needed). With `cfg.train.ema_decay` the VLA saved is the weights' moving
    average; `raw_path` also saves the last step's weights there (to compare the two)."""
    if cfg.use_corpus and corpus_root is None:
        raise ValueError("use_corpus is set but no corpus_root was given")
    if base not in cfg.bases:
        raise ValueError(f"base {base!r} is not in pretrain_vla.bases {list(cfg.bases)}")
    tasks = cfg.base_tasks(base)
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    episodes = [ep for task in tasks for ep in load_training_episodes(Path(demo_root) / task)]
    n_demo = len(episodes)
    if cfg.use_corpus:
        episodes += [ep for task in tasks for ep in load_training_episodes(Path(corpus_root) / task)]
    dataset = ChunkDataset(episodes, chunk_size=cfg.model.chunk_size)
    set_seed(cfg.train.seed)
    vla = VLA(cfg.model)
    if perception_path is not None:
        load_perception(vla, perception_path)
    t_load = time.perf_counter() - t0
    perception = {}
    if (cfg.perception.enabled and perception_path is None) or cfg.perception.keep_batch:
        t1 = time.perf_counter()
        if views is None:
            views = collect_views(tasks, cfg.perception, cfg.model.image_size)
        perception = {"perception_views": sum(len(v["goal"]) for v in views), "perception_keep_batch": cfg.perception.keep_batch}
        if cfg.perception.enabled and perception_path is None:
            p_hist = train_perception(vla, views, cfg.perception, progress=cfg.train.progress)
            perception.update(perception_steps=cfg.perception.steps, perception_goal_loss_final=p_hist["goal_loss"][-1])
        perception["perception_seconds"] = round(time.perf_counter() - t1, 1)
    keep = view_batches(vla, views, cfg.perception.keep_batch, cfg.perception.seed) if cfg.perception.keep_batch else None
    raw = {} if raw_path is not None and cfg.train.ema_decay > 0 else None
    history = pretrain(vla, dataset, cfg.train, goal_batches=keep, raw_weights=raw)
    meta = {"stage": "pretrain_vla", "base": base, "tasks": list(tasks), "corpus": cfg.use_corpus,
            "perception": str(perception_path) if perception_path is not None else None}
    if raw is not None:
        ema_weights = {k: v.clone() for k, v in vla.state_dict().items()}
        vla.load_state_dict(raw)
        save_vla(vla, raw_path, meta={**meta, "weights": "raw"})
        vla.load_state_dict(ema_weights)
    if cfg.train.ema_decay > 0:
        meta["weights"] = f"ema {cfg.train.ema_decay}"
    h = save_vla(vla, out_path, meta=meta)
    report = {"vla_hash": h, "base": base, "tasks": list(tasks), "episodes": len(episodes), "demo_episodes": n_demo,
              "corpus_episodes": len(episodes) - n_demo, "frames": len(dataset),
              "params": num_params(vla), "steps": cfg.train.steps, **loss_summary(history, "loss"), **perception,
              "load_seconds": round(t_load, 1), "wall_seconds": round(time.perf_counter() - t0, 1)}
    return report, history
