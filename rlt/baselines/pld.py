"""PLD baseline (paper Sec. V-B; App. "baselines"; Xiao et al. 2025, Probe-Learn-Distill without
the distill step): a single-step residual SAC policy on top of the frozen VLA, its critic
pretrained with Cal-QL on base-policy rollouts.

    base     the frozen VLA as deployed (rlt.vla.policy.VLAPolicy: a 50-step chunk, its first
             `execute_steps` = 10 actions open loop, then re-plan: eval_base's and RLT's cadence,
             rlt/baselines/common.py); a_base = the current chunk step;
    action   a = clip(a_base + residual_scale * u, -1, 1), u in (-1, 1) from a tanh-Gaussian
             residual actor pi(u | x, a_base) whose mean starts at exactly 0 (a = a_base);
             residual_scale = 0 executes the base VLA's actions exactly (tested);
    state    x = (RL token, normalized proprio) from rlt.rl.online.FrozenVLA.rl_state (`state:
             rl_token`, the default) or the normalized proprio alone (`state: proprio`), plus
             a_base; the critic scores the executed action, Q((x, a_base), a) (see sac.py);
    probe    `pretrain_episodes` (paper: 50) episodes of the base policy from the critical-phase
             reset, every step stored with its Monte-Carlo return (collect_pld_rollouts; a stage
             may run it once and pass the result in);
    pretrain the per-feature statistics of x (SACConfig.state_norm "standardize") are fitted
             on the rollouts' states and frozen for the run; then `pretrain_updates` Cal-QL updates
             of the critic on those rollouts (the paper pretrains the critic; `pretrain_actor` also
             trains the residual actor, as in full Cal-QL);
    learn    `episodes_critical` training episodes from the critical-phase reset, interventions
             every `decision_every` (=10) steps as for RLT and HIL-SERL (operator actions are
             executed and stored, the VLA keeps stepping its chunk meanwhile so a_base stays
             defined); after every control step the learner catches up to `utd_ratio` critic
             updates per stored online transition, batches 50/50 base rollouts / online data
             (RLPD-style), plain SAC unless `online_cql_alpha` > 0 (Cal-QL's own fine-tuning
             keeps the term);
    eval     every `eval_every` episodes `eval_episodes`, and after the last a final round of
             `final_eval_episodes` (50 = RLT's final round and eval_base's count): the residual's
             mean, no interventions, nothing stored, on eval_base's seeds (evaluation_seeds).

Why the RL token as PLD's state: the question the paper's comparison asks is single-step
residual RL versus RLT's chunked actor on the same VLA; giving PLD the same VLA representation
RLT has (z_rl + proprio, the same FrozenVLA call) isolates that difference, where the original
PLD gives its residual actor an observation encoding of its own. `state: proprio` is the cheap
alternative (no rendering or VLA pass between re-plans) and shows what the VLA features add.

Compute at the defaults (one core; measured on this 2-core machine at a load of ~3, an idle core
is ~1.7x faster): a control step with the RL-token state costs ~12 ms idle (physics 0.8, rendering
2.6, VLA backbone + RL token 7.7, the base's re-plan every 20 steps ~0.9, actor 0.3; re-planning
every 10 steps since 2026-12-18 doubles that ~0.9, computed, not measured) and 20-30 ms
loaded; a learner update (x of 156 + a_base 14) ~20 ms loaded, a Cal-QL update (4 sampled actions
of each of the 3 kinds) ~100-140 ms loaded. `utd_ratio=0.5` keeps the 20 training episodes + 4
evaluation rounds of 10 at ~6-10 min idle (10: every episode to the 12 s limit). On top: the 50
probe rollouts, ~50 x (steps per episode) x 12 ms (~4-5 min idle at the base VLA's ~40% success),
and 1000 Cal-QL updates, ~1-2 min; `collect_pld_rollouts` can run as its own stage (like
`warmup`). Measured (loaded): episodes_critical=2, eval_episodes=2 with 5 probe rollouts took
228 s: probe 42 s (2096 steps), Cal-QL 139 s, 2 episodes 26 s (797 steps), evaluation 19 s.
The final round has 50 episodes since 2026-12-18 (issue 19): 80 evaluation episodes per default
run instead of 40.
`state: proprio` drops the per-step rendering and VLA pass (~2.5 ms a step).

Weaker than the original PLD: no distillation back into the VLA (not part of the paper's
comparison); no hybrid "base first, residual later" rollouts (a data-collection device for the
distill step); the Cal-QL pretraining runs 1000 updates (sized for one core), far fewer than
offline-RL pretraining usually gets, and single-step TD at 50 Hz moves a sparse reward back only
slowly (measured: after 600 updates Q of the data still tracks its MC return only loosely).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from rlt.baselines.common import (BASE_EXECUTE_STEPS, FINAL_EVAL_EPISODES, check_env_teleop, data_states,
                                  train_and_evaluate)
from rlt.baselines.sac import SACAgent, SACConfig
from rlt.baselines.step_replay import StepReplayBuffer, sample_mixed
from rlt.config import check_ints
from rlt.envs.base import PROPRIO_DIM
from rlt.envs.registry import make_env, make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.online import DECISION_STEPS, FrozenVLA, episode_row, replans_next, with_images
from rlt.vla.policy import VLAPolicy

METHOD = "pld"
STATES = ("rl_token", "proprio")
PLD_ROLLOUT_SEED_BASE = 4_000_000  # disjoint from training (2M), warmup (3M) and evaluation seeds


@dataclass
class PLDConfig:
    """`pld` section of params.yaml (one run = one task x seed)."""

    sac: SACConfig = field(default_factory=SACConfig)  # state_dim, seed, residual(_scale) are set by the run
    residual_scale: float = 0.1  # a = clip(a_base + residual_scale * u); demo/VLA deltas are ~0.1-0.2
    #   per dim, so the residual can roughly double or cancel a step; 0 = the base VLA exactly
    state: str = "rl_token"  # "rl_token": x = (z_rl, proprio) from FrozenVLA; "proprio": proprio only
    pretrain_episodes: int = 50  # base-policy rollouts for the Cal-QL critic (paper: 50)
    pretrain_updates: int = 1000  # Cal-QL updates on them before the first online episode
    pretrain_cql_alpha: float = 0.01  # Cal-QL weight in pretraining. Q lies in [0, 1] here (sparse +1)
    #   and CQL lifts Q of data actions by ~alpha/2 per backup. Measured on 4 Ethernet base rollouts
    #   (MC return mean 0.10), 600 updates: 0.1 -> Q(data) ~1.0 everywhere, no correlation with MC
    #   left; 0.01 -> Q(data) 0.03 while Q of uniform random actions falls to ~-37; 0 -> Q(random)
    #   = Q(data). (Cal-QL's 5 was for rewards scaled to +-5.)
    pretrain_actor: bool = False  # also train the residual actor during pretraining (full Cal-QL)
    online_cql_alpha: float = 0.0  # Cal-QL weight online; 0 = plain SAC (RLPD-style)
    offline_fraction: float = 0.5  # share of each online batch from the base rollouts (RLPD: 0.5)
    episodes_critical: int = 20  # training episodes from the critical-phase reset (RLT's budget)
    utd_ratio: float = 0.5  # critic updates per stored online transition (see module docstring)
    execute_steps: int = BASE_EXECUTE_STEPS  # base VLA: chunk prefix executed before re-planning
    #   (10: train_online.execute_steps, = eval_base's and RLT's reference cadence; was 20)
    decision_every: int = DECISION_STEPS  # control steps between intervention decisions (RLT's chunk C)
    eval_every: int = 5  # training episodes between evaluation rounds (and one at the end)
    eval_episodes: int = 10  # deterministic-policy episodes per intermediate round (the first of eval_base's seeds)
    final_eval_episodes: int = FINAL_EVAL_EPISODES  # episodes of the final round: RLT's / eval_base's 50 seeds
    replay_capacity: int = 50_000  # online transitions (a 20-episode run stores <= 12000)
    interventions: InterventionConfig = field(default_factory=InterventionConfig)
    env: dict[str, Any] = field(default_factory=dict)  # rlt.envs.base.EnvConfig overrides
    teleop: dict[str, Any] = field(default_factory=dict)  # TeleopConfig overrides for the operator
    threads: int = 1  # torch threads

    def __post_init__(self):
        check_ints(self, 0, "pretrain_episodes", "pretrain_updates", "episodes_critical", "eval_episodes",
                   "final_eval_episodes")
        check_ints(self, 1, "execute_steps", "decision_every", "eval_every", "replay_capacity", "threads")
        for k in ("residual_scale", "pretrain_cql_alpha", "online_cql_alpha", "utd_ratio"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"PLDConfig.{k} must be >= 0, got {getattr(self, k)!r}")
        if not 0.0 <= self.offline_fraction <= 1.0:
            raise ValueError(f"PLDConfig.offline_fraction must be in [0, 1], got {self.offline_fraction!r}")
        if self.state not in STATES:
            raise ValueError(f"PLDConfig.state must be one of {STATES}, got {self.state!r}")
        check_env_teleop("PLDConfig", self.env, self.teleop)

    def sac_config(self, state_dim: int, seed: int) -> SACConfig:
        """The run's SACConfig: residual mode at `residual_scale`, x's width, the run's seed."""
        return dataclasses.replace(self.sac, state_dim=state_dim, seed=seed, residual=True,
                                   residual_scale=self.residual_scale)


class PLDState:
    """x for the residual policy: FrozenVLA.rl_state (z_rl, normalized proprio), or the proprio
    alone normalized by the VLA's statistics."""

    def __init__(self, kind: str, vla, rl_token, instruction: str):
        self.kind = kind
        if kind == "rl_token":
            self.frozen = FrozenVLA(vla, rl_token, instruction, chunk=1)
            self.state_dim = self.frozen.state_dim
        else:
            self.mean = vla.proprio_mean.detach().cpu().numpy().astype(np.float32)
            self.std = vla.proprio_std.detach().cpu().numpy().astype(np.float32)
            self.state_dim = PROPRIO_DIM

    @property
    def needs_images(self) -> bool:
        return self.kind == "rl_token"

    def __call__(self, obs: dict) -> np.ndarray:
        if self.kind == "rl_token":
            return self.frozen.rl_state(obs)
        return ((np.asarray(obs["proprio"], np.float32) - self.mean) / self.std).astype(np.float32)


# --- one episode ---------------------------------------------------------------------------------


@dataclass
class PLDRollout:
    task: str
    env: Any
    state: PLDState
    base: VLAPolicy
    teleop: Any
    rule: InterventionRule
    agent: SACAgent
    decision_every: int = 10
    after_step: Callable[[], None] = lambda: None  # the learner (train mode)

    def observe(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        """(x, a_base) at this observation; renders only when the state or a re-plan reads images.
        Advances the base policy by one step of its chunk."""
        o = with_images(self.env, obs) if self.state.needs_images or replans_next(self.base) else obs
        return self.state(o), self.base.act(o)

    def episode(self, seed: int, mode: str, buffer: StepReplayBuffer | None = None,
                actions_out: list | None = None) -> dict:
        """mode "probe" (the base policy's actions, stored in `buffer`), "train" (residual policy +
        interventions, stored in `buffer`, learner runs) or "eval" (residual mean, nothing stored)."""
        env, rule, train, store = self.env, self.rule, mode == "train", mode != "eval"
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed, options={"setting": "critical"})
        self.base.reset(seed=seed)  # per-episode flow noise: the same chunks as eval_base for this seed
        self.teleop.reset(seed=seed)
        rule.reset()
        x, a_base = self.observe(obs)
        steps, term, trunc, human = 0, False, False, False
        while not (term or trunc):
            if train and steps % self.decision_every == 0:
                human = rule.at_chunk_boundary(info["task_state"])
            if human:
                a = np.asarray(self.teleop.act(obs), np.float32)
                rule.count_step()
            elif mode == "probe":
                a = a_base
            else:
                a = self.agent.act(x, a_base, deterministic=mode == "eval")
            if actions_out is not None:
                actions_out.append(np.array(a, copy=True))
            obs, r, term, trunc, info = env.step(a)
            steps += 1
            if term or (trunc and not store):
                x_next, b_next = x, a_base  # never read: no bootstrap after termination, no next act
            else:
                x_next, b_next = self.observe(obs)
            if store:
                buffer.add(x, a, r, x_next, term, base_action=a_base, next_base_action=b_next, intervention=human)
            if train:
                self.after_step()
            x, a_base = x_next, b_next
        if store:
            buffer.end_episode()
        return {"setting": "critical", "success": bool(info["success"]), "failure": bool(info["failure"]),
                "steps": steps, "seconds": steps * env.dt, "critical_steps": steps,
                "critical_seconds": steps * env.dt,
                "interventions": rule.num_interventions if train else 0,
                "intervention_steps": rule.steps_used if train else 0,
                "wall_seconds": time.perf_counter() - t0, "seed": seed}


def make_pld_rollout(cfg: PLDConfig, task: str, seed: int, vla, rl_token) -> PLDRollout:
    env = make_env(task, "critical", image_size=vla.config.image_size, render=False, **cfg.env)
    state = PLDState(cfg.state, vla, rl_token, env.instruction)
    agent = SACAgent(cfg.sac_config(state.state_dim, seed))
    base = VLAPolicy(vla, execute_steps=cfg.execute_steps, instruction=env.instruction)
    return PLDRollout(task, env, state, base, make_teleop(env, TeleopConfig(**cfg.teleop), seed=0),
                      InterventionRule(task, cfg.interventions), agent, cfg.decision_every)


def _offline_buffer(cfg: PLDConfig, ro: PLDRollout) -> StepReplayBuffer:
    capacity = max(1, cfg.pretrain_episodes * ro.env.time_limit_steps)
    return StepReplayBuffer(capacity, ro.state.state_dim, ro.agent.cfg.action_dim, ro.agent.cfg.gamma,
                            with_base_action=True)


def _provenance(cfg: PLDConfig, vla, rl_token) -> dict:
    """What probe rollouts depend on (besides the seed): checked when a run is handed them."""
    return {"state": cfg.state, "pretrain_episodes": cfg.pretrain_episodes, "execute_steps": cfg.execute_steps,
            "env": dict(cfg.env), "gamma": cfg.sac.gamma, "vla_hash": getattr(vla, "checkpoint_hash", None),
            "rl_token_hash": getattr(rl_token, "checkpoint_hash", None)}


# --- probe: base-policy rollouts -----------------------------------------------------------------


def collect_pld_rollouts(cfg: PLDConfig, task: str, seed: int, vla, rl_token, log: Callable[[str], None] = print,
                         ro: PLDRollout | None = None) -> dict:
    """`pretrain_episodes` base-VLA episodes from the critical-phase reset, every control step
    stored (x, a_base, reward, x', MC return), on seeds PLD_ROLLOUT_SEED_BASE + 10_000 * seed + ep.
    Returns {"buffer": state_dict, "rows", "robot_steps", "seed", "provenance"} (what train_pld's
    `rollouts` takes; a stage may collect them once per task and share them across run seeds)."""
    torch.set_num_threads(cfg.threads)
    ro = ro or make_pld_rollout(cfg, task, seed, vla, rl_token)
    buf = _offline_buffer(cfg, ro)
    rows, robot_steps, wall0 = [], 0, time.perf_counter()
    for ep in range(cfg.pretrain_episodes):
        row = ro.episode(PLD_ROLLOUT_SEED_BASE + 10_000 * seed + ep, "probe", buffer=buf)
        robot_steps += row["steps"]
        rows.append(episode_row(task, METHOD, seed, ep, "pretrain", row) | {
            "cum_robot_seconds": robot_steps * ro.env.dt, "cum_critical_seconds": robot_steps * ro.env.dt,
            "critic_updates": 0, "cum_wall_seconds": time.perf_counter() - wall0})
        log(f"pld {task}/{seed} probe ep {ep}: success={row['success']} steps={row['steps']} "
            f"wall={time.perf_counter() - wall0:.0f}s")
    return {"buffer": buf.state_dict(), "rows": rows, "robot_steps": robot_steps, "seed": seed,
            "provenance": _provenance(cfg, vla, rl_token)}


# --- the run -------------------------------------------------------------------------------------


def train_pld(cfg: PLDConfig, task: str, seed: int, vla, rl_token, log: Callable[[str], None] = print,
              progress: Callable[[dict], None] | None = None, rollouts: dict | None = None) -> dict:
    """One PLD run; returns {"rows", "eval_rows", "summary", "agent"}.

    `rollouts`: the result of collect_pld_rollouts for this task (collected here, on this run's
    seed, if None); it must match the VLA, RL token, state kind, gamma, env overrides, probe
    episodes and execute_steps (ValueError otherwise).
    `progress(result)` is called after every training episode with the result so far."""
    torch.set_num_threads(cfg.threads)
    wall0 = time.perf_counter()
    ro = make_pld_rollout(cfg, task, seed, vla, rl_token)
    agent, dt = ro.agent, ro.env.dt
    if rollouts is None:
        rollouts = collect_pld_rollouts(cfg, task, seed, vla, rl_token, log, ro=ro)
    want, got = _provenance(cfg, vla, rl_token), rollouts.get("provenance", {})
    diff = {k: (got.get(k), v) for k, v in want.items() if got.get(k) != v}
    if diff:
        raise ValueError(f"PLD rollouts do not match this run (collected, this run): {diff}; recollect them")
    offline = _offline_buffer(cfg, ro)
    offline.load_state_dict(rollouts["buffer"])
    online = StepReplayBuffer(cfg.replay_capacity, ro.state.state_dim, agent.cfg.action_dim, agent.cfg.gamma,
                              with_base_action=True)
    rng = np.random.default_rng(seed)  # batch sampling
    s = {"episode": 0, "robot_steps": int(rollouts["robot_steps"]), "rows": list(rollouts["rows"]),
         "eval_rows": [], "done": False}

    # x's statistics from the base rollouts, the data learning starts on, frozen from here on
    # (SACConfig.state_norm); then Cal-QL critic pretraining on them (Q of policy actions bounded
    # below by MC returns).
    if len(offline) >= 2:
        agent.fit_state_normalization(data_states(offline.get(slice(0, len(offline)))))
    t_pre, pre_info = time.perf_counter(), {}
    for _ in range(cfg.pretrain_updates if len(offline) else 0):
        pre_info = agent.update(offline.sample(agent.cfg.batch_size, rng), cql_alpha=cfg.pretrain_cql_alpha,
                                update_actor=cfg.pretrain_actor)
    log(f"pld {task}/{seed}: {len(offline)} base-rollout transitions, {agent.num_critic_updates} Cal-QL updates "
        f"({time.perf_counter() - t_pre:.0f}s): q={pre_info.get('critic/q', float('nan')):.3f} "
        f"cql gap={pre_info.get('cql/gap', float('nan')):.3f}")
    start = {"added": online.num_added, "updates": agent.num_critic_updates}

    def learner_step():
        owed = int(cfg.utd_ratio * (online.num_added - start["added"])) - (agent.num_critic_updates - start["updates"])
        for _ in range(owed):  # FloatingPointError on NaN names the network and the quantity
            agent.update(sample_mixed(offline, online, agent.cfg.batch_size, rng, cfg.offline_fraction),
                         cql_alpha=cfg.online_cql_alpha)

    ro.after_step = learner_step

    def cum():
        return {"cum_robot_seconds": s["robot_steps"] * dt, "cum_critical_seconds": s["robot_steps"] * dt,
                "critic_updates": agent.num_critic_updates, "cum_wall_seconds": time.perf_counter() - wall0}

    def result():
        return {"rows": s["rows"], "eval_rows": s["eval_rows"], "summary": {
            "task": task, "seed": seed, "method": METHOD, "episodes": s["episode"],
            "robot_seconds": s["robot_steps"] * dt, "data_seconds": s["robot_steps"] * dt,
            "pretrain_episodes": len(rollouts["rows"]), "offline_transitions": len(offline),
            "critic_updates": agent.num_critic_updates, "actor_updates": agent.num_actor_updates,
            "pretrain_updates": start["updates"], "transitions": online.num_added,
            "intervention_steps": online.num_intervention_steps, "state": cfg.state,
            "state_dim": ro.state.state_dim, "residual_scale": cfg.residual_scale, "alpha": agent.alpha,
            "wall_seconds": time.perf_counter() - wall0, "done": s["done"]}}

    train_and_evaluate(METHOD, task, seed, s, cfg.episodes_critical, cfg.eval_every, cfg.eval_episodes,
                       train_episode=lambda env_seed: ro.episode(env_seed, "train", buffer=online),
                       eval_episode=lambda env_seed: ro.episode(env_seed, "eval"), cum=cum,
                       status=lambda: f"updates={agent.num_critic_updates} alpha={agent.alpha:.3g} "
                                      f"wall={time.perf_counter() - wall0:.0f}s",
                       log=log, progress=(lambda: progress(result())) if progress else None,
                       final_eval_episodes=cfg.final_eval_episodes)
    s["done"] = True
    ro.env.close()
    return result() | {"agent": agent.state_dict()}
