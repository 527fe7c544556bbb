"""How well aligned a policy arrives at the mouth of a connector, and how its episodes end.

    python benchmarks/vla_arrival.py --vla DIR/vla.pt --task ethernet [--episodes 20] [--execute 10]
    python benchmarks/vla_arrival.py --operator --task ethernet [--episodes 20]
    python benchmarks/vla_arrival.py --vla DIR/vla.pt --task ethernet --setting full --approach-execute 2 --execute 2

Runs critical-phase episodes on eval_base's first `--episodes` fixed seeds (the VLA as eval_base
runs it: re-planning every `--execute` steps at temperature 1; or the teleoperator, for reference)
and records, per episode, the plug's offset from the opening when its tip first comes within
`--height` mm above the mouth plane (`task_state()`'s tip_x, tip_y, tip_depth, yaw_error: the
connector tasks, ethernet and charger; and how far the plug leans from upright), the peak contact
force on the part, how the episode ended and where (the same offsets and depth at its last step: a
timeout that hovers from one that presses).
The success count alone does not say whether a lever sharpened the final alignment: this does.

With `--setting full` the episodes start from the full task's reset (the VLA re-planning every
`--approach-execute` steps until the critical-phase detector fires, as eval_base's PhaseCadence) and
each row also holds the state at the hand-over: where the tip is (lateral offset from the opening's
axis, height above the mouth), the plug's yaw error and lean from upright, how fast the tip moves, and where the grasp left
the plug in the hand (its offset from the task's nominal in-hand position, across the fingers and in
depth). The critical phase after a hand-over starts wherever the approach left it, which need not
be where the critical resets start: this says how far apart the two are. Each close of the right
jaws past their hold point is recorded too (`grasps`: the hand's grasp site relative to the plug's,
in the plug's frame, its misalignment about the closing axis, whether it took hold): why an episode
never hands over.

With `--reading` (a VLA only) it also asks whether the VLA arrives off because it misreads: at the
arrival step its goal head reads the scene (the VLA's own observation, its own proprio, as it acts)
and is compared with what a fresh operator would command from that state (`goal_offsets`, the
head's training target; the charger's operator with no aim error of its own): the right hand's
x / y error in mm and rz in deg, against that goal as the head was trained (from the drive target)
and from the hand's measured pose (the geometry: a hand that presses or lags leaves its target by
millimetres no camera shows), with the slope and correlation of prediction on each. A head that
reads to a fraction of the arrival offset leaves the miss to the actions; one whose error matches
it says the cameras are read too coarsely.
"""

from __future__ import annotations

import collections
import importlib
import json

import click
import numpy as np
import torch

from rlt.envs import scene
from rlt.envs.base import CLOSING_AXIS
from rlt.envs.geometry import quat_conj, quat_rotate, twist_about
from rlt.envs.registry import make_env, make_teleop
from rlt.eval.vla_eval import base_actor
from rlt.rl.online import evaluation_seeds, with_images

KEYS = ("tip_x", "tip_y", "tip_depth", "yaw_error")


@torch.no_grad()
def reading(env, obs, vla) -> dict:
    """The VLA's goal head on this observation against a fresh operator's goal offsets here: the
    right hand's errors (x / y mm, rz deg) and both values."""
    from rlt.vla.perception import RIGHT_RZ, RIGHT_X, RIGHT_Y, read_goal
    from rlt.vla.policy import obs_to_batch

    pred = read_goal(vla, obs_to_batch(with_images(env, obs), env.instruction))[0].numpy()
    tel = make_teleop(env)
    if hasattr(tel, "aim_xy"):  # the charger's operator aims with an error of its own: none here
        tel.aim_xy, tel.aim_yaw = np.zeros(2), 0.0
    tel.commands = tel.arm_commands(env)
    label = tel.goal_offsets()
    # The label is the command minus the drive target, which a hand that presses or lags leaves by
    # millimetres and no camera shows; the same command measured from the hand itself is the geometry.
    geometry = label.copy()
    geometry[RIGHT_X:RIGHT_X + 3] += env.target_pose("right")[0] - env.hand_pose("right")[0]
    err, err_geom = pred - label, pred - geometry
    mm = lambda v: [round(1e3 * float(v[j]), 2) for j in (RIGHT_X, RIGHT_Y)]
    return {"x_mm": 1e3 * float(err[RIGHT_X]), "y_mm": 1e3 * float(err[RIGHT_Y]), "rz_deg": float(np.degrees(err[RIGHT_RZ])),
            "geometry_x_mm": 1e3 * float(err_geom[RIGHT_X]), "geometry_y_mm": 1e3 * float(err_geom[RIGHT_Y]),
            "label_mm": mm(label), "geometry_mm": mm(geometry), "pred_mm": mm(pred)}


def tilt_deg(env) -> float:
    """How far the plug leans from upright (deg): the critical reset holds it tilted by up to 0.05
    rad on each axis, and the operator straightens it on the way down."""
    z = quat_rotate(env.body_quat("plug"), [0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0))))


def in_hand_offset_mm(env) -> list[float]:
    """The plug's position in the hand minus the task's nominal one (mm; hand frame x, y, z: along
    the closing axis, across the fingers, along the hand's axis)."""
    nominal = importlib.import_module(type(env).__module__).PLUG_IN_HAND
    return [round(1e3 * float(v), 2) for v in env.relative_pose("plug")[0] - nominal]


def handover_state(env, tip_before: np.ndarray) -> dict:
    """The state as the critical-phase detector fires (see the module doc)."""
    s = env.task_state()
    speed = 1e3 * float(np.linalg.norm(env.site_pos("plug_tip") - tip_before)) / env.dt
    return {"step": env.step_count, "lateral_mm": 1e3 * float(np.hypot(s["tip_x"], s["tip_y"])),
            "height_mm": -1e3 * float(s["tip_depth"]), "yaw_deg": float(np.degrees(s["yaw_error"])),
            # the side it comes from: the tip's direction from the opening's axis in the port's frame
            "bearing_deg": float(np.degrees(np.arctan2(s["tip_y"], s["tip_x"]))),
            "speed_mm_s": speed, "tilt_deg": tilt_deg(env), "in_hand_mm": in_hand_offset_mm(env)}


def grasp_offset(env) -> dict:
    """Where the right hand's grasp site is from the plug's (mm, the plug's frame: x along its long
    side = the jaws' closing axis when square, y across, z up) and how far the hand's closing axis
    is turned from the plug's x (deg, the squaring limit is Graspable.square_within)."""
    g = next(g for g in env.graspables if g.body == "plug")
    site = env.data.site_xpos[env._grasp_site[scene.HAND_SIDES.index(g.side)]]
    q_plug = env.body_quat("plug")
    d = quat_rotate(quat_conj(q_plug), site - env.site_pos("plug_grasp"))
    _, misaligned = twist_about(env.relative_pose("plug")[1], CLOSING_AXIS)
    return {"step": env.step_count, "offset_mm": [round(1e3 * float(v), 1) for v in d],
            "distance_mm": round(1e3 * float(np.linalg.norm(d)), 1), "misaligned_deg": round(float(np.degrees(misaligned)), 1)}


def run(env, policy, seed: int, height: float, setting: str = "critical", vla=None) -> dict:
    """One episode; with `vla`, its goal head's reading at the arrival step (`reading`). In the full
    task, each time the right jaws close past the hold point (where the env decides a grasp): where
    the hand was and whether it took hold (`grasps`)."""
    obs, info = env.reset(seed=seed, options={"setting": setting})
    policy.reset(seed=seed)
    arrival, handover, force, done, grasps = None, None, 0.0, False, []
    right = scene.HAND_SIDES.index("right")
    while not done:
        tip_before = env.site_pos("plug_tip").copy()
        grip_before, before = env._grip[right], grasp_offset(env) if setting == "full" else None
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        done = terminated or truncated
        if before is not None and grip_before < scene.GRIP_HOLD <= env._grip[right]:
            grasps.append({**before, "held": env.is_grasped("plug")})
        force = max(force, float(env.part_force_peak))
        if handover is None and setting == "full" and env.critical_latched:
            handover = handover_state(env, tip_before)
        s = env.task_state()
        # In the full task the plug starts on its stand, below the mouth plane: it arrives once handed over.
        if arrival is None and s["tip_depth"] > -height and (setting == "critical" or handover is not None):
            arrival = {"step": env.step_count, "lateral_mm": 1e3 * float(np.hypot(s["tip_x"], s["tip_y"])),
                       "yaw_deg": float(np.degrees(s["yaw_error"])), "tilt_deg": tilt_deg(env)}
            if vla is not None and not done:
                arrival["reading"] = reading(env, obs, vla)
    outcome = "success" if info["success"] else (info["failure_reason"] or "timeout")
    s = env.task_state()  # where the episode ended: a timeout that hovers differs from one that pushes
    end = {"lateral_mm": 1e3 * float(np.hypot(s["tip_x"], s["tip_y"])), "depth_mm": 1e3 * float(s["tip_depth"]),
           "yaw_deg": float(np.degrees(s["yaw_error"]))}
    return {"seed": seed, "outcome": outcome, "steps": env.step_count, "peak_force_n": round(force, 1),
            "handover": handover, "arrival": arrival, "end": end, "grasps": grasps}


@click.command()
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(["ethernet", "charger"]))
@click.option("--vla", "vla_path", type=click.Path(exists=True, dir_okay=False), help="A VLA checkpoint.")
@click.option("--operator", is_flag=True, help="Run the teleoperator instead of a VLA.")
@click.option("--episodes", default=20, show_default=True, type=click.IntRange(min=1))
@click.option("--execute", default=10, show_default=True, type=click.IntRange(1, 50), help="Steps per chunk before re-planning.")
@click.option("--setting", default="critical", show_default=True, type=click.Choice(["critical", "full"]),
              help="Where the episodes start; full also records the state at the hand-over.")
@click.option("--approach-execute", default=None, type=click.IntRange(1, 50),
              help="With --setting full: re-plan every this many steps before the hand-over (default: --execute).")
@click.option("--seed-set", default="report", show_default=True, type=click.Choice(["report", "tuning"]),
              help="eval_base's seeds (report) or the range no reported number uses (tuning).")
@click.option("--height", default=3.0, show_default=True, type=click.FloatRange(min=0.0), help="mm above the mouth plane.")
@click.option("--reading", is_flag=True, help="Also read the VLA's goal head at arrival (see the module doc).")
@click.option("--json-out", type=click.Path(dir_okay=False), help="Write the per-episode rows here.")
def main(task, vla_path, operator, episodes, execute, setting, approach_execute, seed_set, height, reading, json_out):
    if operator == bool(vla_path):
        raise click.UsageError("give exactly one of --vla and --operator")
    if reading and not vla_path:
        raise click.UsageError("--reading reads a VLA's goal head: give --vla")
    torch.set_num_threads(1)
    if operator:
        env = make_env(task, setting, render=False)
        policy = make_teleop(env)  # a Policy already: reset(seed) re-seeds it per episode
    else:
        from rlt.vla.checkpoint import load_vla
        from rlt.vla.policy import VLAPolicy

        vla = load_vla(vla_path, device="cpu")
        env = make_env(task, setting, image_size=vla.config.image_size, render=False)
        policy = base_actor(VLAPolicy(vla, execute_steps=execute, instruction=env.instruction), env,
                            approach_execute if setting == "full" else None)
    env.reset(seed=0, options={"setting": setting})
    missing = [k for k in KEYS if k not in env.task_state()]
    if missing:
        raise click.UsageError(f"{task}'s task_state() has no {missing}")
    rows = []
    with torch.no_grad():
        for seed in evaluation_seeds(setting, episodes, seed_set):
            rows.append(run(env, policy, seed, height / 1e3, setting, vla if reading else None))
            h, a = rows[-1]["handover"], rows[-1]["arrival"]
            where = ("never arrived" if a is None else
                     f"step {a['step']:3d}  {a['lateral_mm']:4.1f} mm  {a['yaw_deg']:+5.1f} deg  tilt {a['tilt_deg']:3.1f} deg")
            if a is not None and "reading" in a:
                r = a["reading"]
                where += f"  (reads {r['x_mm']:+4.1f} / {r['y_mm']:+4.1f} mm {r['rz_deg']:+4.1f} deg off)"
            if setting == "full":
                where = ("never handed over" if h is None else
                         f"hand-over step {h['step']:3d} {h['lateral_mm']:4.1f} mm off {h['height_mm']:4.1f} up "
                         f"{h['yaw_deg']:+5.1f} deg tilt {h['tilt_deg']:3.1f} deg {h['speed_mm_s']:3.0f} mm/s, in hand y {h['in_hand_mm'][1]:+4.1f} "
                         f"z {h['in_hand_mm'][2]:+4.1f} mm") + "; " + where
            e = rows[-1]["end"]
            print(f"seed {seed}: {rows[-1]['outcome']:>12}  {where}  peak {rows[-1]['peak_force_n']:5.1f} N"
                  f"  end {e['lateral_mm']:4.1f} mm {e['depth_mm']:+5.1f} mm deep {e['yaw_deg']:+5.1f} deg", flush=True)
    env.close()
    arrived = [r["arrival"] for r in rows if r["arrival"] is not None]
    lat = np.array([a["lateral_mm"] for a in arrived])
    yaw = np.abs([a["yaw_deg"] for a in arrived])
    tilt = np.array([a["tilt_deg"] for a in arrived])
    ends = collections.Counter(r["outcome"] for r in rows)
    print(f"{'operator' if operator else vla_path} on {task} ({setting}), {episodes} {seed_set} episodes, "
          f"CPU {torch.backends.cpu.get_cpu_capability()}")
    print(f"  ends: {dict(ends.most_common())}")
    q = lambda x: " / ".join(f"{v:.1f}" for v in np.percentile(x, [25, 50, 75]))
    handed = [r for r in rows if r["handover"] is not None]
    if setting == "full":
        print(f"  handed over {len(handed)}/{episodes}; successes among them {sum(r['outcome'] == 'success' for r in handed)}")
        attempts = [g for r in rows for g in r["grasps"]]
        missed = [g for g in attempts if not g["held"]]
        print(f"  grasps: {len(attempts)} closes in {episodes} episodes, {len(attempts) - len(missed)} took hold; "
              f"episodes never holding {sum(not any(g['held'] for g in r['grasps']) for r in rows)}")
        for name, group in (("held", [g for g in attempts if g["held"]]), ("missed", missed)):
            if group:
                off = np.abs([g["offset_mm"] for g in group])
                print(f"    {name} ({len(group)}): distance mm {q([g['distance_mm'] for g in group])}, |x| {q(off[:, 0])}, "
                      f"|y| {q(off[:, 1])}, |z| {q(off[:, 2])}, misaligned deg {q([g['misaligned_deg'] for g in group])}")
    if handed:
        hs = [r["handover"] for r in handed]
        print(f"  at the hand-over (25/50/75 %): lateral mm {q([h['lateral_mm'] for h in hs])}, height mm "
              f"{q([h['height_mm'] for h in hs])}, bearing deg {q([h['bearing_deg'] for h in hs])}, |yaw| deg {q(np.abs([h['yaw_deg'] for h in hs]))} (max "
              f"{np.abs([h['yaw_deg'] for h in hs]).max():.1f}), tilt deg {q([h['tilt_deg'] for h in hs])}, speed mm/s {q([h['speed_mm_s'] for h in hs])}, "
              f"in hand across mm {q([h['in_hand_mm'][1] for h in hs])}")
        for outcome in sorted({r["outcome"] for r in handed}):
            group = [r for r in handed if r["outcome"] == outcome]
            print(f"    {outcome:>14} ({len(group)}): |yaw| at hand-over {q(np.abs([r['handover']['yaw_deg'] for r in group]))}, "
                  f"at the end {q(np.abs([r['end']['yaw_deg'] for r in group]))}; end lateral mm {q([r['end']['lateral_mm'] for r in group])}")
    if arrived:
        print(f"  arrived {len(arrived)}/{episodes}: lateral mm (25/50/75 %) {q(lat)}, |yaw| deg {q(yaw)}, tilt deg {q(tilt)}")
        read = [a["reading"] for a in arrived if "reading" in a]
        if read:
            print(f"  goal head at arrival, |error| (25/50/75 %): x mm {q(np.abs([r['x_mm'] for r in read]))}, "
                  f"y mm {q(np.abs([r['y_mm'] for r in read]))}, rz deg {q(np.abs([r['rz_deg'] for r in read]))}; "
                  f"against the goal from the hand itself: x mm {q(np.abs([r['geometry_x_mm'] for r in read]))}, "
                  f"y mm {q(np.abs([r['geometry_y_mm'] for r in read]))}")
            lab, geo, pred = (np.array([r[k] for r in read]) for k in ("label_mm", "geometry_mm", "pred_mm"))
            if len(read) > 2:
                print("  prediction against label / geometry, slope (corr): "
                      + ", ".join(f"{n} {np.polyfit(t[:, j], pred[:, j], 1)[0]:.2f} ({np.corrcoef(t[:, j], pred[:, j])[0, 1]:.2f})"
                                  for t in (lab, geo) for j, n in enumerate("xy")))
    if json_out:
        with open(json_out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
