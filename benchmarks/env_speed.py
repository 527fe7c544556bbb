"""Environment speed per task: control steps/s with all three cameras rendered, without
rendering, and raw physics (N_SUBSTEPS mj_step calls per control step on the same model).

    MUJOCO_GL=egl python benchmarks/env_speed.py [--steps 300] [--image-size 64] [--tasks ethernet,screw]
    python benchmarks/env_speed.py --compare <git rev>   # before/after in one run

`--compare REV` also times the tasks as they are at REV (a temporary git worktree, imported
ahead of this checkout), task by task alternating with this checkout, and prints the ratio:
the machine is shared and noisy, so a before/after is only fair within one run.
Tasks whose module does not exist yet are listed as missing.
"""

from __future__ import annotations

import importlib
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering

import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import click  # noqa: E402
import mujoco  # noqa: E402
import torch  # noqa: E402

from rlt.envs import make_env, make_teleop  # noqa: E402
from rlt.envs.registry import TASKS  # noqa: E402
from rlt.envs.scene import N_SUBSTEPS  # noqa: E402


def control_rate(task: str, steps: int, image_size: int, render: bool) -> float:
    """Control steps/s of env.step driven by the teleoperator (critical setting), resetting on done."""
    env = make_env(task, "critical", image_size=image_size, render=render)
    obs, _ = env.reset(seed=0)
    tel = make_teleop(env, seed=0)
    actions = []
    # The operator's own cost is excluded: replay its actions, time only env.step.
    for _ in range(steps):
        a = tel.act(obs)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset(seed=0)
            tel.reset(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=0)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def physics_rate(task: str, steps: int) -> float:
    """Control steps/s of bare physics: N_SUBSTEPS mj_step per control step, same model and reset."""
    env = make_env(task, "critical", render=False)
    env.reset(seed=0)
    m, d = env.model, env.data
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(N_SUBSTEPS):
            mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def _rates(task: str, steps: int, image_size: int) -> tuple[float, float, float]:
    return (control_rate(task, steps, image_size, True), control_rate(task, steps, image_size, False),
            physics_rate(task, steps))


def _rates_at(worktree: Path, task: str, steps: int, image_size: int) -> tuple[float, float, float]:
    """The same measurement in a subprocess that imports `rlt` from `worktree`."""
    code = (f"import sys; sys.path.insert(0, {str(worktree)!r}); sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            f"import env_speed as b; import rlt; assert rlt.__file__.startswith({str(worktree)!r}), rlt.__file__; "
            f"print(*b._rates({task!r}, {steps}, {image_size}))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=worktree)
    return tuple(float(x) for x in out.stdout.split()[-3:])


@click.command()
@click.option("--steps", default=300, show_default=True, help="Control steps timed per measurement.")
@click.option("--image-size", default=64, show_default=True, help="Camera image side (pixels).")
@click.option("--tasks", default=",".join(TASKS), show_default=True, help="Comma-separated task names.")
@click.option("--compare", "compare", default=None, help="A git revision to time side by side (before/after).")
def main(steps: int, image_size: int, tasks: str, compare: str | None) -> None:
    """Print rendered / unrendered / physics-only control steps per second for each task."""
    print(f"control steps/s at 50 Hz ({N_SUBSTEPS} mj_step per control step), "
          f"3 cameras {image_size}x{image_size}, {steps} steps, mujoco {mujoco.__version__}, "
          f"CPU {torch.backends.cpu.get_cpu_capability()}")
    header = ("rendered", "no render", "physics", "phys/rend")
    print(f"{'task':10s} " + " ".join(f"{h:>10s}" for h in header) + f" {'ms/step rend':>13s}")
    tmp = None
    if compare:
        tmp = tempfile.mkdtemp(prefix="env_speed_")
        subprocess.run(["git", "worktree", "add", "--detach", tmp, compare], check=True, capture_output=True)
    try:
        for task in tasks.split(","):
            try:
                importlib.import_module(TASKS[task][0])
            except ModuleNotFoundError as e:
                if e.name != TASKS[task][0]:
                    raise
                print(f"{task:10s} (module {TASKS[task][0]} missing)")
                continue
            rows = {"now": _rates(task, steps, image_size)}
            if tmp:
                rows[compare] = _rates_at(Path(tmp), task, steps, image_size)
            for label, (rendered, unrendered, physics) in rows.items():
                name = task if label == "now" else f"  @{label[:8]}"
                print(f"{name:10s} {rendered:10.0f} {unrendered:10.0f} {physics:10.0f} {physics / rendered:10.1f} "
                      f"{1000 / rendered:13.2f}")
            if tmp:
                (r0, u0, _), (r1, u1, _) = rows[compare], rows["now"]
                print(f"{'  slowdown':10s} {r0 / r1:10.2f} {u0 / u1:10.2f}   (x, {compare[:8]} / now)")
    finally:
        if tmp:
            subprocess.run(["git", "worktree", "remove", "--force", tmp], check=False, capture_output=True)


if __name__ == "__main__":
    main()
