"""Online RL with the RL token: Algorithm 1 (lines 4-17) and Sec. "The Complete System".

    warmup:   the frozen VLA's reference chunks pre-fill the replay (N_warm control steps;
              usually loaded from the `warmup` stage, topped up here if short);
    learning starts: `initial_updates` updates on the warmup data, so the actor never acts
              before it has been trained (an untrained actor is a random tanh MLP, not the VLA);
    each training episode:
      full-task setting: the base VLA (prefix of `approach_execute_steps` per chunk) runs until the
              critical-phase detector fires, then control passes to RL (critical-phase handoff;
              `handoff: learned`: until a learned handoff fires at a re-plan, issue 21);
              critical-phase setting: RL runs from the reset;
      every chunk boundary: the frozen VLA gives x = (z_rl, proprio) and the reference chunk;
              the simulated operator takes over if the policy is clearly failing
              (rlt/rl/interventions.py), else the actor samples a chunk of C actions;
      every executed RL-segment step goes to the stride-2 chunk replay (human actions replace
              the reference), with the reference chunk aligned with it at the steps a
              transition starts on (a fresh VLA sample at each stride offset); only those steps
              are stored and trained on; the sparse +1 is the success detector's (`reward:
              learned`: a learned success classifier's, which also ends the episode; evaluation
              scores with the detector either way);
      after every chunk: the learner catches up to `utd_ratio` critic updates per stored
              transition (`learner: sync`, deterministic), or a learner process trains
              meanwhile and the rollout picks up its newest actor weights (`learner: async`;
              `async_split` puts critic and actor updates in two processes; rlt/rl/learner.py);
    learning starts: the per-feature statistics of x are fitted on the warmup data and frozen;
    every `eval_every` episodes: deterministic actor on fixed evaluation seeds (the same seeds
              as the base VLA's `eval_base`), no interventions, nothing stored; the final round
              evaluates every setting on eval_base's full 50 (critical) / 20 (full) seeds;
    every `checkpoint_every` episodes: an atomic checkpoint keyed by the run's params hash, and
              the critic's health (Q on the data vs its Monte-Carlo return, clipped TD targets).

The DVC results use the synchronous loop (same seed, same result); the paper runs rollout and
learner asynchronously, which `learner: async` does with a second process.
benchmarks/online_speed.py measures both in robot seconds per wall second.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from rlt.config import to_dict
from rlt.envs.base import PROPRIO_DIM, SETTINGS, EnvConfig
from rlt.envs.registry import make_env, make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.eval.rollout import eval_seeds
from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.health import critic_health
from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.learner import AsyncLearner, SplitLearner, SyncLearner
from rlt.rl.precision import cpu_capability
from rlt.rl.replay import ChunkReplayBuffer
from rlt.rl_token.model import RLToken, rl_token_inputs
from rlt.utils import atomic_torch_save
from rlt.vla.model import VLA
from rlt.vla.policy import VLAPolicy, obs_to_batch

CHECKPOINT_FORMAT = 2  # 2: aligned reference chunks, no zero padding, state standardization (issue 19)
# Seed streams (env reset + VLA noise per episode), one place for every stage:
#   evaluation  EVAL_SEED_OFFSET + EVAL_SETTING_BASE[setting] + i, i = 0..n-1: `evaluation_seeds`.
#               eval_base, RLT's evaluation rounds, the ablations and the baselines all use it, so
#               every method is scored on the same episodes (a round of n uses the first n).
#   tuning      TUNING_SEED_BASE + EVAL_SETTING_BASE[setting] + i: evaluation episodes for choosing
#               hyperparameters (train_online.eval_seed_set: tuning). No reported number uses them.
#   training / warmup episodes draw from their own disjoint ranges below.
EVAL_SETTING_BASE = {"critical": 0, "full": 100_000}
TRAIN_SEED_BASE = 2_000_000
DECISION_STEPS = 10  # control steps between the operator's take-over decisions (RLT's chunk C at 50 Hz)
WARMUP_SEED_BASE = 3_000_000
TUNING_SEED_BASE = 5_000_000
TUNING_RUN_SEEDS = range(100, 200)  # run seeds of tuning runs (eval_seed_set: tuning); reported runs use 0-2
EVAL_SEED_SETS = ("report", "tuning")
LEARNERS = ("sync", "async", "async_split")  # rlt/rl/learner.py
# Where the handoff and the +1 come from: the env's privileged detectors (info["critical_phase"],
# info["success"]) or the learned models of rlt/autonomy (issue 21; stage train_autonomy).
AUTONOMY_SOURCES = ("detector", "learned")
_ENV_KEYS = {f.name for f in dataclasses.fields(EnvConfig)} - {"image_size", "render"}
_TELEOP_KEYS = {f.name for f in dataclasses.fields(TeleopConfig)}


def _check_overrides(section: str, d: dict, known: set[str]) -> None:
    bad = sorted(set(d) - known)
    if bad:
        raise ValueError(f"{section}: unknown key(s) {bad}; known keys: {sorted(known)}")


@dataclass
class TrainOnlineConfig:
    """`train_online` section of params.yaml (one run = one task x seed of the DVC matrix)."""

    tasks: list[str] = field(default_factory=lambda: ["ethernet", "charger", "screw", "zip_tie"])  # matrix
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # matrix
    rlt: RLTConfig = field(default_factory=RLTConfig)  # state_dim and seed are set by the run
    task_rlt: dict[str, dict[str, Any]] = field(default_factory=dict)  # task -> RLTConfig overrides
    #   on top of `rlt` (paper: {screw: {hidden_dims: [512, 512, 512]}})
    episodes_critical: int = 40  # training episodes from the critical-phase reset
    episodes_full: dict[str, int] = field(default_factory=dict)  # task -> full-task episodes after those
    initial_updates: int = 500  # learner updates on the warmup data before the actor first acts
    execute_steps: int = 10  # base-VLA chunk prefix before re-planning: 10 = RLT's C and eval_base's
    #   cadence, so the base is the same policy everywhere (the baselines' base uses it)
    approach_execute_steps: int | None = None  # the base's cadence in the full task's pre-critical
    #   phase, where it drives before the handoff; None = execute_steps; = eval_base's (PhaseCadence)
    eval_every: int = 10  # training episodes between evaluation rounds (and one at the end)
    eval_episodes: int = 10  # episodes per intermediate evaluation round (the first of the fixed seeds)
    final_eval_episodes: int = 50  # critical-phase episodes of the final round: eval_base's 50 seeds
    final_eval_episodes_full: int = 20  # full-task episodes of the final round (eval_base: 20); the
    #   final round evaluates every setting of the run's schedule
    eval_seed_set: str = "report"  # "report": eval_base's seeds; "tuning": the tuning range
    #   (TUNING_SEED_BASE), for choosing hyperparameters on episodes no reported number uses
    checkpoint_every: int = 5  # training episodes between checkpoints
    interventions: InterventionConfig = field(default_factory=InterventionConfig)
    env: dict[str, Any] = field(default_factory=dict)  # rlt.envs.base.EnvConfig overrides (time limits...)
    teleop: dict[str, Any] = field(default_factory=dict)  # TeleopConfig overrides for the operator
    threads: int = 1  # torch threads (one run per core is the efficient layout here)
    # "sync": rollout and updates alternate in one process (deterministic; the DVC results).
    # "async": a learner process trains while the rollout acts (rlt/rl/learner.py); it is behind
    # by at most `async_max_lag` updates (250 ~ 2 s of robot data at UTD 5). "async_split": the
    # critic updates in one process and the actor updates in another, so the learner can use
    # more than one core (the rollout shares the actor's). Extra processes: with two runs side
    # by side (`rlt.repro -j 2`) they only add contention.
    learner: str = "sync"
    async_max_lag: int = 250
    # The paper's complete system without privileged state (issue 21). "learned" handoff: in the
    # full task the base hands over when the learned HandoffDetector fires at a re-plan, never
    # from info["critical_phase"] (in evaluation too). "learned" reward: the stored +1 and the end
    # of a training episode come from the learned SuccessReward, the env no longer ends an episode
    # on its true success, and the warmup stage's buffer (privileged rewards) is not used: the run
    # collects its own N_warm steps. Evaluation always scores with info["success"]. Both read
    # data/autonomy/<task>/{handoff,reward}.pt and refuse a model that failed its check.
    handoff: str = "detector"
    reward: str = "detector"

    def __post_init__(self):
        if self.learner not in LEARNERS:
            raise ValueError(f"learner must be one of {LEARNERS}, got {self.learner!r}")
        for k in ("handoff", "reward"):
            if getattr(self, k) not in AUTONOMY_SOURCES:
                raise ValueError(f"{k} must be one of {AUTONOMY_SOURCES}, got {getattr(self, k)!r}")
        if self.async_max_lag < 0:
            raise ValueError(f"async_max_lag must be >= 0, got {self.async_max_lag!r}")
        if self.eval_seed_set not in EVAL_SEED_SETS:
            raise ValueError(f"eval_seed_set must be one of {EVAL_SEED_SETS}, got {self.eval_seed_set!r}")
        for k in ("episodes_critical", "initial_updates", "eval_episodes", "final_eval_episodes",
                  "final_eval_episodes_full"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)!r}")
        for k in ("eval_every", "checkpoint_every", "threads", "execute_steps"):
            if getattr(self, k) < 1:
                raise ValueError(f"{k} must be >= 1, got {getattr(self, k)!r}")
        if self.approach_execute_steps is not None and not 1 <= self.approach_execute_steps <= 50:
            raise ValueError(f"approach_execute_steps must be None or in [1, 50], got {self.approach_execute_steps!r}")
        for t, n in self.episodes_full.items():
            if not isinstance(n, int) or n < 0:
                raise ValueError(f"episodes_full.{t} must be an int >= 0, got {n!r}")
        _check_overrides("env", self.env, _ENV_KEYS)
        _check_overrides("teleop", self.teleop, _TELEOP_KEYS)
        for t, o in self.task_rlt.items():
            RLTConfig.from_dict({**self.rlt.to_dict(), **o})  # unknown keys / bad values stop here
        EnvConfig(**self.env)
        TeleopConfig(**self.teleop)

    def schedule(self, task: str) -> list[str]:
        """Setting of each training episode: critical phase first, then the full task (paper App.)."""
        return ["critical"] * self.episodes_critical + ["full"] * self.episodes_full.get(task, 0)


@dataclass
class WarmupConfig:
    """`warmup` section of params.yaml: N_warm steps of frozen-VLA rollouts per task."""

    steps: int = 5000  # N_warm control steps (whole episodes; the last one completes)
    setting: str = "critical"  # where the warmup episodes start
    seed: int = 0
    env: dict[str, Any] = field(default_factory=dict)  # EnvConfig overrides
    threads: int = 1

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps!r}")
        if self.setting not in SETTINGS:
            raise ValueError(f"setting must be one of {SETTINGS}, got {self.setting!r}")
        _check_overrides("env", self.env, _ENV_KEYS)
        EnvConfig(**self.env)


def evaluation_seeds(setting: str, n: int, seed_set: str = "report") -> list[int]:
    """The env seeds of an evaluation round of `n` episodes in `setting`: eval_base's fixed seeds
    ("report"), or the tuning range that no reported number uses ("tuning")."""
    if setting not in EVAL_SETTING_BASE:
        raise ValueError(f"evaluation setting must be one of {sorted(EVAL_SETTING_BASE)}, got {setting!r}")
    if seed_set == "report":
        return eval_seeds(n, EVAL_SETTING_BASE[setting])
    if seed_set == "tuning":
        return [TUNING_SEED_BASE + EVAL_SETTING_BASE[setting] + i for i in range(n)]
    raise ValueError(f"eval_seed_set must be one of {EVAL_SEED_SETS}, got {seed_set!r}")


# --- the frozen VLA as the RL interface --------------------------------------------------------


class FrozenVLA:
    """x = (z_rl, normalized proprio) and the reference chunk from the frozen VLA + RL token."""

    def __init__(self, vla: VLA, rl_token: RLToken, instruction: str, chunk: int):
        self.vla, self.rl_token = vla.eval(), rl_token.eval()
        self.instruction, self.chunk = instruction, chunk
        self.state_dim = rl_token.config.token_dim + PROPRIO_DIM
        self._last: tuple[dict, dict, torch.Tensor] | None = None  # (obs, batch, z) of the last embed

    @torch.no_grad()
    def embed(self, obs) -> tuple[dict, torch.Tensor]:
        """(batch, z = vla.embed(batch)) of `obs`, the backbone run once per observation object: a
        learned reward reads the very frame the RL token reads next (Rollout)."""
        if self._last is None or self._last[0] is not obs:
            batch = obs_to_batch(obs, self.instruction)
            self._last = (obs, batch, self.vla.embed(batch))
        return self._last[1], self._last[2]

    def _x(self, batch, z) -> np.ndarray:
        z_rl = self.rl_token(rl_token_inputs(self.vla, z, self.rl_token.config))[0]
        proprio = (batch["proprio"][0].to(self.vla.device) - self.vla.proprio_mean) / self.vla.proprio_std
        return torch.cat([z_rl.float(), proprio]).cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def rl_state(self, obs) -> np.ndarray:
        return self._x(*self.embed(obs))

    @torch.no_grad()
    def state_and_reference(self, obs, noise: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(x, reference chunk (C, action_dim)). One backbone pass feeds both the RL token and the
        action expert: the same computation as VLA.sample_chunk(batch, noise)[0, :C] (tested)."""
        vla = self.vla
        batch, z = self.embed(obs)
        n = vla.config.num_flow_steps
        memory = vla.memory(z, vla._valid(batch))
        a = noise.to(vla.device, torch.float32)
        for i in range(n):
            a = a - vla.expert(a, torch.full((1,), 1.0 - i / n, device=vla.device), memory) / n
        ref = vla.unnormalize_actions(a).clamp(-1.0, 1.0)[0, : self.chunk]
        return self._x(batch, z), ref.cpu().numpy().astype(np.float32)


def replans_next(policy: VLAPolicy) -> bool:
    """True when the policy's next `act` samples a new chunk (the only call that reads images)."""
    return policy.chunk is None or policy.index >= policy.execute_steps


def with_images(env, obs: dict) -> dict:
    """The env runs with render=False; cameras are rendered only where the VLA or the RL token
    reads them (chunk boundaries and stride offsets), not at every control step (~3-5 ms each)."""
    return {**obs, **env.render_cameras()}


# --- one episode ----------------------------------------------------------------------------


@dataclass
class Rollout:
    """Everything an episode touches; `mode` is "warmup" (VLA reference executed, stored),
    "train" (actor + interventions, stored) or "eval" (deterministic actor, nothing stored).

    `handoff` (a rlt.autonomy HandoffDetector) replaces info["critical_phase"] as the full task's
    handoff, in every mode; `reward` (a SuccessReward) replaces info["success"] as the stored +1
    and the end of stored (warmup / train) episodes, with an env that does not end an episode on
    its true success (EnvConfig.terminate_on_success False). Evaluation ends and scores episodes
    on info["success"] either way. None: the privileged detectors, as always."""

    task: str
    env: Any
    frozen: FrozenVLA
    base: VLAPolicy
    teleop: Any
    rule: InterventionRule
    agent: RLTAgent
    buffer: ChunkReplayBuffer
    after_chunk: Callable[[], None] = lambda: None  # the learner step (train mode)
    handoff: Any = None
    reward: Any = None

    def episode(self, seed: int, setting: str, mode: str) -> dict:
        env, frozen, base, buf, rule = self.env, self.frozen, self.base, self.buffer, self.rule
        store, C = mode != "eval", frozen.chunk
        learned_reward = self.reward is not None and store
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed, options={"setting": setting})
        base.reset(seed=seed)
        self.teleop.reset(seed=seed)
        rule.reset()
        if hasattr(frozen, "reset"):  # a state encoder with per-episode state (ResNetState's cached chunk)
            frozen.reset()
        if self.handoff is not None:
            self.handoff.reset()

        def ended(term: bool) -> bool:
            # The privileged success ends an episode wherever the learned reward does not decide
            # (a no-op with an env that terminates on success itself, the default).
            return term or (bool(info["success"]) and not learned_reward)

        steps, term, trunc = 0, False, False
        # Measurement only (learned handoff): where the privileged detector fired, and where the
        # learned handoff did; neither decides anything here.
        detector_step = 0 if info["critical_phase"] else None
        handoff_step = None
        # Critical-phase handoff: in the full task the base VLA drives until the detector fires.
        if setting == "full" and self.handoff is None:
            while not info["critical_phase"] and not (term or trunc):
                obs, _, term, trunc, info = env.step(base.act(with_images(env, obs) if replans_next(base) else obs))
                steps += 1
                term = ended(term)
        elif setting == "full":
            # The learned handoff is asked at each base re-plan, where the cameras are rendered for
            # the VLA anyway, and the RL segment starts at the re-plan where it fires. A learned
            # reward does not look here: nothing before the handoff is stored.
            while not (term or trunc):
                if replans_next(base):
                    seen = with_images(env, obs)
                    if self.handoff(seen, env.instruction):
                        handoff_step = steps
                        break
                    action = base.act(seen)
                else:
                    action = base.act(obs)
                obs, _, term, trunc, info = env.step(action)
                steps += 1
                term = ended(term)
                if detector_step is None and info["critical_phase"]:
                    detector_step = steps
        pre_steps = steps
        human, next_decision = False, 0
        # The learned reward's measures (train / warmup): its step, and the privileged truth beside it.
        learned_step, false_success, true_success = None, False, False
        rendered: tuple[int, dict] | None = None  # (step, obs with cameras): one render per frame

        def seen_now() -> dict:
            nonlocal rendered
            if rendered is None or rendered[0] != steps:
                rendered = (steps, with_images(env, obs))
            return rendered[1]

        while not (term or trunc):
            # Chunk boundary: who drives, the RL state, the VLA reference chunk (Alg. 1 l.6-8).
            # The operator decides every DECISION_STEPS control steps whatever C is (= every
            # chunk for C=10), so the rule's patience and takeover lengths mean the same robot
            # time for the C=1 ablation and the single-step baselines.
            k = steps - pre_steps
            if k >= next_decision:
                human = mode == "train" and rule.at_chunk_boundary(info["task_state"])
                next_decision = (k // DECISION_STEPS + 1) * DECISION_STEPS
            # x and ref = R_t, the reference chunk aligned with this step. When the operator
            # drives, the stored reference of its steps is its executed action (the buffer does
            # that); R_t is still sampled because a window starting here runs past the takeover.
            if human and not store:
                x = ref = None
            else:
                x, ref = frozen.state_and_reference(seen_now(), base.sample_noise())
                if not human:
                    chunk = ref if mode == "warmup" else self.agent.act(x, ref, deterministic=mode == "eval")
            for k in range(C):
                if human:
                    a = self.teleop.act(obs)
                    rule.count_step()
                else:
                    a = chunk[k]
                obs, r, term, trunc, info = env.step(a)
                steps += 1
                if learned_reward:
                    # The learned +1 replaces the env's. It reads only frames the loop renders
                    # anyway: the stride offsets' x and each chunk's end (the next boundary's x),
                    # i.e. every `stride`-th step when C is a multiple of stride. A success is
                    # then seen at most stride - 1 steps late, at no extra render; every step
                    # would add a render and a VLA pass to every other step.
                    r = 0.0
                    true_success = true_success or bool(info["success"])
                    if not term and (k + 1 == C or buf.needs_x(steps - pre_steps)):
                        r, done = self._learned_reward(seen_now(), env.instruction)
                        if done:  # a success ends the episode as terminated, whatever the time limit
                            term, trunc, learned_step = True, False, steps
                            false_success = not info["success"]
                term = ended(term)
                if self.handoff is not None and detector_step is None and info["critical_phase"]:
                    detector_step = steps
                if store:
                    buf.add(x, a, ref, r, intervention=human)
                if term or trunc:
                    break
                # x and R_t only where a stored transition reads them (stride offsets): saves a
                # render and a VLA pass at every other step. At an offset R_t is a fresh VLA
                # sample at x_t, not the boundary's chunk shifted by the offset (issue 19): it is
                # exactly what the actor would be given at x_t (a VLA chunk sampled at that very
                # observation, entries 0..C-1), it works for every state encoder that offers
                # state_and_reference (the ResNet-10 ablations keep only C entries), and it costs
                # one action-expert pass per stride offset, small beside the learner's updates
                # (docs/rl.md). The shifted chunk would pair x_t with a plan made C-k steps earlier.
                if store and k + 1 < C and buf.needs_x(buf.episode_steps):
                    x, ref = frozen.state_and_reference(seen_now(), base.sample_noise())
                else:
                    x = ref = None
            if store and (term or trunc):
                # Truncated: bootstrap from x_T with the VLA's chunk there. Terminated (success or
                # failure): nothing after x_T is read for value, so no render/VLA call is spent on it.
                final_x = final_ref = None
                if trunc:
                    final_x, final_ref = frozen.state_and_reference(seen_now(), base.sample_noise())
                buf.end_episode(final_x, terminated=term, truncated=trunc, final_reference=final_ref)
            if mode == "train":
                self.after_chunk()
        dt = env.dt
        intervention_steps = rule.steps_used if mode == "train" else 0
        row = {"setting": setting, "success": bool(info["success"]), "failure": bool(info["failure"]),
               "steps": steps, "seconds": steps * dt, "critical_steps": steps - pre_steps,
               "critical_seconds": (steps - pre_steps) * dt,
               "interventions": rule.num_interventions if mode == "train" else 0,
               "intervention_steps": intervention_steps,
               # share of the RL segment the operator drove (the intervention rate over training)
               "intervention_rate": intervention_steps / max(1, steps - pre_steps),
               "wall_seconds": time.perf_counter() - t0, "seed": seed}
        if self.handoff is not None:  # the learned handoff's timing against the privileged detector
            row |= {"handoff_step": handoff_step, "detector_step": detector_step}
        if learned_reward:
            # false: the learned +1 came while info["success"] was False (RL is paid for a near miss);
            # missed: the env succeeded in the RL segment and the learned reward never fired
            row |= {"learned_success": learned_step is not None, "learned_success_step": learned_step,
                    "false_success": false_success, "missed_success": true_success and learned_step is None}
        return row


    def _learned_reward(self, seen: dict, instruction: str) -> tuple[float, bool]:
        # The frame's embeddings are the ones the RL token reads at this step (FrozenVLA.embed keeps
        # them): one backbone pass for both when the reward reads the same VLA.
        model = getattr(self.reward, "model", None)
        if hasattr(self.frozen, "embed") and getattr(model, "vla", None) is self.frozen.vla:
            return self.reward.from_embedding(*self.frozen.embed(seen))
        return self.reward(seen, instruction)


def make_rollout(task: str, vla: VLA, rl_token: RLToken, rlt_cfg: RLTConfig, setting: str,
                 env_overrides: dict, teleop_overrides: dict | None = None,
                 interventions: InterventionConfig | None = None, execute_steps: int = 20,
                 agent: RLTAgent | None = None, buffer: ChunkReplayBuffer | None = None,
                 state_factory: Callable[[str, int], Any] | None = None, handoff: Any = None,
                 reward: Any = None) -> Rollout:
    """`state_factory(instruction, chunk)` replaces FrozenVLA as the source of (x, reference)
    (the "w/o RL token" ablation reads ResNet-10 features instead); it must offer the same
    `state_dim`, `chunk`, `rl_state(obs)` and `state_and_reference(obs, noise)`. `handoff` /
    `reward`: the learned HandoffDetector / SuccessReward (rlt.autonomy; None: the detectors);
    with a learned reward the env keeps running past a true success, so that the reward ends it."""
    if reward is not None:
        env_overrides = {**env_overrides, "terminate_on_success": False}
    env = make_env(task, setting, image_size=vla.config.image_size, render=False, **env_overrides)
    frozen = (state_factory(env.instruction, rlt_cfg.chunk) if state_factory
              else FrozenVLA(vla, rl_token, env.instruction, rlt_cfg.chunk))
    if frozen.state_dim != rlt_cfg.state_dim:
        raise ValueError(f"RLTConfig.state_dim={rlt_cfg.state_dim} but the state encoder + proprio give {frozen.state_dim}")
    base = VLAPolicy(vla, execute_steps=execute_steps, instruction=env.instruction)
    teleop = make_teleop(env, TeleopConfig(**(teleop_overrides or {})), seed=0)
    rule = InterventionRule(task, interventions or InterventionConfig(enabled=False))
    agent = agent or RLTAgent(rlt_cfg)
    buffer = buffer or ChunkReplayBuffer(rlt_cfg.replay_capacity, rlt_cfg.state_dim, rlt_cfg.action_dim,
                                         rlt_cfg.chunk, rlt_cfg.stride, rlt_cfg.gamma)
    return Rollout(task, env, frozen, base, teleop, rule, agent, buffer, handoff=handoff, reward=reward)


def run_config(cfg: TrainOnlineConfig, rl_token: RLToken, seed: int, task: str = "",
               state_dim: int | None = None) -> RLTConfig:
    """The run's RLTConfig: `rlt` + the task's `task_rlt` overrides; x's width from the RL token
    (or `state_dim` of another state encoder), the seed from the run."""
    state_dim = rl_token.config.token_dim + PROPRIO_DIM if state_dim is None else state_dim
    base = cfg.rlt.to_dict() | cfg.task_rlt.get(task, {}) | {"state_dim": state_dim, "seed": seed}
    return RLTConfig.from_dict(base)


# --- warmup (Alg. 1 "t < N_warm") -----------------------------------------------------------


def collect_warmup(task: str, vla: VLA, rl_token: RLToken, cfg: WarmupConfig, rlt_cfg: RLTConfig,
                   log: Callable[[str], None] = print) -> dict:
    """Roll out the frozen VLA's reference chunks (C steps each, re-planned at every boundary,
    as the actor will) for >= cfg.steps control steps into a chunk replay buffer. Returns
    {"buffer": state_dict, "rows": per-episode rows, "robot_steps", "vla_hash", "rl_token_hash"}."""
    rlt_cfg = dataclasses.replace(rlt_cfg, state_dim=rl_token.config.token_dim + PROPRIO_DIM,
                                  replay_capacity=cfg.steps + 4 * rlt_cfg.chunk * 100)
    ro = make_rollout(task, vla, rl_token, rlt_cfg, cfg.setting, cfg.env)
    rows, robot_steps, ep = [], 0, 0
    while ro.buffer.num_steps < cfg.steps:
        row = ro.episode(WARMUP_SEED_BASE + 10_000 * cfg.seed + ep, cfg.setting, "warmup")
        robot_steps += row["steps"]
        rows.append({"task": task, "method": "base", "phase": "warmup", "episode": ep, **row})
        log(f"warmup {task} ep {ep}: success={row['success']} steps={row['steps']} "
            f"buffer steps={ro.buffer.num_steps}/{cfg.steps}")
        ep += 1
    ro.env.close()
    return {"buffer": ro.buffer.state_dict(), "rows": rows, "robot_steps": robot_steps,
            "vla_hash": getattr(vla, "checkpoint_hash", None), "rl_token_hash": getattr(rl_token, "checkpoint_hash", None)}


# --- checkpoints ------------------------------------------------------------------------------


def params_hash(cfg: TrainOnlineConfig, task: str, seed: int, vla_hash: str | None, rl_token_hash: str | None,
                warmup_hash: str | None, extra: dict | None = None) -> str:
    """What a run's results depend on: its full config (less the matrix lists, which only say
    which runs exist), task, seed and the hashes of the VLA, RL token and warmup data (`extra`:
    anything else a variant depends on, e.g. its method name and image encoder's hash)."""
    d = to_dict(cfg)
    d.pop("tasks"), d.pop("seeds")
    if d["learner"] == "sync":  # the synchronous loop is the one that always was: same hash as before
        d.pop("learner"), d.pop("async_max_lag")
    for k in ("handoff", "reward"):  # likewise the privileged detectors
        if d[k] == "detector":
            d.pop(k)
    blob = {"config": d, "task": task, "seed": seed, "vla": vla_hash, "rl_token": rl_token_hash,
            "warmup": warmup_hash, "format": CHECKPOINT_FORMAT}
    if extra:  # absent for plain RLT runs, so their hashes (and resumable checkpoints) are unchanged
        blob["extra"] = extra
    blob = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def load_checkpoint(path: Path) -> dict:
    # Our own file (numpy arrays, RNG states): weights_only would reject numpy's pickles.
    return torch.load(path, map_location="cpu", weights_only=False)


class RunInterrupted(RuntimeError):
    """Raised by `stop_after_episodes` (tests): the process 'dies' without a final checkpoint."""


# --- the online loop --------------------------------------------------------------------------


def train_online(cfg: TrainOnlineConfig, task: str, seed: int, vla: VLA, rl_token: RLToken,
                 checkpoint_path: str | Path, warmup: dict | None = None,
                 on_checkpoint: Callable[[dict], None] | None = None,
                 stop_after_episodes: int | None = None, log: Callable[[str], None] = print,
                 method: str = "rlt", state_factory: Callable[[str, int], Any] | None = None,
                 state_dim: int | None = None, extra_hash: dict | None = None, handoff: Any = None,
                 reward: Any = None) -> dict:
    """Run (or resume) one RLT training run; returns {"rows", "eval_rows", "summary"}.

    `method` labels the rows (ablations run this same loop under their variant's name);
    `state_factory`/`state_dim` swap the RL-token state for another encoder (see make_rollout);
    `extra_hash` enters the params hash. `handoff` / `reward`: the learned HandoffDetector /
    SuccessReward that `cfg.handoff` / `cfg.reward` "learned" need (rlt.runs.run_rlt loads them);
    their checkpoint hashes and thresholds enter the params hash.

    Resume policy: a checkpoint at `checkpoint_path` whose params hash equals this run's is
    resumed (a finished one just returns its rows); one with another hash is *not* resumed: the
    run starts fresh and says so, and its first checkpoint replaces the old file.
    `on_checkpoint(result)` is called after every checkpoint (the stage writes its Parquet then).
    """
    if cfg.eval_seed_set == "tuning" and seed not in TUNING_RUN_SEEDS:
        raise ValueError(f"train_online.eval_seed_set: tuning needs a run seed in {TUNING_RUN_SEEDS.start}-"
                         f"{TUNING_RUN_SEEDS.stop - 1} (the tuning range), got {seed}")
    for key, model in (("handoff", handoff), ("reward", reward)):
        if getattr(cfg, key) == "learned" and model is None:
            raise ValueError(f"train_online.{key}: learned needs the learned model "
                             f"(rlt.runs.run_rlt loads data/autonomy/<task>/{key}.pt)")
        if getattr(cfg, key) == "detector" and model is not None:
            raise ValueError(f"train_online.{key}: detector, but a learned {key} model was given")
    if reward is not None and warmup is not None:
        raise ValueError("train_online.reward: learned stores only the learned reward's +1, but the warmup "
                         "stage's buffer holds the privileged detector's rewards: pass no warmup buffer "
                         "(the run collects its own N_warm steps)")
    if handoff is not None or reward is not None:
        extra_hash = {**(extra_hash or {}), "autonomy": {k: _autonomy_hash(v) for k, v in
                                                         (("handoff", handoff), ("reward", reward)) if v is not None}}
    torch.set_num_threads(cfg.threads)
    rcfg = run_config(cfg, rl_token, seed, task, state_dim)
    vla_h, tok_h = getattr(vla, "checkpoint_hash", None), getattr(rl_token, "checkpoint_hash", None)
    if warmup is not None and (warmup.get("vla_hash"), warmup.get("rl_token_hash")) != (vla_h, tok_h):
        raise ValueError(f"warmup buffer was collected with VLA {str(warmup.get('vla_hash'))[:12]} / RL token "
                         f"{str(warmup.get('rl_token_hash'))[:12]}, this run uses {str(vla_h)[:12]} / {str(tok_h)[:12]}: "
                         f"rerun the warmup stage")
    run_hash = params_hash(cfg, task, seed, vla_h, tok_h, warmup.get("params_hash") if warmup else None, extra_hash)
    schedule = cfg.schedule(task)
    ckpt_path = Path(checkpoint_path)

    ro = make_rollout(task, vla, rl_token, rcfg, "critical", cfg.env, cfg.teleop, cfg.interventions,
                      cfg.approach_execute_steps or cfg.execute_steps, state_factory=state_factory,
                      handoff=handoff, reward=reward)
    agent, buf = ro.agent, ro.buffer
    rng = np.random.default_rng(seed)  # batch sampling
    s = {"episode": 0, "warmup_episode": 0, "learning": None, "robot_steps": 0, "data_steps": 0,
         "wall": 0.0, "rows": [], "eval_rows": [], "done": False}
    if warmup is not None:
        buf.extend(ChunkReplayBuffer.from_state_dict(warmup["buffer"]))
        s["robot_steps"], s["data_steps"] = int(warmup["robot_steps"]), buf.num_steps

    def save():
        learner.sync_state()  # async: the learner's agent and sampler, after it caught up
        # NaN (nothing measurable yet) as null: metrics.json stays strict JSON for DVC
        s["critic_health"] = {k: None if isinstance(v, float) and math.isnan(v) else v
                              for k, v in critic_health(agent, buf, seed=seed).items()}
        atomic_torch_save({"format": CHECKPOINT_FORMAT, "params_hash": run_hash, "task": task, "seed": seed,
                           "config": to_dict(cfg), "state": s, "agent": agent.state_dict(),
                           "buffer": buf.state_dict(), "rng": _rng_state(rng, ro)}, ckpt_path)
        if on_checkpoint:
            on_checkpoint(result())

    def result():
        return {"rows": s["rows"], "eval_rows": s["eval_rows"], "summary": summary()}

    def summary():
        return {"task": task, "seed": seed, "params_hash": run_hash, "episodes": s["episode"],
                "robot_seconds": s["robot_steps"] * ro.env.dt, "data_seconds": s["data_steps"] * ro.env.dt,
                "critic_updates": agent.num_critic_updates, "transitions": buf.num_added,
                "intervention_steps": buf.num_intervention_steps, "wall_seconds": s["wall"], "done": s["done"],
                # what ran, not what was asked: bf16 only where the CPU has it (rlt/rl/precision.py)
                "precision": "bf16" if agent.bf16 else "fp32", "cpu_capability": cpu_capability(),
                "critic_health": s.get("critic_health", {})}

    if ckpt_path.exists():
        ck = load_checkpoint(ckpt_path)
        if ck.get("params_hash") == run_hash:
            s = ck["state"]
            agent.load_state_dict(ck["agent"])
            buf.load_state_dict(ck["buffer"])
            _set_rng_state(ck["rng"], rng, ro)
            log(f"train_online {task}/{seed}: resuming {ckpt_path} at episode {s['episode']}/{len(schedule)}"
                f"{' (finished)' if s['done'] else ''}")
        else:
            log(f"train_online {task}/{seed}: {ckpt_path} has params hash {str(ck.get('params_hash'))[:12]}, this run "
                f"{run_hash[:12]}: NOT resuming it; starting fresh (the old checkpoint will be replaced)")
    if s["done"]:
        return result()

    wall0 = time.perf_counter() - s["wall"]
    # UTD: `utd_ratio` critic updates per stored transition since learning started, caught up
    # after every chunk (sync) or by the learner process (async). A NaN raises FloatingPointError
    # and stops the run with the last checkpoint intact.
    if cfg.learner == "async":
        learner = AsyncLearner(agent, buf, rng, rcfg, max_lag=cfg.async_max_lag, threads=cfg.threads)
    elif cfg.learner == "async_split":
        learner = SplitLearner(agent, buf, rng, rcfg, max_lag=cfg.async_max_lag, threads=cfg.threads)
    else:
        learner = SyncLearner(agent, buf, rng, rcfg)
    ro.after_chunk = learner.after_chunk

    def stored(row):
        s["robot_steps"] += row["steps"]
        s["data_steps"] += row["critical_steps"]
        s["wall"] = time.perf_counter() - wall0
        return {"cum_robot_seconds": s["robot_steps"] * ro.env.dt, "cum_critical_seconds": s["data_steps"] * ro.env.dt,
                "critic_updates": agent.num_critic_updates, "cum_wall_seconds": s["wall"]}

    # Warmup top-up (Alg. 1, t < N_warm): the VLA's reference chunks until N_warm steps are stored.
    while buf.num_steps < rcfg.warmup_steps:
        row = ro.episode(WARMUP_SEED_BASE + 10_000 * seed + s["warmup_episode"], "critical", "warmup")
        s["rows"].append(episode_row(task, method, seed, s["warmup_episode"], "warmup", row) | stored(row))
        s["warmup_episode"] += 1
    # Learning starts: a first burst on the warmup data, then the UTD budget counts from here.
    first = s["learning"] is None
    if first:  # state statistics from the warmup data, frozen from here on (RLTConfig.state_norm)
        agent.fit_state_normalization(_buffer_states(buf))
    s["learning"] = learner.start(s["learning"], cfg.initial_updates)
    if first:
        log(f"train_online {task}/{seed}: learning starts with {len(buf)} transitions, "
            f"{agent.num_critic_updates} initial updates ({cfg.learner} learner)")
    try:
        _train_episodes(cfg, task, seed, method, schedule, ro, s, learner, stored, save, log, stop_after_episodes)
        learner.sync_state()
    finally:
        learner.close()
    s["done"] = True
    s["wall"] = time.perf_counter() - wall0
    save()
    ro.env.close()
    if cfg.learner != "sync":  # the learner processes' own timing (benchmarks/online_speed.py)
        log(f"train_online {task}/{seed}: async learner {learner.stats}, rollout waited {learner.waited:.1f} s")
        return result() | {"learner": {**learner.stats, "waited_seconds": learner.waited,
                                       "catch_up_seconds": learner.caught_up}}
    return result()


def _autonomy_hash(part) -> dict:
    """What a learned handoff / reward's decisions depend on: its head's checkpoint hash and thresholds."""
    return {"model": getattr(part.model, "checkpoint_hash", None), "threshold": part.threshold,
            "consecutive": getattr(part, "consecutive", None)}


def _buffer_states(buf: ChunkReplayBuffer) -> np.ndarray:
    """Every state x the replay holds (x, and next_x where the transition bootstraps: a terminal
    one stores a zero placeholder there, which is no state): the warmup data at learning start."""
    d = buf.get(slice(0, len(buf)))
    return np.concatenate([d["x"], d["next_x"][d["terminal"] == 0]])


def _train_episodes(cfg, task, seed, method, schedule, ro, s, learner, stored, save, log, stop_after_episodes):
    """The training episodes of `train_online` (Alg. 1's outer loop), evaluation rounds and checkpoints."""
    agent = ro.agent
    while s["episode"] < len(schedule):
        ep, setting = s["episode"], schedule[s["episode"]]
        row = ro.episode(TRAIN_SEED_BASE + 10_000 * seed + ep, setting, "train")
        s["rows"].append(episode_row(task, method, seed, ep, "train", row) | stored(row))
        s["episode"] = ep + 1
        log(f"train_online {task}/{seed} ep {ep} [{setting}]: success={row['success']} steps={row['steps']} "
            f"interventions={row['interventions']} updates={agent.num_critic_updates} wall={s['wall']:.0f}s")
        final = s["episode"] == len(schedule)
        if s["episode"] % cfg.eval_every == 0 or final:
            learner.catch_up()  # async: evaluate the actor of exactly the budgeted updates
            # The final round: every setting of the schedule on eval_base's seeds and counts (50
            # critical, 20 full), so RLT and the base are compared on the same episodes.
            rounds = ([(st, cfg.final_eval_episodes if st == "critical" else cfg.final_eval_episodes_full)
                       for st in dict.fromkeys(schedule)] if final else [(setting, cfg.eval_episodes)])
            for st, n in rounds:
                s["eval_rows"] += evaluate_actor(ro, task, seed, st, n, s, method, cfg.eval_seed_set)
                ev = [r for r in s["eval_rows"] if r["train_episode"] == s["episode"] and r["setting"] == st]
                log(f"train_online {task}/{seed} eval after {s['episode']} episodes [{st}]: "
                    f"success {sum(r['success'] for r in ev)}/{len(ev)}, "
                    f"mean steps {np.mean([r['steps'] for r in ev]) if ev else float('nan'):.0f}")
        if stop_after_episodes is not None and s["episode"] >= stop_after_episodes:
            raise RunInterrupted(f"stopped after {s['episode']} episodes (no checkpoint written for them)")
        if s["episode"] % cfg.checkpoint_every == 0 and s["episode"] < len(schedule):
            save()


def evaluate_actor(ro: Rollout, task: str, seed: int, setting: str, n: int, s: dict, method: str = "rlt",
                   seed_set: str = "report") -> list[dict]:
    """Deterministic actor on eval_base's fixed seeds (or the tuning range); nothing stored, no interventions."""
    rows = []
    for i, es in enumerate(evaluation_seeds(setting, n, seed_set)):
        row = ro.episode(es, setting, "eval")
        rows.append(episode_row(task, method, seed, i, "eval", row) | {"train_episode": s["episode"],
                    "cum_robot_seconds": s["robot_steps"] * ro.env.dt,
                    "cum_critical_seconds": s["data_steps"] * ro.env.dt,
                    "critic_updates": ro.agent.num_critic_updates, "cum_wall_seconds": s["wall"]})
    return rows


def episode_row(task: str, method: str, seed: int, episode: int, phase: str, row: dict) -> dict:
    """The per-episode schema every method writes (RLT, ablations, baselines): labels first,
    then the episode's own fields; the env seed moves to `env_seed` (`seed` is the run's)."""
    r = dict(row)
    r["env_seed"] = r.pop("seed")
    return {"task": task, "method": method, "seed": seed, "setting": r.pop("setting"), "episode": episode,
            "phase": phase, **r}


def _rng_state(rng: np.random.Generator, ro: Rollout) -> dict:
    """Every RNG the run touches. Env, operator and VLA noise are re-seeded per episode and
    checkpoints fall between episodes, so only the sampler's and the agent's streams (in its
    state_dict) carry over; the rest is saved so a resume is exact even if that changes."""
    return {"sampler": rng.bit_generator.state, "numpy_global": np.random.get_state(),
            "python": random.getstate(), "torch": torch.get_rng_state(),
            "env": ro.env.np_random.bit_generator.state, "teleop": ro.teleop.rng.bit_generator.state,
            "vla_noise": ro.base.generator.get_state()}


def _set_rng_state(st: dict, rng: np.random.Generator, ro: Rollout) -> None:
    rng.bit_generator.state = st["sampler"]
    np.random.set_state(st["numpy_global"])
    random.setstate(st["python"])
    torch.set_rng_state(st["torch"])
    ro.env.np_random.bit_generator.state = st["env"]
    ro.teleop.rng.bit_generator.state = st["teleop"]
    ro.base.generator.set_state(st["vla_noise"])


def summarize_run(result: dict) -> dict:
    """Final-evaluation metrics of a run (success rate, throughput per 10 min, mean steps)."""
    from rlt.eval.metrics import summarize
    import pandas as pd

    out = dict(result["summary"])
    ev = pd.DataFrame(result["eval_rows"])
    if len(ev):
        last = ev[ev["train_episode"] == ev["train_episode"].max()]
        out["final_eval"] = {r["setting"]: r for r in summarize(last).to_dict("records")}
    tr = pd.DataFrame(result["rows"])
    if len(tr):
        t = tr[tr["phase"] == "train"]
        out["train_success_rate"] = float(t["success"].mean()) if len(t) else math.nan
        out["train_interventions"] = int(t["interventions"].sum()) if len(t) else 0
        if len(t) and "intervention_steps" in t and "critical_steps" in t:
            # the operator's share of the RL-segment steps, over the run and episode by episode
            # (the report's intervention rate over training)
            out["train_intervention_rate"] = float(t["intervention_steps"].sum() / max(1, t["critical_steps"].sum()))
            out["intervention_rate_by_episode"] = [float(v) for v in
                                                   t["intervention_steps"] / t["critical_steps"].clip(lower=1)]
        # Online-RL speed as benchmarks/online_speed.py measures it: the training episodes'
        # robot time over their wall time, the learner's in-episode updates included (not an
        # async learner's catch-ups before evaluations and checkpoints, nor DAgger's fine-tuning
        # rounds, which run between episodes). Not robot_seconds / wall_seconds: robot_seconds
        # also counts the warmup stage's data, and wall_seconds the evaluation rounds.
        if len(t) and t["wall_seconds"].sum() > 0:
            out["robot_seconds_per_wall_second"] = float(t["seconds"].sum() / t["wall_seconds"].sum())
        if len(t) and "false_success" in t:  # the learned reward's errors while RL trained on it
            out["train_learned_successes"] = int(t["learned_success"].sum())
            out["train_false_successes"] = int(t["false_success"].sum())
            out["train_missed_successes"] = int(t["missed_success"].sum())
    return out
