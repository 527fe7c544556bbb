"""The base VLA at other re-planning cadences: how much of its failure is open-loop execution.

    python benchmarks/vla_cadence.py --vla data/vla/ethernet.pt --task ethernet --execute 10,5,2 \
        --episodes 50 --seed-set tuning [--setting full --approach 5,2] [--noise-scales 1,0.5]

eval_base re-plans every C = 10 steps in the critical phase (what RLT's reference re-plans at, so
RLT is not compared with a handicapped base) and every `approach_execute_steps` before the
critical-phase detector fires. This evaluates one checkpoint (`evaluate_vla`, eval_base's episodes)
at each combination of critical-phase cadence (`--execute`), approach cadence (`--approach`, full
task only; default: the critical one) and flow-noise temperature, on one seed set: choose on
`tuning`, report on `report`. One JSON row per combination goes to stdout and to `--out` (JSONL,
appended).
"""

from __future__ import annotations

import itertools
import time

import click
import torch

from rlt.envs.registry import TASKS
from rlt.eval.vla_eval import evaluate_vla
from vla_single_task import emit, episode_ends, temperatures  # benchmarks/ is on the path when run as a script


def int_list(value: str, name: str) -> list[int]:
    try:
        out = [int(v) for v in value.split(",")]
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a comma-separated list of integers", param_hint=name) from None
    if not all(1 <= v <= 50 for v in out):
        raise click.BadParameter(f"cadences must be in [1, 50] (H = 50), got {value}", param_hint=name)
    return out


@click.command()
@click.option("--vla", "vla_path", type=click.Path(exists=True, dir_okay=False), required=True)
@click.option("--task", type=click.Choice(sorted(TASKS)), required=True)
@click.option("--setting", type=click.Choice(["critical", "full"]), default="critical", show_default=True)
@click.option("--execute", default="10,5,2", show_default=True,
              help="Critical-phase cadences: re-plan every this many steps (comma-separated).")
@click.option("--approach", default=None,
              help="Full task: cadences before the critical-phase detector fires (comma-separated; default: --execute's).")
@click.option("--noise-scales", default="1", show_default=True, help="Flow-noise temperatures (comma-separated).")
@click.option("--episodes", type=click.IntRange(1), default=50, show_default=True)
@click.option("--seed-set", type=click.Choice(["report", "tuning"]), default="tuning", show_default=True)
@click.option("--workers", type=click.IntRange(1), default=1, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Append the rows to this JSONL file.")
def main(vla_path, task, setting, execute, approach, noise_scales, episodes, seed_set, workers, out):
    executes = int_list(execute, "--execute")
    approaches = int_list(approach, "--approach") if approach else [None]
    if approach and setting != "full":
        raise click.BadParameter("only the full task has an approach (use --setting full)", param_hint="--approach")
    scales = temperatures(noise_scales)
    for c, a, scale in itertools.product(executes, approaches, scales):
        t0 = time.perf_counter()
        rows = evaluate_vla(vla_path, task, setting, episodes, execute_steps=c, workers=workers, noise_scale=scale,
                            seed_set=seed_set, approach_execute_steps=a)
        emit({"vla": str(vla_path), "task": task, "setting": setting, "seed_set": seed_set,
              "execute_steps": c, "approach_execute_steps": a or c, "noise_scale": scale, **episode_ends(rows),
              "cpu": torch.backends.cpu.get_cpu_capability(), "eval_s": round(time.perf_counter() - t0, 1)}, out)


if __name__ == "__main__":
    main()
