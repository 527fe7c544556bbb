"""How many pixels a millimetre of the part's offset moves it in each camera, just before the grasp.

    python benchmarks/grasp_visibility.py [--task ethernet] [--seeds 3,4] [--above 0.045,0.02]
        [--shift 0.01] [--image-size 64] [--wrist-pos "0 -0.045 -0.02"]
        [--wrist-xyaxes "1 0 0 0 0.84 0.54"] [--wrist-fovy 75] [--learn 3000 --learn-steps 2000]

For each seed the operator drives from the full-task reset until its grasping hand is within 12 mm
of the part's grasp site sideways and less than `--above` above it; there the part alone is moved
by +-`--shift` along world x and y (no physics step, the hand stays) and every camera is rendered.
The part's pixels are those that change when it is taken out of the scene; the table prints how far
their centroid moves per mm of offset, per camera and axis. A policy that must correct a lateral
error of a few mm at the grasp needs that error to move the part by a pixel or more in some
camera (docs/findings.md, issue 18, 2026-12-21). `--wrist-*` try another wrist camera (both
hands; `rlt.envs.scene.WRIST_CAMERA`, in the hand's frame).

`--learn N` then asks whether a VLA backbone can *learn* to read the offset there: N views, each at
such a state (stopped 15-50 mm above, drawn per view) with the part (or, `--learn-move hand`, the
hand, so the part-stand relation gives nothing away) moved by up to +-15 mm along x and y, labelled with the operator's goal offsets at that state (`Teleoperator.goal_offsets`); the
backbone and goal head of a fresh default VLA train on them (`rlt.vla.perception.train_perception`,
proprio at its mean: the cameras alone) for `--learn-steps`, and the goal head's error and
correlation on 300 views of other seeds are printed, for the right hand's x and y.
"""

from __future__ import annotations

import click
import mujoco
import numpy as np

from rlt.envs import scene
from rlt.envs.base import CAMERAS
from rlt.envs.registry import TASKS, make_env, make_teleop
from rlt.vla.perception import NEAR, approach_until, grasp_views


def seed_pairs(first: int, n: int):
    """(env_seed, teleop_seed) = (s, s) for s from `first`: this benchmark's own seeds."""
    return ((s, s) for s in range(first, first + n))


def learn(env, n: int, steps: int, image_size: int, move: str = "part") -> None:
    import torch

    from rlt.vla.model import VLA, VLAConfig
    from rlt.vla.perception import RIGHT_X, RIGHT_Y, PerceptionConfig, goal_predictions, train_perception

    torch.set_num_threads(1)
    train_views = grasp_views(env, seed_pairs(5_000_001, 3 * n), n, move=move)
    test_views = grasp_views(env, seed_pairs(6_000_001, 900), 300, move=move)
    torch.manual_seed(0)
    vla = VLA(VLAConfig(image_size=image_size))
    train_perception(vla, [train_views], PerceptionConfig(steps=steps, resets_critical=1))
    pred, g = goal_predictions(vla, test_views), test_views["goal"]
    for name, k in (("x", RIGHT_X), ("y", RIGHT_Y)):
        err = np.abs(pred[:, k] - g[:, k])
        print(f"  learned reading ({n} views, {move} moved, {steps} steps), held-out {len(g)} views: {name} error median "
              f"{np.median(err) * 1e3:.1f} mm (label spread {g[:, k].std() * 1e3:.1f} mm), "
              f"corr {np.corrcoef(pred[:, k], g[:, k])[0, 1]:.2f}", flush=True)


def part_centroid(env, qadr: int, q: np.ndarray, offset) -> dict[str, tuple[float, int]]:
    """Per camera: the centroid (pixels, along the image's (x, y)) and size of the part's pixels
    with the part (free joint at qpos `qadr`) at `q` moved by `offset` (world x, y)."""
    def render(pos_shift):
        env.data.qpos[qadr:qadr + 7] = q
        env.data.qpos[qadr:qadr + 3] += pos_shift
        mujoco.mj_forward(env.model, env.data)
        return env.render_cameras()

    shown = render(np.array([*offset, 0.0]))
    hidden = render(np.array([0.0, 0.0, -10.0]))  # out of every view
    render(np.zeros(3))
    out = {}
    for cam in CAMERAS:
        mask = np.abs(shown[cam].astype(int) - hidden[cam].astype(int)).sum(-1) > 30
        ys, xs = np.nonzero(mask)
        out[cam] = (np.array([xs.mean(), ys.mean()]) if len(xs) else np.full(2, np.nan), int(mask.sum()))
    return out


@click.command()
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(sorted(TASKS)))
@click.option("--seeds", default="3,4", show_default=True, help="Full-task reset seeds (comma-separated).")
@click.option("--above", default="0.045,0.02", show_default=True, help="Heights (m) above the grasp site to stop at.")
@click.option("--shift", default=0.01, show_default=True, help="Part offset (m) along x and y, each way.")
@click.option("--image-size", default=64, show_default=True)
@click.option("--wrist-pos", default=scene.WRIST_CAMERA["pos"], show_default=True)
@click.option("--wrist-xyaxes", default=scene.WRIST_CAMERA["xyaxes"], show_default=True)
@click.option("--wrist-fovy", default=float(scene.WRIST_CAMERA["fovy"]), show_default=True)
@click.option("--learn", "learn_views", default=0, show_default=True, type=click.IntRange(min=0),
              help="Then train a goal head on this many offset views and test it (0: skip).")
@click.option("--learn-steps", default=2000, show_default=True, type=click.IntRange(min=1))
@click.option("--learn-move", default="part", show_default=True, type=click.Choice(["part", "hand"]),
              help="What the offset views move: the part (off its stand) or the hand (the part stays put).")
def main(task, seeds, above, shift, image_size, wrist_pos, wrist_xyaxes, wrist_fovy, learn_views, learn_steps,
         learn_move):
    try:
        seeds = [int(s) for s in seeds.split(",")]
        heights = [float(h) for h in above.split(",")]
    except ValueError:
        raise click.BadParameter("--seeds and --above are comma-separated numbers") from None
    if len(wrist_pos.split()) != 3 or len(wrist_xyaxes.split()) != 6:
        raise click.BadParameter("--wrist-pos takes 3 numbers and --wrist-xyaxes 6, space-separated")
    scene.WRIST_CAMERA = {"pos": wrist_pos, "xyaxes": wrist_xyaxes, "fovy": wrist_fovy}
    env = make_env(task, "full", image_size=image_size, render=False)
    part = env.graspables[0]
    qadr = env.model.jnt_qposadr[env.model.body_jntadr[env.model.body(part.body).id]]
    print(f"{task}: part {part.body} ({part.side} hand), wrist camera {scene.WRIST_CAMERA}, {image_size} px; "
          f"centroid shift in pixels per mm of part offset, (image x, image y); part pixels in brackets")
    for height in heights:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            d = approach_until(env, make_teleop(env, seed=seed), obs, part.side, part.body, height)
            if d is None:
                print(f"  seed {seed}: the operator never came within {NEAR * 1e3:.0f} mm / {height * 1e3:.0f} mm")
                continue
            q = env.data.qpos[qadr:qadr + 7].copy()
            base = part_centroid(env, qadr, q, (0.0, 0.0))
            moved = []  # per axis: the part at -shift and +shift (every camera rendered once each)
            for axis in (0, 1):
                lo, hi = np.zeros(2), np.zeros(2)
                lo[axis], hi[axis] = -shift, shift
                moved.append((part_centroid(env, qadr, q, lo), part_centroid(env, qadr, q, hi)))
            cells = []
            for cam in CAMERAS:
                per_axis = [(c_hi[cam][0] - c_lo[cam][0]) / (2 * shift * 1e3) for c_lo, c_hi in moved]
                cells.append(f"{cam} x ({per_axis[0][0]:+.2f}, {per_axis[0][1]:+.2f}) "
                             f"y ({per_axis[1][0]:+.2f}, {per_axis[1][1]:+.2f}) [{base[cam][1]}]")
            print(f"  {d[2] * 1e3:4.0f} mm above, {np.hypot(d[0], d[1]) * 1e3:4.1f} mm off, seed {seed}: "
                  + "; ".join(cells), flush=True)
    if learn_views:
        learn(env, learn_views, learn_steps, image_size, learn_move)
    env.close()


if __name__ == "__main__":
    main()
