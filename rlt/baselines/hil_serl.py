"""HIL-SERL baseline (paper Sec. V-B; App. "baselines"; Luo et al. 2024): RLPD-style SAC on
single-step 14-D delta actions at 50 Hz, from a frozen generic image encoder, with
demonstrations and human interventions. No VLA anywhere.

    state    x = (frozen ResNet-10 features of the base + two wrist cameras, proprio normalized
             by the demos' mean/std); images are rendered and encoded at every control step;
    init     `demo_episodes` (paper: 20) successful critical-phase demonstrations from
             data/demos/<task> fill the demo buffer (reward +1 on a demo's last step, which is
             terminal: every demo ends in success); the per-feature statistics of x (SACConfig
             .state_norm "standardize") are fitted on the demo states and frozen for the run;
             `initial_updates` learner updates on them before the first episode, so the actor
             never acts untrained;
    episodes `episodes_critical` training episodes from the critical-phase reset; every
             `decision_every` (=10, RLT's chunk C) control steps the intervention rule decides
             whether the operator drives the next 10 steps (so intervention budgets mean the same
             as for RLT); operator actions are executed and stored as the action, in the online
             buffer and (HIL-SERL) also in the demo buffer;
    learner  after every control step the learner catches up to `utd_ratio` critic updates per
             stored online transition; each batch is 50/50 demo/online (RLPD's symmetric
             sampling, `demo_fraction`); updates run synchronously with the rollout;
    eval     every `eval_every` episodes `eval_episodes`, and after the last a final round of
             `final_eval_episodes` (50 = RLT's final round and eval_base's count): the actor's mean
             (tanh of the Gaussian mean), no interventions, nothing stored, on eval_base's seeds
             (rlt.rl.online.evaluation_seeds; rlt/baselines/common.py).

Compute at the defaults (one core; measured on this 2-core machine while other jobs kept it at a
load of ~3, so an idle core is ~1.7x faster): a control step costs ~3.5 ms of physics + rendering
and ~6 ms of ResNet-10 (3 x 64x64 images); one learner update (x of 3*256+28 = 796 features, 2x256
actor, 2 critics, batch 256) ~45-60 ms loaded (~30 ms idle); encoding the 20 demos (3556 frames)
~15 s, the 500 initial updates ~30 s. `utd_ratio=0.5` (one update per 2 control steps, 25 updates
per second of robot data; RLT does 125) keeps a default run (20 training episodes, 4 evaluation
rounds of 10) at ~6-9 min on an idle core, 9 being the worst case where every episode runs to
the 12 s limit: ~12000 training steps x (9.5 + 0.5 x 30) ms + 24000 eval steps x 9.5 ms.
Measured: episodes_critical=2, eval_episodes=2 took 105 s loaded (48 ms per training step, 12 ms
per evaluation step). UTD 1 would add ~3 min. Since 2026-12-18 the final round has 50 episodes
(issue 19's protocol): 3 rounds of 10 + 50 = 80 evaluation episodes instead of 40, i.e. up to
48000 evaluation steps x 9.5 ms, ~4 min more in the worst case (computed from the figures
above, not measured).

Actions: the env gets 14-D delta actions at 50 Hz. With `gripper: hold` (default) the actor
outputs the 12 arm deltas and both gripper commands stay at the demos' critical-phase value
(every task's critical phase starts with its object grasped and keeps the grip), like the
SERL/HIL-SERL insertion set-ups whose object starts in a closed gripper that is not an action;
`gripper: learn` makes the gripper two more continuous actor outputs (an untrained tanh-Gaussian
then opens it on about half the steps and the plug drops at once).

Weaker than the original HIL-SERL: no gripper critic (its DQN over discrete open/stay/close for
tasks that must grasp; here the gripper is held or continuous, see above); no trainable
spatial-embedding bottleneck on the encoder (per-feature standardization + MLP on the pooled
features instead); no action-space bounding box (the paper's HIL-SERL lacked one too); the ResNet-10 is pretrained
in this project on a generic image objective, not ImageNet; learner and actor alternate in one
process instead of running async; operator transitions join the demo buffer at the end of
their episode, not at once. gamma is per 50 Hz control step (0.99, like RLT), not HIL-SERL's 0.97
at 10 Hz (0.97 per 50 Hz step would discount a success 300 steps away by 1e-4).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from rlt.baselines.common import FINAL_EVAL_EPISODES, check_env_teleop, data_states, train_and_evaluate
from rlt.baselines.sac import SACAgent, SACConfig
from rlt.baselines.step_replay import StepReplayBuffer, sample_mixed
from rlt.config import check_ints
from rlt.data.demos import decode_images, load_dataset, stack_vectors
from rlt.envs.base import ACTION_DIM, ARM_ACTION_DIM, CAMERAS, PROPRIO_DIM
from rlt.envs.registry import make_env, make_teleop
from rlt.envs.teleop import TeleopConfig
from rlt.rl.interventions import InterventionConfig, InterventionRule
from rlt.rl.online import DECISION_STEPS

METHOD = "hil_serl"
PROPRIO_STD_FLOOR = 1e-3  # demo proprio std floor (an arm that never moves has std 0)
GRIPPER_MODES = ("hold", "learn")
GRIPPER_DIMS = (ARM_ACTION_DIM - 1, 2 * ARM_ACTION_DIM - 1)  # the grip entry of each arm's 7


@dataclass
class HILSERLConfig:
    """`hil_serl` section of params.yaml (one run = one task x seed)."""

    sac: SACConfig = field(default_factory=SACConfig)  # state_dim, action_dim and seed are set by the run
    demo_episodes: int = 20  # successful critical-phase demos that seed the demo buffer (paper: 20)
    demo_fraction: float = 0.5  # share of each batch drawn from the demo buffer (RLPD: 0.5)
    interventions_to_demos: bool = True  # operator transitions also go to the demo buffer (HIL-SERL)
    episodes_critical: int = 20  # training episodes from the critical-phase reset (RLT's budget)
    initial_updates: int = 500  # learner updates on the demos before the first episode (RLT: 500)
    utd_ratio: float = 0.5  # critic updates per stored online transition (see module docstring)
    decision_every: int = DECISION_STEPS  # control steps between intervention decisions (RLT's chunk C)
    eval_every: int = 5  # training episodes between evaluation rounds (and one at the end)
    eval_episodes: int = 10  # deterministic-policy episodes per intermediate round (the first of eval_base's seeds)
    final_eval_episodes: int = FINAL_EVAL_EPISODES  # episodes of the final round: RLT's / eval_base's 50 seeds
    replay_capacity: int = 50_000  # online transitions (a 20-episode run stores <= 12000)
    image_size: int = 64  # camera resolution; must match the demos'
    gripper: str = "hold"  # "hold": the actor drives the 12 arm-delta dims and both gripper commands
    #   stay at the demos' (constant) critical-phase value, as HIL-SERL fixes the gripper of insertion
    #   tasks whose object starts grasped; "learn": the actor drives all 14 dims (a tanh-Gaussian
    #   gripper opens half the time at first and drops the plug within a step or two)
    encode_batch: int = 64  # frames per ResNet-10 call when encoding the demos
    interventions: InterventionConfig = field(default_factory=InterventionConfig)
    env: dict[str, Any] = field(default_factory=dict)  # rlt.envs.base.EnvConfig overrides
    teleop: dict[str, Any] = field(default_factory=dict)  # TeleopConfig overrides for the operator
    threads: int = 1  # torch threads

    def __post_init__(self):
        check_ints(self, 0, "demo_episodes", "episodes_critical", "initial_updates", "eval_episodes",
                   "final_eval_episodes")
        check_ints(self, 1, "decision_every", "eval_every", "replay_capacity", "encode_batch", "threads")
        if not 0.0 <= self.demo_fraction <= 1.0:
            raise ValueError(f"HILSERLConfig.demo_fraction must be in [0, 1], got {self.demo_fraction!r}")
        if not self.utd_ratio >= 0:
            raise ValueError(f"HILSERLConfig.utd_ratio must be >= 0, got {self.utd_ratio!r}")
        if not 16 <= self.image_size <= 512:
            raise ValueError(f"HILSERLConfig.image_size must be in [16, 512], got {self.image_size!r}")
        if self.gripper not in GRIPPER_MODES:
            raise ValueError(f"HILSERLConfig.gripper must be one of {GRIPPER_MODES}, got {self.gripper!r}")
        if self.sac.residual:
            raise ValueError("HILSERLConfig.sac.residual must be false (HIL-SERL has no base policy)")
        check_env_teleop("HILSERLConfig", self.env, self.teleop)


# --- demonstrations --------------------------------------------------------------------------------


def load_demo_episodes(root: str | Path, n: int, setting: str = "critical") -> list[dict]:
    """The first `n` successful demos of `setting` in `root` (episode order), each as
    {"images": (T, 3, H, W, 3) uint8, "proprio": (T, 28), "actions": (T, 14), "reward": (T,),
    "done": (T,), "episode": int}. Raises ValueError if there are fewer than `n`."""
    ds = load_dataset(root)
    meta = ds.episodes
    chosen = meta[(meta["setting"] == setting) & meta["success"].astype(bool)]["episode"].astype(int).tolist()[:n]
    if len(chosen) < n:
        raise ValueError(f"{root}: {len(chosen)} successful '{setting}' demos, HIL-SERL asks for {n}")
    out = []
    for e in chosen:
        df = ds.load_episode(e)
        reward = df["next.reward"].to_numpy(np.float32)
        if len(df) == 0 or reward[-1] != 1.0:
            raise ValueError(f"{ds.episode_path(e)}: a successful demo must end with reward 1, got {reward[-1:]}")
        out.append({"images": np.stack([decode_images(df, c) for c in CAMERAS], axis=1),
                    "proprio": stack_vectors(df, "proprio"), "actions": stack_vectors(df, "action"),
                    "reward": reward, "done": df["next.done"].to_numpy(bool), "episode": e})
    return out


class ImageProprioState:
    """x = (frozen ResNet-10 features of the 3 cameras, (proprio - mean) / std)."""

    def __init__(self, resnet, proprio_mean: np.ndarray, proprio_std: np.ndarray):
        self.resnet = resnet.eval().requires_grad_(False)
        self.mean = np.asarray(proprio_mean, np.float32)
        self.std = np.maximum(np.asarray(proprio_std, np.float32), PROPRIO_STD_FLOOR)
        self.state_dim = len(CAMERAS) * resnet.feature_dim + PROPRIO_DIM

    @torch.no_grad()
    def batch(self, images: np.ndarray, proprio: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """(T, 3, H, W, 3) uint8 + (T, 28) -> (T, state_dim) float32."""
        feats = [self.resnet.encode(images[i:i + batch_size]).numpy() for i in range(0, len(images), batch_size)]
        p = (np.asarray(proprio, np.float32) - self.mean) / self.std
        return np.concatenate([np.concatenate(feats), p], axis=1).astype(np.float32)

    def from_env(self, env, obs: dict) -> np.ndarray:
        """Render the cameras now and encode them with the current proprio."""
        frames = env.render_cameras()
        images = np.stack([frames[c] for c in CAMERAS])[None]
        return self.batch(images, obs["proprio"][None])[0]


class ActionMap:
    """Agent actions <-> env actions. "learn": identity on all 14 dims. "hold": the agent has the
    12 arm-delta dims; the env action gets both gripper entries from `hold` (+-1)."""

    def __init__(self, mode: str, hold: np.ndarray | None = None):
        self.mode = mode
        self.hold = None if hold is None else np.asarray(hold, np.float32)
        self.arm_dims = np.array([i for i in range(ACTION_DIM) if mode == "learn" or i not in GRIPPER_DIMS])
        self.action_dim = len(self.arm_dims)

    @classmethod
    def from_demos(cls, mode: str, episodes: list[dict]) -> "ActionMap":
        if mode == "learn":
            return cls(mode)
        if not episodes:
            raise ValueError("HILSERLConfig.gripper='hold' takes the gripper command from the demos; there are none")
        g = np.concatenate([e["actions"][:, list(GRIPPER_DIMS)] for e in episodes])
        closed = (g > 0).mean(0)
        if np.any((closed > 0.02) & (closed < 0.98)):
            raise ValueError(f"HILSERLConfig.gripper='hold': the demos' gripper commands change (fraction closed "
                             f"per arm {closed.round(3).tolist()}); use gripper: learn")
        return cls(mode, np.where(closed >= 0.5, 1.0, -1.0))

    def to_env(self, a: np.ndarray) -> np.ndarray:
        if self.mode == "learn":
            return np.asarray(a, np.float32)
        out = np.empty(ACTION_DIM, np.float32)
        out[list(GRIPPER_DIMS)] = self.hold
        out[self.arm_dims] = a
        return out

    def to_agent(self, a: np.ndarray) -> np.ndarray:
        """An env action (operator, demo) as the agent's action: its arm dims (all dims for "learn")."""
        return np.clip(np.asarray(a, np.float32)[..., self.arm_dims], -1.0, 1.0)


def demo_buffer(episodes: list[dict], state: ImageProprioState, actions: ActionMap, capacity: int, gamma: float,
                encode_batch: int = 64) -> StepReplayBuffer:
    """Demo transitions x_t -> x_{t+1}; the last one is terminal (a success: nothing to bootstrap)."""
    buf = StepReplayBuffer(capacity, state.state_dim, actions.action_dim, gamma)
    for ep in episodes:
        x = state.batch(ep["images"], ep["proprio"], encode_batch)
        a = actions.to_agent(ep["actions"])
        T = len(x)
        for t in range(T):
            last = t == T - 1
            buf.add(x[t], a[t], float(ep["reward"][t]), x[t] if last else x[t + 1], terminal=last)
        buf.end_episode()
    return buf


# --- one episode ---------------------------------------------------------------------------------


@dataclass
class HILSERLRollout:
    task: str
    env: Any
    state: ImageProprioState
    teleop: Any
    rule: InterventionRule
    agent: SACAgent
    online: StepReplayBuffer
    demos: StepReplayBuffer
    actions: ActionMap
    decision_every: int = 10
    interventions_to_demos: bool = True
    after_step: Callable[[], None] = lambda: None  # the learner (train mode)

    def episode(self, seed: int, mode: str, actions_out: list | None = None) -> dict:
        """mode "train" (policy + interventions, stored, learner runs) or "eval" (actor mean)."""
        env, rule, train = self.env, self.rule, mode == "train"
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed, options={"setting": "critical"})
        self.teleop.reset(seed=seed)
        rule.reset()
        x = self.state.from_env(env, obs)
        steps, term, trunc, human = 0, False, False, False
        while not (term or trunc):
            if train and steps % self.decision_every == 0:
                human = rule.at_chunk_boundary(info["task_state"])
            if human:  # the operator's action, as the agent would have had to output it
                a = self.actions.to_agent(self.teleop.act(obs))
                rule.count_step()
            else:
                a = self.agent.act(x, deterministic=not train)
            a_env = self.actions.to_env(a)
            if actions_out is not None:
                actions_out.append(a_env.copy())
            obs, r, term, trunc, info = env.step(a_env)
            steps += 1
            # x' is needed to act next or, when stored, to bootstrap a truncated episode
            x_next = self.state.from_env(env, obs) if not (term or (trunc and not train)) else x
            if train:
                self.online.add(x, a, r, x_next, term, intervention=human)
                self.after_step()
            x = x_next
        if train:
            # operator transitions join the demo buffer when the episode ends (with their MC returns)
            slots = self.online.end_episode()
            if self.interventions_to_demos:
                rows = self.online.get(slots)
                keep = rows["intervention"] > 0
                if keep.any():
                    self.demos.add_transitions({k: v[keep] for k, v in rows.items()})
        return {"setting": "critical", "success": bool(info["success"]), "failure": bool(info["failure"]),
                "steps": steps, "seconds": steps * env.dt, "critical_steps": steps,
                "critical_seconds": steps * env.dt,
                "interventions": rule.num_interventions if train else 0,
                "intervention_steps": rule.steps_used if train else 0,
                "wall_seconds": time.perf_counter() - t0, "seed": seed}


# --- the run -------------------------------------------------------------------------------------


def train_hil_serl(cfg: HILSERLConfig, task: str, seed: int, resnet, log: Callable[[str], None] = print,
                   progress: Callable[[dict], None] | None = None, demo_root: str | Path | None = None) -> dict:
    """One HIL-SERL run; returns {"rows", "eval_rows", "summary", "agent"}.

    `resnet`: a frozen rlt.vision.resnet10.ResNet10 (the stage loads the pretrained one);
    `demo_root`: the task's demo dataset (default data/demos/<task>);
    `progress(result)` is called after every training episode with the result so far."""
    torch.set_num_threads(cfg.threads)
    wall0 = time.perf_counter()
    demo_root = Path("data/demos") / task if demo_root is None else Path(demo_root)
    episodes = load_demo_episodes(demo_root, cfg.demo_episodes) if cfg.demo_episodes else []
    if episodes and episodes[0]["images"].shape[2] != cfg.image_size:
        raise ValueError(f"HILSERLConfig.image_size={cfg.image_size} but the demos in {demo_root} are "
                         f"{episodes[0]['images'].shape[2]}x{episodes[0]['images'].shape[3]}")
    if episodes:
        p = np.concatenate([e["proprio"] for e in episodes])
        mean, std = p.mean(0), p.std(0)
    else:
        mean, std = np.zeros(PROPRIO_DIM, np.float32), np.ones(PROPRIO_DIM, np.float32)
    state = ImageProprioState(resnet, mean, std)
    actions = ActionMap.from_demos(cfg.gripper, episodes)
    scfg = dataclasses.replace(cfg.sac, state_dim=state.state_dim, action_dim=actions.action_dim, seed=seed)
    agent = SACAgent(scfg)
    n_demo_steps = sum(len(e["actions"]) for e in episodes)
    demos = demo_buffer(episodes, state, actions, n_demo_steps + cfg.replay_capacity, scfg.gamma, cfg.encode_batch)
    del episodes  # images are no longer needed
    online = StepReplayBuffer(cfg.replay_capacity, state.state_dim, scfg.action_dim, scfg.gamma)
    env = make_env(task, "critical", image_size=cfg.image_size, render=False, **cfg.env)
    ro = HILSERLRollout(task, env, state, make_teleop(env, TeleopConfig(**cfg.teleop), seed=0),
                        InterventionRule(task, cfg.interventions), agent, online, demos, actions,
                        cfg.decision_every, cfg.interventions_to_demos)
    rng = np.random.default_rng(seed)  # batch sampling
    s = {"episode": 0, "robot_steps": 0, "rows": [], "eval_rows": [], "done": False}

    def batch():
        return sample_mixed(demos, online, scfg.batch_size, rng, cfg.demo_fraction)

    # Learning starts on the demos: x's statistics from the demo states, frozen from here on
    # (SACConfig.state_norm); the actor's first action comes from a trained policy.
    if len(demos) >= 2:
        agent.fit_state_normalization(data_states(demos.get(slice(0, len(demos)))))
    for _ in range(cfg.initial_updates if len(demos) else 0):
        agent.update(batch())
    start = {"added": online.num_added, "updates": agent.num_critic_updates}
    log(f"hil_serl {task}/{seed}: {len(demos)} demo transitions, state_dim {state.state_dim}, "
        f"{agent.num_critic_updates} initial updates ({time.perf_counter() - wall0:.0f}s)")

    def learner_step():
        owed = int(cfg.utd_ratio * (online.num_added - start["added"])) - (agent.num_critic_updates - start["updates"])
        for _ in range(owed):
            agent.update(batch())  # FloatingPointError on NaN names the network and the quantity

    ro.after_step = learner_step

    def cum():
        return {"cum_robot_seconds": s["robot_steps"] * env.dt, "cum_critical_seconds": s["robot_steps"] * env.dt,
                "critic_updates": agent.num_critic_updates, "cum_wall_seconds": time.perf_counter() - wall0}

    def result():
        return {"rows": s["rows"], "eval_rows": s["eval_rows"], "summary": {
            "task": task, "seed": seed, "method": METHOD, "episodes": s["episode"],
            "robot_seconds": s["robot_steps"] * env.dt, "data_seconds": s["robot_steps"] * env.dt,
            "critic_updates": agent.num_critic_updates, "actor_updates": agent.num_actor_updates,
            "transitions": online.num_added, "demo_transitions": n_demo_steps,
            "demo_buffer_transitions": len(demos),  # demos + operator transitions copied in
            "intervention_steps": online.num_intervention_steps, "state_dim": state.state_dim,
            "action_dim": actions.action_dim, "gripper_hold": None if actions.hold is None else actions.hold.tolist(),
            "alpha": agent.alpha, "wall_seconds": time.perf_counter() - wall0, "done": s["done"]}}

    train_and_evaluate(METHOD, task, seed, s, cfg.episodes_critical, cfg.eval_every, cfg.eval_episodes,
                       train_episode=lambda env_seed: ro.episode(env_seed, "train"),
                       eval_episode=lambda env_seed: ro.episode(env_seed, "eval"), cum=cum,
                       status=lambda: f"updates={agent.num_critic_updates} alpha={agent.alpha:.3g} "
                                      f"wall={time.perf_counter() - wall0:.0f}s",
                       log=log, progress=(lambda: progress(result())) if progress else None,
                       final_eval_episodes=cfg.final_eval_episodes)
    s["done"] = True
    env.close()
    return result() | {"agent": agent.state_dict()}
