"""The ceiling of behaviour cloning with perfect perception: chunked BC of the operator from
privileged state, no cameras.

    python benchmarks/bc_ceiling.py --task ethernet [--demos 200] [--label executed] [--dart 0]
        [--dagger-rounds 0] [--dagger-mode relabel|takeover] [--steps 6000]
        [--execute 1,5,10] [--episodes 20] [--seed-set tuning] [--noise tip_x=0.0005 ...]

It records `--demos` successful critical-phase teleop episodes (unrendered, demo seeds from
7,000,000: no reported number uses them), trains an MLP (3 x 512) by MSE to map proprio + the
task's privileged `env.task_state()` (the part's pose relative to the opening) to the operator's
next H = 50 actions, and evaluates it from the critical reset, executing `--execute` steps of each
chunk open loop before re-planning. A VLA sees less than this policy does and learns from fewer
demos, so when this ceiling is low at the base's re-planning cadence (C = 10) the base's failure
is in the data or the task, not in its cameras or training (docs/findings.md, issue 18).

`--noise KEY=STD` (repeatable) adds Gaussian noise of that std to a `task_state` feature in the
evaluation (training stays clean), drawn afresh at every re-plan or once per episode
(`--noise-per`): a stand-in for a camera that reads the state that well, to ask how precisely a
policy must see the fit to succeed.
"""

from __future__ import annotations

import collections
import time

import click
import numpy as np
import torch
from torch import nn

from rlt.data.collect import DartConfig, Perturbation
from rlt.envs.registry import TASKS, make_env, make_teleop
from rlt.envs.geometry import yaw_of
from rlt.rl.online import EVAL_SEED_SETS, evaluation_seeds

H = 50  # the VLA's chunk length: the same targets it is trained on
DEMO_SEED0 = 7_000_000


def grasp_state(env) -> list[float]:
    """Per graspable part: its grasp site relative to its hand's (m, world axes), its yaw (cos,
    sin) and whether it is held: what the full task's approach and grasp need (task_state describes
    the fit only)."""
    out = []
    for g in env.graspables:
        yaw = yaw_of(env.body_quat(g.body))
        out += [*(env.site_pos(f"{g.body}_grasp") - env.site_pos(f"{g.side}_grasp")), np.cos(yaw), np.sin(yaw),
                float(env.is_grasped(g.body))]
    return out


def features(env, obs, noise: dict[str, float] | None = None) -> np.ndarray:
    """Proprio + task_state (+ grasp_state in the full task), with `noise` (key -> offset) added to
    the task_state features."""
    state = env.task_state()
    for key, offset in (noise or {}).items():
        state[key] += offset
    extra = grasp_state(env) if env.setting == "full" else []
    return np.concatenate([obs["proprio"], list(state.values()), extra]).astype(np.float32)


class ChunkExecutor:
    """Runs `policy` as the base does: the first `execute` steps of each chunk open loop, then re-plan."""

    def __init__(self, policy, execute: int, noise: dict[str, float] | None = None, seed: int = 0,
                 noise_per: str = "replan"):
        self.policy, self.execute, self.noise, self.noise_per = policy, execute, noise or {}, noise_per
        self.rng = np.random.default_rng(seed)
        self.offset = self.draw()  # noise_per "episode": one misreading held for the whole episode
        self.chunk, self.k = None, execute

    def draw(self) -> dict[str, float]:
        return {key: float(self.rng.normal(0.0, std)) for key, std in self.noise.items()}

    def __call__(self, env, obs) -> np.ndarray:
        if self.k >= self.execute:
            if self.noise_per == "replan":
                self.offset = self.draw()
            self.chunk, self.k = self.policy(features(env, obs, self.offset)), 0
        self.k += 1
        return self.chunk[self.k - 1]


def operator_episode(env, seed: int, label: str, drive=None) -> tuple[list, np.ndarray, dict]:
    """One episode in which the operator labels every state (it runs alongside whoever drives, so its
    own state, e.g. its stall counters, follows the episode): (features, labels, last info).
    `drive(env, obs, info, operator_action)` gives the executed action (None: the operator's)."""
    obs, info = env.reset(seed=seed)
    tel = make_teleop(env, seed=seed)
    fs, acts = [], []
    while True:
        a = tel.act(obs)
        fs.append(features(env, obs))
        acts.append(tel.intended if label == "intended" else a)
        obs, _, terminated, truncated, info = env.step(a if drive is None else drive(env, obs, info, a))
        if terminated or truncated:
            return fs, np.array(acts), info


def chunks_of(acts: np.ndarray) -> tuple[list, list]:
    """The H-step chunk target and mask at every frame of one episode's action sequence."""
    y, m = [], []
    for t in range(len(acts)):
        n = min(H, len(acts) - t)
        chunk, mask = np.zeros((H, acts.shape[1]), np.float32), np.zeros(H, np.float32)
        chunk[:n], mask[:n] = acts[t:t + n], 1.0
        y.append(chunk), m.append(mask)
    return y, m


def frames(episodes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features, chunk targets, chunk masks) of every frame of (features, labels) episodes."""
    x, y, m = [], [], []
    for fs, acts in episodes:
        yy, mm = chunks_of(acts)
        x += fs
        y += yy
        m += mm
    return np.array(x), np.array(y), np.array(m)


def record(env, demos: int, label: str, dart: float = 0.0):
    """The frames of `demos` successful operator episodes; with `dart` > 0 the executed action
    carries DART bursts of that size (rlt.data.collect.DartConfig) and every episode is kept, as in
    the pretraining corpus (the operator labels each state)."""
    episodes, seed = [], DEMO_SEED0
    while len(episodes) < demos:
        seed += 1
        drive = None
        if dart > 0:
            perturb = Perturbation(DartConfig(noise_std=dart), env.dt, seed + 1)
            drive = lambda env, obs, info, a, p=perturb: np.clip(a + p(info["critical_phase"]), -1, 1).astype(np.float32)
        fs, acts, info = operator_episode(env, seed, label, drive)
        if info["success"] or dart > 0:
            episodes.append((fs, acts))
    return frames(episodes)


def dagger_round(env, policy, episodes: int, execute: int, label: str, seed0: int):
    """DAgger: the frames of `episodes` rollouts of the policy, every visited state labelled by the operator."""
    rollouts = []
    for i in range(episodes):
        run = ChunkExecutor(policy, execute)
        fs, acts, _ = operator_episode(env, seed0 + i, label, lambda env, obs, info, a, run=run: run(env, obs))
        rollouts.append((fs, acts))
    return frames(rollouts)


def takeover_round(env, policy, episodes: int, execute: int, label: str, seed0: int, takeovers: int = 3,
                   window: int = 60, record_steps: int = 100):
    """HG-DAgger takeovers (rlt.data.relabel's "takeover" mode for this clone): per rollout seed the
    policy drives to its end (or the handoff, from the home reset), then `takeovers` times it is
    replayed to a step drawn in the `window` before that and the operator drives from there; the
    frames are the operator's first `record_steps` after the takeover, each with the operator's own
    next H actions as its chunk (coherent plans from states the clone led it to)."""
    x, y, m = [], [], []
    rng = np.random.default_rng(seed0)
    for i in range(episodes):
        seed = seed0 + i
        obs, info = env.reset(seed=seed)
        run, before, end = ChunkExecutor(policy, execute), not env.critical_latched, 0
        while True:
            obs, _, terminated, truncated, info = env.step(run(env, obs))
            end += 1
            if terminated or truncated or (before and env.critical_latched):
                break
        for at in sorted(max(0, end - int(rng.integers(1, window + 1))) for _ in range(takeovers)):
            obs, info = env.reset(seed=seed)
            run, tel = ChunkExecutor(policy, execute), make_teleop(env, seed=seed)
            for _ in range(at):
                tel.act(obs)
                obs = env.step(run(env, obs))[0]
            fs, acts = [], []
            while len(acts) < record_steps + H - 1:
                a = tel.act(obs)
                fs.append(features(env, obs))
                acts.append(tel.intended if label == "intended" else a)
                obs, _, terminated, truncated, info = env.step(a)
                if terminated or truncated:
                    break
            yy, mm = chunks_of(np.array(acts))
            k = min(record_steps, len(fs))
            x += fs[:k]
            y += yy[:k]
            m += mm[:k]
    return np.array(x), np.array(y), np.array(m)


def train(x, y, m, steps: int, seed: int = 0):
    torch.manual_seed(seed)
    x, y, m = map(torch.from_numpy, (x, y, m))
    xm, xs = x.mean(0), x.std(0).clamp_min(1e-4)
    flat = y.reshape(-1, y.shape[-1])
    ym, ys = flat.mean(0), flat.std(0).clamp_min(1e-2)
    net = nn.Sequential(nn.Linear(x.shape[1], 512), nn.GELU(), nn.Linear(512, 512), nn.GELU(),
                        nn.Linear(512, 512), nn.GELU(), nn.Linear(512, H * y.shape[-1]))
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        i = torch.randint(0, len(x), (256,))
        err = ((net((x[i] - xm) / xs).view(-1, H, y.shape[-1]) - (y[i] - ym) / ys) ** 2).mean(-1)
        loss = (err * m[i]).sum() / m[i].sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()

    @torch.no_grad()
    def policy(f: np.ndarray) -> np.ndarray:
        out = net((torch.from_numpy(f) - xm) / xs).view(H, y.shape[-1]) * ys + ym
        return out.clamp(-1.0, 1.0).numpy()

    return policy, loss.item()


def evaluate(env, policy, seeds: list[int], execute: int, noise: dict[str, float] | None = None,
             noise_per: str = "replan") -> tuple[collections.Counter, dict, int]:
    """Outcome counts, per outcome the median final `task_state` (where those episodes ended), and
    how many episodes reached the critical phase (the handoff: the full task's measure)."""
    ends, final, handed_over = collections.Counter(), collections.defaultdict(list), 0
    for s in seeds:
        obs, info = env.reset(seed=s)
        run = ChunkExecutor(policy, execute, noise, seed=s, noise_per=noise_per)
        reached = False
        while True:
            obs, _, terminated, truncated, info = env.step(run(env, obs))
            reached |= bool(info["critical_phase"])
            if terminated or truncated:
                break
        outcome = "success" if info["success"] else (info.get("failure_reason") or "timeout")
        ends[outcome] += 1
        handed_over += reached
        final[outcome].append(list(env.task_state().values()))
    keys = list(env.task_state())
    return ends, {o: dict(zip(keys, np.median(v, 0).round(4).tolist())) for o, v in final.items()}, handed_over


@click.command()
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(sorted(TASKS)))
@click.option("--setting", default="critical", show_default=True, type=click.Choice(["critical", "full"]),
              help="Demos and evaluation from the critical-phase or the full-task reset.")
@click.option("--demos", default=200, show_default=True, help="Successful teleop episodes.")
@click.option("--label", default="executed", show_default=True, type=click.Choice(["executed", "intended"]))
@click.option("--dart", default=0.0, show_default=True, help="DART burst size on the executed action (0 = off).")
@click.option("--dagger-rounds", default=0, show_default=True,
              help="DAgger rounds after the first fit: roll out at the largest --execute, relabel, refit.")
@click.option("--dagger-episodes", default=50, show_default=True, help="Rollouts per DAgger round.")
@click.option("--dagger-mode", default="relabel", show_default=True, type=click.Choice(["relabel", "takeover"]),
              help="relabel: the operator labels every state the clone visits; takeover: it takes over 3 times per "
                   "rollout shortly before the clone's end and its continuation is recorded (HG-DAgger).")
@click.option("--steps", default=6000, show_default=True, help="MSE training steps (batch 256).")
@click.option("--execute", default="1,5,10", show_default=True, help="Open-loop chunk prefixes to evaluate.")
@click.option("--episodes", default=20, show_default=True, help="Evaluation episodes per prefix.")
@click.option("--seed-set", default="tuning", show_default=True, type=click.Choice(EVAL_SEED_SETS))
@click.option("--noise", "noise_specs", multiple=True, metavar="KEY=STD",
              help="Evaluation-time Gaussian noise on a task_state feature (repeatable).")
@click.option("--noise-per", default="replan", show_default=True, type=click.Choice(["replan", "episode"]),
              help="Draw the noise afresh at every re-plan, or once per episode (a steady misreading).")
def main(task, setting, demos, label, dart, dagger_rounds, dagger_episodes, dagger_mode, steps, execute, episodes, seed_set, noise_specs,
         noise_per):
    torch.set_num_threads(1)
    prefixes = [int(e) for e in execute.split(",")]
    if any(not 1 <= e <= H for e in prefixes):
        raise click.BadParameter(f"each prefix must be in [1, {H}], got {execute}", param_hint="--execute")
    env = make_env(task, setting, render=False)
    env.reset(seed=0)
    keys = list(env.task_state())  # task_state needs a reset scene
    noise = {}
    for spec in noise_specs:
        key, _, std = spec.partition("=")
        try:
            noise[key] = float(std)
        except ValueError:
            raise click.BadParameter(f"{spec!r} is not KEY=STD", param_hint="--noise") from None
        if key not in keys or noise[key] < 0:
            raise click.BadParameter(f"{key!r}: not a task_state key of {task} ({keys}) "
                                     f"or a negative std", param_hint="--noise")
    t0 = time.time()
    x, y, m = record(env, demos, label, dart)
    t1 = time.time()
    policy, loss = train(x, y, m, steps)
    for r in range(dagger_rounds):  # rollout seeds from 8,000,000: neither demos nor evaluation
        gather = takeover_round if dagger_mode == "takeover" else dagger_round
        dx, dy, dm = gather(env, policy, dagger_episodes, max(prefixes), label, 8_000_000 + r * dagger_episodes)
        x, y, m = np.concatenate([x, dx]), np.concatenate([y, dy]), np.concatenate([m, dm])
        policy, loss = train(x, y, m, steps)
    print(f"{task} ({setting}): {demos} demos ({len(x)} frames, {t1 - t0:.0f} s), label {label}, DART {dart}, {dagger_rounds} DAgger ({dagger_mode}) rounds x {dagger_episodes}, {steps} steps, noise {noise} per {noise_per} "
          f"({time.time() - t1:.0f} s, final loss {loss:.3f}), CPU {torch.backends.cpu.get_cpu_capability()}")
    seeds = evaluation_seeds(setting, episodes, seed_set)
    for e in prefixes:
        ends, final, handed_over = evaluate(env, policy, seeds, e, noise, noise_per)
        print(f"  execute {e:>2}: {ends['success']}/{episodes} success, {handed_over}/{episodes} reached the critical "
              f"phase  {dict(ends.most_common())}", flush=True)
        for outcome, state in final.items():
            if outcome != "success":
                print(f"      {outcome} episodes end at (median task_state): {state}")


if __name__ == "__main__":
    main()
