"""DAgger baseline (Ross et al. 2011; HG-DAgger, Kelly et al. 2019; paper Sec. V-B and App.
"baselines": "fine-tune the VLA with a mixture of demonstration data and the same set of
intervention data collected during the online RL training").

    collect:   the base VLA (VLAPolicy, re-planning every `execute_steps` = 10: eval_base's and
               RLT's cadence, train_online.execute_steps) runs the same
               training episodes as RLT (critical-phase reset, seeds TRAIN_SEED_BASE + 10_000 *
               seed + ep), with RLT's intervention rule and budget checked every `rule_every`
               (= RLT's C = 10) control steps; while the operator drives, its actions are executed
               and every such frame is recorded: the three camera images and proprio of the state
               it acted from, and its action (HG-DAgger: only the expert's own actions are labels);
    dataset:   each contiguous takeover is one "intervention episode" of ChunkDataset format: the
               label of a frame is the next H=50 operator actions as executed, padded with the last
               one and masked past the takeover's end (exactly how demos are padded at their end);
    fine-tune: the VLA's flow-matching loss (rlt.vla.train.pretrain, normalization kept) on a
               mixture of all demos and the intervention episodes; `intervention_weight` is the
               fraction of training samples drawn from intervention frames (they are few, so
               they are oversampled, HIL-SERL-style 50/50 by default);
    evaluate:  the fine-tuned VLA as a policy (same execute_steps) on eval_base's fixed seeds
               (rlt.rl.online.evaluation_seeds), no interventions: `eval_episodes` after each
               round but the last, `final_eval_episodes` (50 = RLT's final round and eval_base's
               count) after the last.

With `rounds` > 1 the episodes are split over rounds; after each round the *base* VLA is
fine-tuned again on demos + all intervention data so far (DAgger's aggregate-and-retrain) and
the next round's rollouts use that policy. The default, one round, is the paper's protocol:
one fine-tune on the interventions of one training run.

Differences from the paper: its interventions were those collected during RLT's training (the
RL policy was driving); RLT's replay here stores no images, so DAgger collects its own from the
base VLA under the same rule, budget and episode seeds (the operator corrects the VLA's mistakes,
which is what HG-DAgger asks for anyway). The VLA (not the RL token) is fine-tuned.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from rlt.baselines.common import BASE_EXECUTE_STEPS, FINAL_EVAL_EPISODES, check_env_teleop, round_seeds
from rlt.config import check_ints
from rlt.config import to_dict
from rlt.envs.base import CAMERAS, SETTINGS
from rlt.envs.registry import make_env, make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.online import DECISION_STEPS, TRAIN_SEED_BASE, episode_row, replans_next, with_images
from rlt.utils import set_seed, state_dict_hash
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes
from rlt.vla.model import VLA
from rlt.vla.policy import VLAPolicy
from rlt.vla.train import TrainConfig, pretrain

METHOD = "dagger"


@dataclass
class DAggerConfig:
    """`dagger` section of params.yaml (one run = one task x seed). Budget defaults = RLT's."""

    episodes_critical: int = 20  # training episodes (data collection) from the critical-phase reset
    rounds: int = 1  # collect / fine-tune rounds over those episodes (1 = the paper's single fine-tune)
    execute_steps: int = BASE_EXECUTE_STEPS  # VLA chunk prefix executed open loop before re-planning
    #   (10: train_online.execute_steps, = eval_base's and RLT's reference cadence; was 20)
    rule_every: int = DECISION_STEPS  # control steps between intervention-rule checks (RLT's chunk boundary C)
    interventions: InterventionConfig = field(default_factory=InterventionConfig)  # RLT's rule and budget
    intervention_weight: float = 0.5  # fraction of fine-tuning samples from intervention frames
    #   (0 = demos only; with no intervention frames at all the mixture is the demos)
    demo_settings: tuple[str, ...] = ("critical", "full")  # demo episodes in the mixture (finetune_vla's set)
    # fine-tune per round (rlt.vla.train.pretrain's L_vla loop; the other TrainConfig knobs keep
    # their defaults: linear warmup + cosine schedule sized to the steps, grad clip 1, AdamW decay)
    finetune_steps: int = 300  # optimizer steps per round
    finetune_batch_size: int = 32  # samples per step
    finetune_lr: float = 1e-4  # peak lr (finetune_vla's)
    eval_episodes: int = 10  # fine-tuned-VLA episodes after each round but the last (the first of eval_base's seeds)
    final_eval_episodes: int = FINAL_EVAL_EPISODES  # episodes after the last round: RLT's / eval_base's 50 seeds
    env: dict[str, Any] = field(default_factory=dict)  # rlt.envs.base.EnvConfig overrides
    teleop: dict[str, Any] = field(default_factory=dict)  # TeleopConfig overrides for the operator
    threads: int = 1  # torch threads

    def __post_init__(self):
        check_ints(self, 0, "episodes_critical", "eval_episodes", "final_eval_episodes")
        check_ints(self, 1, "rounds", "execute_steps", "rule_every", "threads")
        if self.rounds > max(1, self.episodes_critical):
            raise ValueError(f"DAggerConfig.rounds must be <= episodes_critical ({self.episodes_critical}), "
                             f"got {self.rounds}")
        if not 0.0 <= self.intervention_weight < 1.0:
            raise ValueError(f"DAggerConfig.intervention_weight must be in [0, 1), got {self.intervention_weight!r}")
        self.train_config(0)  # bad fine-tune values stop here (TrainConfig names the field)
        self.demo_settings = tuple(self.demo_settings)
        if not self.demo_settings or set(self.demo_settings) - set(SETTINGS):
            raise ValueError(f"DAggerConfig.demo_settings must be a non-empty subset of {SETTINGS}, "
                             f"got {self.demo_settings!r}")
        check_env_teleop("DAggerConfig", self.env, self.teleop)

    def train_config(self, seed: int) -> TrainConfig:
        """The fine-tune's TrainConfig for a run with seed `seed` (data order and flow noise)."""
        return TrainConfig(steps=self.finetune_steps, batch_size=self.finetune_batch_size, lr=self.finetune_lr,
                           seed=seed, progress=False, log_every=max(1, min(50, self.finetune_steps)))


# --- the demos + interventions mixture ------------------------------------------------------------


class MixtureDataset(Dataset):
    """Demo samples plus intervention samples repeated so that they are `weight` of the whole
    (each pass over it is one shuffled epoch for rlt.vla.train's sampler). The repetition order is
    a seeded permutation cycle, so every intervention frame is used about equally often."""

    def __init__(self, demos: ChunkDataset, interventions: ChunkDataset | None, weight: float, seed: int = 0):
        self.demos, self.interventions = demos, interventions
        n_d, n_i = len(demos), len(interventions) if interventions is not None else 0
        idx = [np.stack([np.zeros(n_d, np.int64), np.arange(n_d)], 1)]
        if n_i and weight > 0:
            n_rep = max(1, int(round(weight / (1.0 - weight) * n_d)))
            rng = np.random.default_rng(seed)
            perm = np.concatenate([rng.permutation(n_i) for _ in range(-(-n_rep // n_i))])[:n_rep]
            idx.append(np.stack([np.ones(n_rep, np.int64), perm], 1))
        self.index = np.concatenate(idx)
        self.episodes = list(demos.episodes) + (list(interventions.episodes) if interventions is not None else [])

    def __len__(self) -> int:
        return len(self.index)

    @property
    def intervention_fraction(self) -> float:
        return float(self.index[:, 0].mean()) if len(self.index) else 0.0

    def __getitem__(self, i: int) -> dict:
        src, j = self.index[i]
        return (self.interventions if src else self.demos)[int(j)]


# --- collection and evaluation ----------------------------------------------------------------------


class DAggerRollout:
    """The env, the VLA policy, the operator and the intervention rule of one DAgger run."""

    def __init__(self, cfg: DAggerConfig, task: str, vla: VLA):
        self.cfg, self.task = cfg, task
        self.env = make_env(task, "critical", image_size=vla.config.image_size, render=False, **cfg.env)
        self.teleop = make_teleop(self.env, TeleopConfig(**cfg.teleop), seed=0)
        self.rule = InterventionRule(task, cfg.interventions)
        self.set_policy(vla)

    def set_policy(self, vla: VLA) -> None:
        self.policy = VLAPolicy(vla, execute_steps=self.cfg.execute_steps, instruction=self.env.instruction)

    def episode(self, seed: int, mode: str) -> tuple[dict, list[dict]]:
        """One critical-phase episode. mode "train": the rule may hand control to the operator and
        its frames are recorded; "eval": the VLA alone. Returns (row, intervention episodes)."""
        env, rule, policy, E = self.env, self.rule, self.policy, self.cfg.rule_every
        train = mode == "train"
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed, options={"setting": "critical"})
        policy.reset(seed=seed)
        self.teleop.reset(seed=seed)
        rule.reset()
        steps, term, trunc = 0, False, False
        segments: list[dict] = []
        current: dict | None = None  # the takeover being recorded
        while not (term or trunc):
            human = train and rule.at_chunk_boundary(info["task_state"])
            if human and current is None:
                current = {"images": [], "proprio": [], "actions": [], "start_step": steps}
            elif not human and current is not None:
                segments.append(self._close(current, seed))
                current = None
                policy.reset()  # its chunk predates the takeover: re-plan from the state handed back
            for _ in range(E):
                if human:
                    frames = env.render_cameras()  # the state the operator acts from (what the VLA would see)
                    a = self.teleop.act(obs)
                    rule.count_step()
                    current["images"].append(np.stack([frames[c] for c in CAMERAS]))
                    current["proprio"].append(np.asarray(obs["proprio"], np.float32))
                    current["actions"].append(np.asarray(a, np.float32))
                else:
                    a = policy.act(with_images(env, obs) if replans_next(policy) else obs)
                obs, _, term, trunc, info = env.step(a)
                steps += 1
                if term or trunc:
                    break
        if current is not None:
            segments.append(self._close(current, seed))
        row = {"setting": "critical", "success": bool(info["success"]), "failure": bool(info["failure"]),
               "steps": steps, "seconds": steps * env.dt, "critical_steps": steps, "critical_seconds": steps * env.dt,
               "interventions": rule.num_interventions if train else 0,
               "intervention_steps": rule.steps_used if train else 0,
               "wall_seconds": time.perf_counter() - t0, "seed": seed}
        return row, segments

    def _close(self, seg: dict, seed: int) -> dict:
        """A recorded takeover as a ChunkDataset episode (+ provenance)."""
        return {"images": np.stack(seg["images"]), "proprio": np.stack(seg["proprio"]),
                "actions": np.stack(seg["actions"]), "instruction": self.env.instruction, "task": self.task,
                "setting": "critical", "source": "intervention", "env_seed": seed, "start_step": seg["start_step"]}


def finetune_on_mixture(base: VLA, demos: ChunkDataset, interventions: Sequence[dict], cfg: DAggerConfig,
                        seed: int) -> tuple[VLA, dict, float]:
    """A copy of `base` fine-tuned on demos + intervention episodes (the base stays unchanged).
    Returns (fine-tuned VLA in eval mode, loss history, intervention fraction of the mixture)."""
    vla = copy.deepcopy(base)
    inter = ChunkDataset(interventions, chunk_size=vla.config.chunk_size) if interventions else None
    mix = MixtureDataset(demos, inter, cfg.intervention_weight, seed=seed)
    train_cfg = cfg.train_config(seed)
    # The VLA's normalization stays the base's: the policy is fine-tuned, not re-parameterized.
    history = pretrain(vla, mix, train_cfg, fit_normalization=False)
    vla.eval()
    vla.checkpoint_hash = state_dict_hash(vla.state_dict())
    vla.checkpoint_meta = {"method": METHOD, "base_vla": getattr(base, "checkpoint_hash", None)}
    return vla, history, mix.intervention_fraction


def train_dagger(cfg: DAggerConfig, task: str, seed: int, vla: VLA, demo_root: str | Path,
                 log: Callable[[str], None] = print) -> dict:
    """One DAgger run on `task` with run seed `seed`: collect interventions on the base VLA,
    fine-tune it on demos + interventions, evaluate it.

    Returns {"rows": training-episode rows, "eval_rows": evaluation rows after each round (with
    train_episode), "summary", "vla": the fine-tuned VLA (its `checkpoint_hash` set),
    "intervention_episodes": the recorded takeovers (ChunkDataset episodes), "history": the
    fine-tuning loss history of each round}. Rows use rlt.rl.online.episode_row's schema."""
    torch.set_num_threads(cfg.threads)
    set_seed(seed)  # every stream below is also seeded on its own (episodes, fine-tune)
    wall0 = time.perf_counter()
    base_hash = getattr(vla, "checkpoint_hash", None)
    ro = DAggerRollout(cfg, task, vla)
    dt = ro.env.dt
    demos = None  # loaded before the first fine-tune
    rows, eval_rows, interventions, histories = [], [], [], []
    s = {"robot_steps": 0, "data_steps": 0}
    policy_vla = vla
    splits = np.array_split(np.arange(cfg.episodes_critical), cfg.rounds)

    def cum(critic_updates: int = 0) -> dict:
        return {"cum_robot_seconds": s["robot_steps"] * dt, "cum_critical_seconds": s["data_steps"] * dt,
                "critic_updates": critic_updates, "cum_wall_seconds": time.perf_counter() - wall0}

    for r, eps in enumerate(splits):
        for ep in eps.tolist():
            row, segs = ro.episode(TRAIN_SEED_BASE + 10_000 * seed + ep, "train")
            for g in segs:
                g["episode"] = ep
            interventions += segs
            s["robot_steps"] += row["steps"]
            s["data_steps"] += row["critical_steps"]
            rows.append(episode_row(task, METHOD, seed, ep, "train", row) | cum())
            log(f"dagger {task}/{seed} round {r} ep {ep}: success={row['success']} steps={row['steps']} "
                f"interventions={row['interventions']} frames={sum(len(g['actions']) for g in segs)}")
        if demos is None:
            demos = ChunkDataset(load_training_episodes(demo_root, settings=cfg.demo_settings),
                                 chunk_size=vla.config.chunk_size)
        t = time.perf_counter()
        policy_vla, hist, frac = finetune_on_mixture(vla, demos, interventions, cfg, seed)
        hist["round"], hist["intervention_fraction"] = r, frac
        histories.append(hist)
        log(f"dagger {task}/{seed} round {r}: fine-tuned on {len(demos)} demo + "
            f"{sum(len(g['actions']) for g in interventions)} intervention frames (intervention fraction {frac:.2f}), "
            f"{cfg.finetune_steps} steps, loss {hist['loss'][0]:.4f} -> {hist['loss'][-1]:.4f}, "
            f"{time.perf_counter() - t:.0f}s")
        ro.set_policy(policy_vla)
        n_done = int(eps[-1]) + 1 if len(eps) else 0
        final = r == len(splits) - 1
        for i, es in enumerate(round_seeds(final, cfg.eval_episodes, cfg.final_eval_episodes)):
            row, _ = ro.episode(es, "eval")
            eval_rows.append(episode_row(task, METHOD, seed, i, "eval", row) | {"train_episode": n_done} | cum())
        ev = [e for e in eval_rows if e["train_episode"] == n_done]
        if ev:
            log(f"dagger {task}/{seed} eval after round {r}{' (final)' if final else ''}: success "
                f"{sum(e['success'] for e in ev)}/{len(ev)}, mean steps {np.mean([e['steps'] for e in ev]):.0f}")
    ro.env.close()
    n_frames = int(sum(len(g["actions"]) for g in interventions))
    summary = {"task": task, "seed": seed, "method": METHOD, "episodes": cfg.episodes_critical, "rounds": cfg.rounds,
               "robot_seconds": s["robot_steps"] * dt, "data_seconds": s["data_steps"] * dt, "critic_updates": 0,
               "intervention_steps": int(sum(r["intervention_steps"] for r in rows)),
               "intervention_frames": n_frames, "intervention_episodes": len(interventions),
               "demo_frames": len(demos) if demos is not None else 0,
               "finetune_steps": cfg.finetune_steps * cfg.rounds,
               "finetune_loss_final": histories[-1]["loss"][-1] if histories else None,
               "vla_hash": base_hash, "dagger_vla_hash": getattr(policy_vla, "checkpoint_hash", None),
               "wall_seconds": time.perf_counter() - wall0, "config": to_dict(cfg), "done": True}
    return {"rows": rows, "eval_rows": eval_rows, "summary": summary, "vla": policy_vla,
            "intervention_episodes": interventions, "history": histories}
