"""DSRL baseline (Wagenmaker et al. 2025, "Steering Your Diffusion Policy with Latent Space RL";
paper Sec. V-B and App. "baselines"): online RL in the frozen VLA's flow-noise space.

The VLA generates a chunk by integrating its flow from an initial noise x_1 (H=50 x 14,
normalized units). DSRL's policy does not output actions; it outputs that noise:

    latent action  w = noise_scale * a,  a = tanh-actor(x) in [-1, 1]^14   (ONE 14-vector)
    initial noise  x_1 = w repeated over the H steps of the chunk  ("(1, 32) latent action
                   repeated 50 times" in the paper; our VLA's action_dim is 14)
    executed       the first `execute_steps` (10 = RLT's C) actions of VLA.sample_chunk(obs, x_1),
                   then the policy decides again (same decision rate as RLT).

So exploration stays inside what the frozen VLA can generate ("explores among its modes").
The state is RLT's, x = (RL token, normalized proprio) from the frozen VLA (FrozenVLA), and one
backbone pass per decision feeds both x and the action expert (`NoiseSteeredVLA`).

Noise-space agent: `rlt.rl.agent.RLTAgent` with chunk=1, action_dim=14 (the latent), no reference input and
beta=0, i.e. a TD3-style twin-critic actor-critic over the latent a (the original DSRL uses
SAC; here TD3 with a fixed Gaussian exploration std `actor_std` in a's units). Its transitions
live in a `ChunkReplayBuffer` with chunk=stride=1: one transition per decision, reward = the
discounted in-chunk return sum_k gamma^k r_{t+k} of the executed steps (sparse +1 at success),
discount gamma^execute_steps, terminal on success/failure.

Loop, like RLT's (rlt/rl/online.py):
    warmup: `warmup_steps` control steps with random latents w ~ N(0, warmup_noise_std^2 I)
            (clipped to +-noise_scale) fill the replay: Gaussian noise like the unsteered VLA's,
            but repeated over the chunk;
    learning starts: the per-feature statistics of x (RLTConfig.state_norm "standardize") are
            fitted on the warmup states and frozen for the run (saved with the agent), as
            train_online does for RLT; then `initial_updates` updates on the warmup data before
            the actor first acts;
    training episodes (critical-phase reset): the same intervention rule as RLT at every
            decision (InterventionRule.at_chunk_boundary); the operator drives `execute_steps`
            control steps per takeover decision and its actions are executed;
            after every decision the learner catches up to `utd_ratio` critic updates per
            stored transition;
    evaluation every `eval_every` episodes (`eval_episodes`) and a final round of
            `final_eval_episodes` (50 = RLT's final round and eval_base's count) at the end:
            deterministic actor (mean latent), no interventions, on eval_base's fixed seeds
            (rlt.rl.online.evaluation_seeds).

Interventions and the noise space: the operator's actions have no noise latent (the VLA need
not be able to generate them at all, and inverting the flow would be a fit, not an observation).
So intervened segments are NOT stored. At a takeover the open noise-space segment is closed as
truncated, bootstrapping from the state where the operator took over; after the hand-back a new
segment starts. The operator therefore changes which states DSRL sees (it rescues episodes and
gets it unstuck) but never enters its targets: operator successes give DSRL no reward.

Repeated noise and this VLA (measured, Ethernet VLA, critical phase, eval seeds 1_000_000..+9,
10-step prefixes, latent w ~ N(0, std^2 I) drawn per decision): the plain VLA (i.i.d. noise over
the chunk) succeeded 3/10 with no failures; repeated latents with std 0.25: 1/10 success, 0
failures; 0.5: 0/10, 1 failure; 0.75: 0/10, 7 failures; 1.0: 0/6, 6 failures (the right gripper
command turns negative and the plug drops); w = 0: 0/6, all timeouts. So repeated noise is far
from what this flow was trained on (as DSRL users reported for fine-tuned flow policies). A short
run (2 training episodes) with bound 1 / warmup std 0.5 had 0 successes in 9 warmup episodes and
its actor then dropped the plug in evaluation; with bound 0.5 / std 0.25, 1 warmup success and no
drops. Hence the defaults `noise_scale` 0.5, `warmup_noise_std` 0.25: DSRL explores the region of
noise where this VLA stays competent. `latent_steps` > 1 gives a wider latent (a variant for
checking this, not the paper's baseline).

Restrictions (documented, not hidden): training and evaluation run from the critical-phase reset
only (the paper's baseline comparison is the Ethernet critical phase); no checkpoint/resume
(a default run takes minutes); a decision cut short by a time limit that is not a multiple of
`execute_steps` is discounted as a full one (never happens with the defaults: 600 = 60 x 10).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from rlt.baselines.common import FINAL_EVAL_EPISODES, check_env_teleop, data_states, round_seeds
from rlt.config import check_ints
from rlt.config import to_dict
from rlt.envs.registry import make_env, make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.online import TRAIN_SEED_BASE, WARMUP_SEED_BASE, FrozenVLA, episode_row, with_images
from rlt.rl.replay import ChunkReplayBuffer
from rlt.rl_token.model import RLToken
from rlt.utils import set_seed
from rlt.vla.model import VLA
from rlt.vla.policy import obs_to_batch

METHOD = "dsrl"


@dataclass
class DSRLConfig:
    """`dsrl` section of params.yaml (one run = one task x seed). Budget defaults = RLT's."""

    # --- budget / schedule (RLT's) ---
    episodes_critical: int = 20  # training episodes from the critical-phase reset
    warmup_steps: int = 5000  # control steps of random-latent rollouts before learning (RLT: N_warm = 5000)
    initial_updates: int = 500  # learner updates on the warmup data before the actor first acts
    eval_every: int = 5  # training episodes between evaluation rounds (plus one at the end)
    eval_episodes: int = 10  # deterministic-actor episodes per intermediate round (the first of eval_base's seeds)
    final_eval_episodes: int = FINAL_EVAL_EPISODES  # episodes of the final round: RLT's / eval_base's 50 seeds
    # --- the noise-space action ---
    execute_steps: int = 10  # control steps of each steered chunk executed before deciding again (RLT's C)
    noise_scale: float = 0.5  # |w_d| <= noise_scale: w = noise_scale * tanh-actor output (DSRL's action
    #   bound). Measured on the Ethernet VLA (module docstring): repeated noise of std >= 0.75 makes it
    #   open the gripper and drop the plug, so the bound is 0.5, not DSRL's usual 1-2.5
    warmup_noise_std: float = 0.25  # warmup latents w ~ N(0, std^2 I), clipped to +-noise_scale
    latent_steps: int = 1  # rows of the latent: w is (latent_steps, action_dim), each row repeated over
    #   H / latent_steps consecutive steps. 1 = the paper's "(1, 32) repeated 50 times"; H = the full
    #   noise space (a variant, not the paper's baseline)
    # --- agent (RLTAgent with chunk=1, no reference, beta=0: TD3 in noise space) ---
    gamma: float = 0.99  # per control step; a decision of n steps backs up gamma^n
    hidden_dims: tuple[int, ...] = (256, 256)  # actor and critic MLPs (RLT's)
    actor_std: float = 0.2  # exploration std of the Gaussian actor in a's [-1, 1] units (x noise_scale in w)
    target_noise_std: float = 0.2  # TD3 target-policy smoothing noise on a'
    target_noise_clip: float = 0.5  # |target noise| clipped here
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    tau: float = 0.005  # Polyak rate of the target critics
    grad_clip: float = 10.0
    batch_size: int = 256
    critic_updates_per_actor_update: int = 2
    utd_ratio: int = 20  # critic updates per stored transition (= per decision of execute_steps steps;
    #   RLT does 5 per stride-2 transition = 25 per 10 control steps)
    replay_capacity: int = 100_000  # latent transitions
    # --- human in the loop, env ---
    interventions: InterventionConfig = field(default_factory=InterventionConfig)  # RLT's rule and budget
    env: dict[str, Any] = field(default_factory=dict)  # rlt.envs.base.EnvConfig overrides
    teleop: dict[str, Any] = field(default_factory=dict)  # TeleopConfig overrides for the operator
    threads: int = 1  # torch threads

    def __post_init__(self):
        self.hidden_dims = tuple(int(h) for h in self.hidden_dims)
        check_ints(self, 0, "episodes_critical", "warmup_steps", "initial_updates", "eval_episodes",
                   "final_eval_episodes")
        check_ints(self, 1, "eval_every", "execute_steps", "latent_steps", "batch_size",
                   "critic_updates_per_actor_update", "utd_ratio", "replay_capacity", "threads")
        for k in ("noise_scale", "actor_lr", "critic_lr", "grad_clip"):
            if not getattr(self, k) > 0:
                raise ValueError(f"DSRLConfig.{k} must be > 0, got {getattr(self, k)!r}")
        for k in ("warmup_noise_std", "actor_std", "target_noise_std", "target_noise_clip"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"DSRLConfig.{k} must be >= 0, got {getattr(self, k)!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"DSRLConfig.gamma must be in (0, 1], got {self.gamma!r}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"DSRLConfig.tau must be in (0, 1], got {self.tau!r}")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(f"DSRLConfig.hidden_dims must be a non-empty tuple of ints >= 1, got {self.hidden_dims!r}")
        check_env_teleop("DSRLConfig", self.env, self.teleop)

    def agent_config(self, state_dim: int, action_dim: int, seed: int) -> RLTConfig:
        """The noise-space agent: RLTAgent over one latent 'step' (chunk=stride=1), no reference
        pass-through, no BC term (there is no reference in noise space)."""
        return RLTConfig(state_dim=state_dim, action_dim=action_dim, chunk=1, stride=1,  # action_dim: the latent's
                         gamma=self.gamma ** self.execute_steps, hidden_dims=self.hidden_dims,
                         actor_std=self.actor_std, use_reference_in_actor=False, beta=0.0, reference_dropout=0.0,
                         target_noise_std=self.target_noise_std, target_noise_clip=self.target_noise_clip,
                         actor_lr=self.actor_lr, critic_lr=self.critic_lr, grad_clip=self.grad_clip, tau=self.tau,
                         batch_size=self.batch_size,
                         critic_updates_per_actor_update=self.critic_updates_per_actor_update,
                         utd_ratio=self.utd_ratio, replay_capacity=self.replay_capacity,
                         warmup_steps=self.warmup_steps, seed=seed)


# --- the frozen VLA, steered through its initial noise ----------------------------------------


class NoiseSteeredVLA:
    """The frozen VLA + RL token as DSRL's environment interface.

    `observe(obs)` runs the backbone once and returns the RL state x and the action expert's
    memory of z; `chunk(memory, w)` integrates the flow from the initial noise `w` repeated over
    the chunk: the same computation as `VLA.sample_chunk(batch, noise=repeat_latent(w))` (tested),
    without a second backbone pass."""

    def __init__(self, vla: VLA, rl_token: RLToken, instruction: str, latent_steps: int = 1):
        self.vla = vla.eval()
        self.frozen = FrozenVLA(vla, rl_token, instruction, chunk=vla.config.chunk_size)
        self.instruction = instruction
        self.horizon, self.action_dim = vla.config.chunk_size, vla.config.action_dim
        if latent_steps < 1 or self.horizon % latent_steps:
            raise ValueError(f"DSRLConfig.latent_steps must divide the VLA's chunk size {self.horizon}, "
                             f"got {latent_steps}")
        self.latent_steps = latent_steps
        self.latent_dim = latent_steps * self.action_dim  # the noise-space action's width
        self.state_dim = self.frozen.state_dim

    def repeat_latent(self, w) -> torch.Tensor:
        """Latent action (latent_steps * action_dim,) -> initial flow noise (1, H, action_dim): row j
        of w at steps j*H/L .. (j+1)*H/L - 1 (L = 1: w at every step)."""
        w = torch.as_tensor(np.asarray(w, np.float32)).reshape(self.latent_steps, self.action_dim)
        return w.repeat_interleave(self.horizon // self.latent_steps, dim=0)[None].contiguous()

    @torch.no_grad()
    def observe(self, obs) -> tuple[np.ndarray, dict]:
        """(x = (z_rl, normalized proprio), the expert's memory of z) for one observation with images."""
        vla = self.vla
        batch = obs_to_batch(obs, self.instruction)
        z = vla.embed(batch)
        # FrozenVLA's own state function: DSRL's x is exactly RLT's x.
        return self.frozen._x(batch, z), vla.memory(z, vla._valid(batch))

    @torch.no_grad()
    def chunk(self, memory: dict, w) -> np.ndarray:
        """The VLA's chunk (H, action_dim) in env units for initial noise `w` repeated over H."""
        vla = self.vla
        n = vla.config.num_flow_steps
        a = self.repeat_latent(w).to(vla.device)
        for i in range(n):  # Euler from t=1 (noise) to t=0, as VLA.sample_chunk
            a = a - vla.expert(a, torch.full((1,), 1.0 - i / n, device=vla.device), memory) / n
        return vla.unnormalize_actions(a).clamp(-1.0, 1.0)[0].cpu().numpy().astype(np.float32)


# --- the run ------------------------------------------------------------------------------------


class DSRLRollout:
    """One DSRL run's env, operator, rule, agent and replay; `episode(seed, mode)` runs one
    episode: mode "warmup" (w ~ N(0, I), stored), "train" (actor + interventions, stored) or
    "eval" (actor mean, nothing stored)."""

    def __init__(self, cfg: DSRLConfig, task: str, seed: int, vla: VLA, rl_token: RLToken):
        if not 1 <= cfg.execute_steps <= vla.config.chunk_size:
            raise ValueError(f"DSRLConfig.execute_steps must be in [1, {vla.config.chunk_size}] (the VLA's chunk), "
                             f"got {cfg.execute_steps}")
        self.cfg, self.task = cfg, task
        self.env = make_env(task, "critical", image_size=vla.config.image_size, render=False, **cfg.env)
        self.steer = NoiseSteeredVLA(vla, rl_token, self.env.instruction, cfg.latent_steps)
        self.teleop = make_teleop(self.env, TeleopConfig(**cfg.teleop), seed=0)
        self.rule = InterventionRule(task, cfg.interventions)
        self.agent_cfg = cfg.agent_config(self.steer.state_dim, self.steer.latent_dim, seed)
        self.agent = RLTAgent(self.agent_cfg)
        ac = self.agent_cfg
        self.buffer = ChunkReplayBuffer(ac.replay_capacity, ac.state_dim, ac.action_dim, 1, 1, ac.gamma)
        self.no_reference = np.zeros((1, ac.action_dim), np.float32)  # the agent's unused reference input
        self.after_decision: Callable[[], None] = lambda: None  # the learner step (train mode)
        self.decisions = {"warmup": 0, "train": 0, "eval": 0}  # latent decisions taken, per mode

    def latent(self, x: np.ndarray, mode: str, gen: torch.Generator) -> np.ndarray:
        """The actor-space latent a in [-1, 1]^(L*14) (w = noise_scale * a)."""
        cfg = self.cfg
        if mode == "warmup":
            w = cfg.warmup_noise_std * torch.randn(self.steer.latent_dim, generator=gen).numpy()
            return np.clip(w / cfg.noise_scale, -1.0, 1.0).astype(np.float32)
        return self.agent.act(x, self.no_reference, deterministic=mode == "eval")[0]

    def episode(self, seed: int, mode: str) -> dict:
        cfg, env, buf, rule, steer = self.cfg, self.env, self.buffer, self.rule, self.steer
        store, E, gamma = mode != "eval", cfg.execute_steps, cfg.gamma
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed, options={"setting": "critical"})
        self.teleop.reset(seed=seed)
        rule.reset()
        gen = torch.Generator().manual_seed(seed)  # warmup latents: reproducible per episode
        steps, term, trunc = 0, False, False
        while not (term or trunc):
            # Decision boundary: who drives the next execute_steps steps (Alg. 1's chunk boundary).
            if mode == "train" and rule.at_chunk_boundary(info["task_state"]):
                if store and buf.episode_steps:
                    # No noise latent exists for the operator's actions: close the noise-space segment,
                    # bootstrapping from the state the operator takes over in.
                    buf.end_episode(steer.observe(with_images(env, obs))[0], truncated=True)
                for _ in range(E):
                    a = self.teleop.act(obs)
                    rule.count_step()
                    obs, _, term, trunc, info = env.step(a)
                    steps += 1
                    if term or trunc:
                        break
                continue
            x, memory = steer.observe(with_images(env, obs))
            a_latent = self.latent(x, mode, gen)
            chunk = steer.chunk(memory, cfg.noise_scale * a_latent)
            ret = 0.0
            for k in range(E):
                obs, r, term, trunc, info = env.step(chunk[k])
                steps += 1
                ret += gamma ** k * r  # discounted in-chunk return of this decision
                if term or trunc:
                    break
            self.decisions[mode] += 1
            if store:
                buf.add(x, a_latent, self.no_reference[0], ret)
            if mode == "train":
                self.after_decision()
        if store and buf.episode_steps:
            if trunc:  # time limit: bootstrap from the final state
                buf.end_episode(steer.observe(with_images(env, obs))[0], truncated=True)
            else:  # success or failure: no value after it
                buf.end_episode(None, terminated=True)
        train = mode == "train"
        return {"setting": "critical", "success": bool(info["success"]), "failure": bool(info["failure"]),
                "steps": steps, "seconds": steps * env.dt, "critical_steps": steps, "critical_seconds": steps * env.dt,
                "interventions": rule.num_interventions if train else 0,
                "intervention_steps": rule.steps_used if train else 0,
                "wall_seconds": time.perf_counter() - t0, "seed": seed}


def train_dsrl(cfg: DSRLConfig, task: str, seed: int, vla: VLA, rl_token: RLToken,
               log: Callable[[str], None] = print) -> dict:
    """One DSRL run on `task` with run seed `seed` (the VLA and RL token stay frozen).

    Returns {"rows": warmup + training episode rows, "eval_rows": evaluation rows (with
    train_episode), "summary": run totals, "agent": the noise-space agent's state_dict}. Rows use
    rlt.rl.online.episode_row's schema with method "dsrl"; `critic_updates` counts the agent's.
    """
    torch.set_num_threads(cfg.threads)
    set_seed(seed)
    vla_h, tok_h = getattr(vla, "checkpoint_hash", None), getattr(rl_token, "checkpoint_hash", None)
    if getattr(rl_token, "vla_hash", None) and vla_h and rl_token.vla_hash != vla_h:
        raise ValueError(f"train_dsrl: the RL token was trained against VLA {rl_token.vla_hash[:12]}, "
                         f"this VLA is {vla_h[:12]}")
    ro = DSRLRollout(cfg, task, seed, vla, rl_token)
    agent, buf, dt = ro.agent, ro.buffer, ro.env.dt
    rng = np.random.default_rng(seed)  # batch sampling
    s = {"robot_steps": 0, "data_steps": 0, "episode": 0}
    rows, eval_rows = [], []
    wall0 = time.perf_counter()

    def cum() -> dict:
        return {"cum_robot_seconds": s["robot_steps"] * dt, "cum_critical_seconds": s["data_steps"] * dt,
                "critic_updates": agent.num_critic_updates, "cum_wall_seconds": time.perf_counter() - wall0}

    def stored(row: dict) -> dict:
        s["robot_steps"] += row["steps"]
        s["data_steps"] += row["critical_steps"]
        return cum()

    # Warmup (Alg. 1, t < N_warm): random Gaussian latents until warmup_steps are collected.
    warm_ep, warm_steps = 0, 0
    while warm_steps < cfg.warmup_steps:
        row = ro.episode(WARMUP_SEED_BASE + 10_000 * seed + warm_ep, "warmup")
        warm_steps += row["steps"]
        rows.append(episode_row(task, METHOD, seed, warm_ep, "warmup", row) | stored(row))
        log(f"dsrl {task}/{seed} warmup ep {warm_ep}: success={row['success']} steps={row['steps']} "
            f"transitions={buf.num_added}")
        warm_ep += 1
    # Learning starts: x's statistics from the warmup states, frozen from here on (as train_online
    # does for RLT). Without warmup data RLTAgent.update fits them on its first batch instead.
    if len(buf) >= 2:
        agent.fit_state_normalization(data_states(buf.get(slice(0, len(buf)))))
    for _ in range(cfg.initial_updates if len(buf) else 0):
        agent.update(buf.sample(cfg.batch_size, rng))
    learning = {"added": buf.num_added, "updates": agent.num_critic_updates}
    log(f"dsrl {task}/{seed}: learning starts with {len(buf)} latent transitions, "
        f"{agent.num_critic_updates} initial updates")

    def learner_step():
        # UTD: utd_ratio critic updates per stored latent transition since learning started.
        owed = cfg.utd_ratio * (buf.num_added - learning["added"]) - (agent.num_critic_updates - learning["updates"])
        for _ in range(max(0, owed) if len(buf) else 0):
            agent.update(buf.sample(cfg.batch_size, rng))

    ro.after_decision = learner_step

    def evaluate(final: bool):
        for i, es in enumerate(round_seeds(final, cfg.eval_episodes, cfg.final_eval_episodes)):
            row = ro.episode(es, "eval")
            eval_rows.append(episode_row(task, METHOD, seed, i, "eval", row) | {"train_episode": s["episode"]} | cum())
        ev = [r for r in eval_rows if r["train_episode"] == s["episode"]]
        if ev:
            log(f"dsrl {task}/{seed} eval after {s['episode']} episodes{' (final)' if final else ''}: success "
                f"{sum(r['success'] for r in ev)}/{len(ev)}, mean steps {np.mean([r['steps'] for r in ev]):.0f}")

    for ep in range(cfg.episodes_critical):
        row = ro.episode(TRAIN_SEED_BASE + 10_000 * seed + ep, "train")
        rows.append(episode_row(task, METHOD, seed, ep, "train", row) | stored(row))
        s["episode"] = ep + 1
        log(f"dsrl {task}/{seed} ep {ep}: success={row['success']} steps={row['steps']} "
            f"interventions={row['interventions']} updates={agent.num_critic_updates} "
            f"wall={time.perf_counter() - wall0:.0f}s")
        if s["episode"] % cfg.eval_every == 0 and s["episode"] < cfg.episodes_critical:
            evaluate(final=False)
    evaluate(final=True)  # the final round (also the only one when episodes_critical == 0)
    ro.env.close()
    summary = {"task": task, "seed": seed, "method": METHOD, "episodes": s["episode"],
               "robot_seconds": s["robot_steps"] * dt, "data_seconds": s["data_steps"] * dt,
               "critic_updates": agent.num_critic_updates, "actor_updates": agent.num_actor_updates,
               "transitions": buf.num_added, "decisions": dict(ro.decisions),
               "intervention_steps": int(sum(r["intervention_steps"] for r in rows)),
               "wall_seconds": time.perf_counter() - wall0, "vla_hash": vla_h, "rl_token_hash": tok_h,
               "config": to_dict(cfg), "done": True}
    return {"rows": rows, "eval_rows": eval_rows, "summary": summary, "agent": agent.state_dict()}
