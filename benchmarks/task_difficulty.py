"""How hard the critical phases are: the operator against scripted non-skilled policies.

    python benchmarks/task_difficulty.py [--episodes 20] [--full-episodes 10] [--tasks ethernet,charger]

Per task and policy: successes, median steps of the successes, how the others ended (timeout
or the failure's name) and the peak low-passed contact force on the part. Policies:
- teleop: the scripted operator (what the demos and the interventions come from);
- push: close the grippers and push the right hand straight down at full speed (a blind plunge);
- servo: centre the part over the opening from privileged state, then plunge; no yaw control
  (Ethernet and charger only).
Seeds start at 1000: no reported number uses them (evaluation seeds start at 1,000,000).
"""

from __future__ import annotations

import collections
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import click  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from rlt.envs import make_env, make_teleop  # noqa: E402
from rlt.eval.probes import lateral_servo, push_only  # noqa: E402
from rlt.envs.registry import TASKS  # noqa: E402

SEED0 = 1000


def measure(task: str, policy: str, setting: str, episodes: int) -> dict:
    env = make_env(task, setting, render=False)
    steps, ends, forces, crit = [], collections.Counter(), [], []
    for seed in range(SEED0, SEED0 + episodes):
        obs, info = env.reset(seed=seed)
        tel = make_teleop(env, seed=seed)
        peak = 0.0
        for _ in range(env.time_limit_steps):
            a = tel.act(obs) if policy == "teleop" else (push_only(env) if policy == "push" else lateral_servo(env))
            obs, _, terminated, truncated, info = env.step(a)
            peak = max(peak, info["part_force"])
            if terminated or truncated:
                break
        forces.append(peak)
        if info["success"]:
            steps.append(info["step"])
            crit.append(tel.stats.critical_steps)
        ends["success" if info["success"] else (info["failure_reason"] or "timeout")] += 1
    return {"successes": len(steps), "episodes": episodes, "median_steps": float(np.median(steps)) if steps else None,
            "median_critical_steps": float(np.median(crit)) if policy == "teleop" and crit else None,
            "ends": dict(ends), "median_peak_force": float(np.median(forces))}


@click.command()
@click.option("--episodes", default=20, show_default=True, help="Critical-phase episodes per task and policy.")
@click.option("--full-episodes", default=10, show_default=True, help="Full-task teleop episodes per task.")
@click.option("--tasks", default=",".join(TASKS), show_default=True, help="Comma-separated task names.")
def main(episodes: int, full_episodes: int, tasks: str) -> None:
    """Print one line per task, policy and setting."""
    print(f"seeds {SEED0}.., CPU {torch.backends.cpu.get_cpu_capability()}")
    for task in tasks.split(","):
        if task not in TASKS:
            raise click.BadParameter(f"unknown task {task!r}; known: {sorted(TASKS)}", param_hint="--tasks")
        runs = [("teleop", "critical", episodes), ("push", "critical", episodes)]
        if task in ("ethernet", "charger"):
            runs.append(("servo", "critical", episodes))
        if full_episodes:
            runs.append(("teleop", "full", full_episodes))
        for policy, setting, n in runs:
            t0 = time.perf_counter()
            r = measure(task, policy, setting, n)
            med = f"{r['median_steps']:.0f}" if r["median_steps"] is not None else "-"
            print(f"{task:9s} {setting:8s} {policy:6s} {r['successes']:3d}/{n:<3d} median steps {med:>4s}  "
                  f"peak force {r['median_peak_force']:5.1f} N  ends {r['ends']}  ({time.perf_counter() - t0:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
