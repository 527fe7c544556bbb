"""The learned handoff and the learned reward on held-out episodes (issue 21, part 1).

    python benchmarks/autonomy_check.py --vla data/vla/ethernet.pt --task ethernet \
        --train 20,10 --heldout 10,5 --near-miss 10,5 --out autonomy.json [--demos data/demos/ethernet]

Records operator episodes (full task and critical-phase resets; seeds from the teleop-statistics
stream, which the demos and so the VLA never saw) and near-miss episodes of deliberately bad
scripted policies (push_only; lateral_servo where the task has one), or reads the operator's
episodes from a demos dir (split by whole episodes). Trains both classifiers on the frozen VLA's
features, then measures on the held-out episodes: the handoff's timing error against the
privileged critical-phase detector and the reward's precision, recall and false-positive rate;
and runs the checks an RL run would (check_handoff, check_precision). Prints a summary and writes
everything (with per-episode rows) as JSON to --out. Exit code 0 unless --strict and a check failed.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import click
import torch

from rlt.autonomy.classifiers import ClassifierConfig, episodes_from_demos, record_episode, save_classifier
from rlt.autonomy.handoff import HandoffConfig, check_handoff, handoff_metrics, train_handoff
from rlt.autonomy.reward import RewardConfig, check_precision, reward_metrics, train_reward
from rlt.data.collect import episode_seeds
from rlt.envs.registry import TASKS, make_env
from rlt.vla.checkpoint import load_vla
from rlt.vla.demos import split_heldout
from vla_single_task import pair  # benchmarks/ is on the path when run as a script


def record(task: str, image_size: int, counts: dict[str, tuple[int, int]], near_miss: tuple[int, int], seed: int,
           stride: int, hold_steps: int) -> tuple[list, list]:
    """(train, held-out) labelled episodes: operator episodes per setting, then near misses."""
    train, held = [], []
    for setting, (n_train, n_held) in counts.items():
        env = make_env(task, setting, image_size=image_size, render=False)
        for i, (e, t) in enumerate(episode_seeds(seed, task, setting, "stats", n_train + n_held)):
            (train if i < n_train else held).append(record_episode(env, "teleop", e, t, stride, hold_steps))
        env.close()
    policies = ["push_only", "lateral_servo"] if task in ("ethernet", "charger") else ["push_only"]
    env = make_env(task, "critical", image_size=image_size, render=False)
    # Another base seed: the near misses start from other resets than the operator's episodes.
    for i, (e, _) in enumerate(episode_seeds(seed + 1, task, "critical", "stats", sum(near_miss))):
        # Bad policies end pressed on the rim within ~50 steps (or stall to the 12 s timeout): cap them.
        ep = record_episode(env, policies[i % len(policies)], e, stride=max(1, stride // 2), max_steps=100)
        (train if i < near_miss[0] else held).append(ep)
    env.close()
    return train, held


def outcome(check, *args) -> str:
    try:
        check(*args)
        return "ok"
    except ValueError as e:
        return str(e)


@click.command()
@click.option("--vla", "vla_path", type=click.Path(exists=True, dir_okay=False), required=True)
@click.option("--task", type=click.Choice(sorted(TASKS)), required=True)
@click.option("--demos", "demos_dir", type=click.Path(exists=True, file_okay=False), default=None,
              help="Read the operator's episodes from this demos dir instead of recording them.")
@click.option("--heldout-frac", type=click.FloatRange(0.0, 1.0, max_open=True), default=0.3, show_default=True,
              help="With --demos: share of its episodes held out.")
@click.option("--train", "train_counts", default="20,10", show_default=True,
              help="Operator episodes to train on: full task, critical-phase reset.")
@click.option("--heldout", "held_counts", default="10,5", show_default=True,
              help="Held-out operator episodes: full task, critical-phase reset.")
@click.option("--near-miss", default="10,5", show_default=True, help="Near-miss episodes: train, held out.")
@click.option("--stride", type=click.IntRange(1), default=5, show_default=True,
              help="Control steps between frames: the base VLA's re-plan cadence the handoff is checked at.")
@click.option("--hold-steps", type=click.IntRange(0), default=25, show_default=True,
              help="Steps the hands hold still after a success (its positive frames).")
@click.option("--steps", type=click.IntRange(1), default=500, show_default=True, help="Training steps per classifier.")
@click.option("--consecutive", type=click.IntRange(1), default=3, show_default=True,
              help="Handoff hysteresis (re-plans).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=click.IntRange(1), default=1, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write the measurements as JSON here.")
@click.option("--save", "save_dir", type=click.Path(file_okay=False), default=None,
              help="Save the two classifiers (handoff.pt, reward.pt) here.")
@click.option("--strict", is_flag=True, help="Exit non-zero when a check fails.")
def main(vla_path, task, demos_dir, heldout_frac, train_counts, held_counts, near_miss, stride, hold_steps, steps,
         consecutive, seed, threads, out, save_dir, strict):
    torch.set_num_threads(threads)
    train_n, held_n, near_n = (pair(train_counts, "--train"), pair(held_counts, "--heldout"),
                               pair(near_miss, "--near-miss"))
    vla = load_vla(vla_path, device="cpu").eval()
    t0 = time.perf_counter()
    counts = {"full": (train_n[0], held_n[0]), "critical": (train_n[1], held_n[1])}
    if demos_dir:
        counts = {}  # only the near misses are recorded
    train, held = record(task, vla.config.image_size, counts, near_n, seed, stride, hold_steps)
    if demos_dir:
        demo_train, demo_held = split_heldout(episodes_from_demos(demos_dir, stride), heldout_frac, seed)
        train, held = demo_train + train, demo_held + held
    t_record = time.perf_counter() - t0
    cfg, reward_cfg = ClassifierConfig(steps=steps, seed=seed), RewardConfig()
    handoff_cfg = HandoffConfig(consecutive=consecutive)
    t0 = time.perf_counter()
    handoff, reward = train_handoff(vla, train, cfg), train_reward(vla, train, cfg)
    t_train = time.perf_counter() - t0
    if save_dir:
        for model in (handoff, reward):
            save_classifier(model, Path(save_dir) / f"{model.name}.pt", cfg)
    result = {
        "task": task, "vla": str(vla_path), "vla_hash": vla.checkpoint_hash, "demos": demos_dir,
        "cpu": torch.backends.cpu.get_cpu_capability(), "threads": threads, "seed": seed, "stride": stride,
        "classifier": asdict(cfg), "handoff_config": asdict(handoff_cfg), "reward_config": asdict(reward_cfg),
        "episodes": {split: {"full": sum(e.setting == "full" for e in eps), "frames": sum(len(e) for e in eps),
                             "near_miss": sum(e.source not in ("teleop", "demos") for e in eps), "total": len(eps)}
                     for split, eps in (("train", train), ("heldout", held))},
        "handoff": handoff_metrics(handoff, held, handoff_cfg),
        "reward": reward_metrics(reward, held, reward_cfg.threshold),
        "checks": {"handoff": outcome(check_handoff, handoff, held, handoff_cfg),
                   "reward": outcome(check_precision, reward, held, reward_cfg)},
        "seconds": {"record": round(t_record, 2), "train": round(t_train, 2)},
    }
    h, r = result["handoff"]["all"], result["reward"]["all"]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
    n = result["episodes"]
    click.echo(f"{task}: {n['train']['total']} train / {n['heldout']['total']} held-out episodes, "
               f"CPU {result['cpu']}, record {t_record:.0f} s, train {t_train:.0f} s")
    click.echo(f"handoff: {h['episodes']} held-out full-task episodes, never fired {fmt(h['never_fired_share'])}, "
               f"early {fmt(h['early_share'])}, error steps median {fmt(h['error_steps_q50'])} "
               f"[q10 {fmt(h['error_steps_q10'])}, q90 {fmt(h['error_steps_q90'])}]; "
               f"check: {result['checks']['handoff']}")
    click.echo(f"reward: precision {fmt(r['precision'])}, recall {fmt(r['recall'])}, false-positive rate "
               f"{fmt(r['false_positive_rate'])} ({r['positives']} of {r['frames']} frames positive), false-success "
               f"episodes {r['false_success_episodes']}/{r['failed_episodes']}; check: {result['checks']['reward']}")
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
    if strict and any(v != "ok" for v in result["checks"].values()):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
