"""How closely a VLA imitates the operator's first move from a reset: the fit slope per action dim.

    python benchmarks/vla_fit_check.py --vla data/vla/ethernet.pt --task ethernet [--seed-base 60000]
        [--resets 30] [--flow-steps 10] [--shuffle-images] [--goal]

For each of `--resets` critical-phase resets (env seeds seed-base + i): the mean of the first 10
steps of the VLA's chunk (8 flow samples) and of the operator's intended actions along its own
noise-free path from the same reset; then, per dimension of the right arm (x, y, z, rz), the
regression slope of the VLA's on the operator's (1 = imitated, 0 = ignores what the reset needs)
and their correlation. `--shuffle-images` gives the VLA another reset's cameras: slopes that stay
up then come from proprio alone. `--goal` also compares the VLA's goal head (VLA.predict_goal) with
the operator's goal offsets at the reset (Teleoperator.goal_offsets), for a VLA trained with a goal
loss: how well z says where the hand should go. docs/findings.md ("levers measured for issue 18") used it.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rlt.envs.base import CAMERAS
from rlt.envs.registry import TASKS, make_env, make_teleop
from rlt.vla.checkpoint import load_vla
from rlt.vla.policy import obs_to_batch

DIMS = {"x": 7, "y": 8, "z": 9, "rz": 12}  # the right arm's translation and yaw
GOAL_DIMS = {"x": (6, "mm", 1e3), "y": (7, "mm", 1e3), "z": (8, "mm", 1e3), "rz": (11, "deg", 180 / np.pi)}  # right arm


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vla", required=True)
    ap.add_argument("--task", required=True, choices=sorted(TASKS))
    ap.add_argument("--seed-base", type=int, default=60_000)
    ap.add_argument("--resets", type=int, default=30)
    ap.add_argument("--flow-steps", type=int, default=10)
    ap.add_argument("--shuffle-images", action="store_true")
    ap.add_argument("--goal", action="store_true", help="Also check the goal head against the operator's goal offsets.")
    args = ap.parse_args()
    torch.set_num_threads(1)
    vla = load_vla(args.vla, device="cpu").eval()
    env = make_env(args.task, "critical", image_size=vla.config.image_size, render=True)
    ops, preds, goals, goal_preds = [], [], [], []
    for i in range(args.resets):
        if args.shuffle_images:
            other, _ = env.reset(seed=args.seed_base + 1000 + i)
        obs, _ = env.reset(seed=args.seed_base + i)
        if args.shuffle_images:
            obs = {**obs, **{c: other[c] for c in CAMERAS}}
        one = obs_to_batch(obs, env.instruction)
        batch = {k: (v.repeat(8, *[1] * (v.dim() - 1)) if torch.is_tensor(v) else v * 8) for k, v in one.items()}
        noise = torch.randn(8, vla.config.chunk_size, vla.config.action_dim, generator=torch.Generator().manual_seed(i))
        with torch.no_grad():
            chunk = vla.sample_chunk(batch, noise=noise, num_steps=args.flow_steps).numpy()
            if args.goal:  # on one copy of the frame
                goal_preds.append((vla.predict_goal(vla.embed(one), vla._valid(one))[0] / vla.goal_scale).numpy())
        tel, labels = make_teleop(env, seed=i), []
        for k in range(10):
            tel.act(obs)
            if k == 0 and args.goal:
                goals.append(tel.goal_offsets())
            labels.append(tel.intended)
            obs, *_ = env.step(tel.intended)
        ops.append(np.mean(labels, 0))
        preds.append(chunk[:, :10].mean((0, 1)))
    env.close()
    ops, preds = np.array(ops), np.array(preds)
    print(f"{args.vla} on {args.resets} {args.task} resets from seed {args.seed_base}"
          f"{' (other resets images)' if args.shuffle_images else ''}, CPU {torch.backends.cpu.get_cpu_capability()}")
    for name, d in DIMS.items():
        slope = np.polyfit(ops[:, d], preds[:, d], 1)[0]
        corr = np.corrcoef(ops[:, d], preds[:, d])[0, 1]
        print(f"  {name:>2}: slope {slope:+.2f}  corr {corr:+.2f}  (operator std {ops[:, d].std():.3f}, VLA std {preds[:, d].std():.3f})")
    if args.goal:
        goals, goal_preds = np.array(goals), np.array(goal_preds)
        print("  goal head vs the operator's goal offsets at the reset (right arm):")
        for name, (d, unit, k) in GOAL_DIMS.items():
            slope = np.polyfit(goals[:, d], goal_preds[:, d], 1)[0]
            corr = np.corrcoef(goals[:, d], goal_preds[:, d])[0, 1]
            err = np.median(np.abs(goal_preds[:, d] - goals[:, d])) * k
            print(f"  {name:>2}: slope {slope:+.2f}  corr {corr:+.2f}  median abs error {err:.2f} {unit} "
                  f"(operator std {goals[:, d].std() * k:.2f} {unit})")


if __name__ == "__main__":
    main()
