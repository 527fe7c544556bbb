"""One DAgger round for the base VLA: corrective data from its own rollouts, fine-tune, evaluate.

    python benchmarks/vla_relabel.py --src DIR --out DIR [--variant corrective|control]
        [--mode takeover|relabel] [--episodes 0,100] [--takeovers 3] [--operator-share 0.3]
        [--approach-execute-steps 2] [--execute-steps 10] [--steps 1500] [--lr 3e-4] [--eval 50,20]
        [--seed-set report] [--keep-grasp 0 | --keep-source] [--keep-batch 16] [--train-seed 0] [--workers 1]

The measurement behind issue 18's "corrective data" lever (docs/findings.md). `--src` is a
`benchmarks/vla_single_task.py` output directory (its demos/, corpus/, vla.pt and train.json).
1. `rlt.data.relabel.relabel_rollouts` on `--episodes` (critical,full) seeds, the source VLA driving
   at the base's cadence: `--mode takeover`, the operator takes over `--takeovers` times per seed
   shortly before the learner's episode ends and its continuation is recorded; `--mode relabel`,
   every learner frame gets the operator's one-step label (the operator drives a chunk with
   probability `--operator-share`). Written once to `--out`/data/<task> (reused when present).
2. With `--mode relabel`, the goal head's error (right hand, x / y, proprio at its mean, as
   `rlt.vla.perception` measures it) on the learner's own pre-handoff frames, beside operator
   approach views.
3. The source VLA is fine-tuned for `--steps` on demos + corpus (+ the corrective episodes for
   `--variant corrective`; `control` is the same fine-tune without them, so extra training alone
   is measured apart), normalization kept; with `--keep-grasp N` each step also adds the goal loss on
   `--keep-batch` of N grasp views (the hand moved off the plug just before the grasp;
   `rlt.vla.perception.render_grasp_views`, `PerceptionConfig.keep_batch`; the source's own when
   vla_single_task kept the same ones in it), with `--keep-source` on all the views the source kept
   (its views.pkl: resets, grasp and mouth views alike); then evaluated as eval_base (critical, full) on
   `--seed-set` seeds, re-planning every `--approach-execute-steps` before the handoff (eval_base's 2),
   every `--execute-steps` after (C = 10, RLT's reference cadence).
Each evaluation appends a line to `--out`/results.jsonl.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click
import numpy as np
import torch

from rlt.data.demos import decode_images, image_frames, load_dataset, stack_vectors
from rlt.data.relabel import RelabelConfig, relabel_rollouts
from rlt.envs.base import CAMERAS
from rlt.eval.vla_eval import evaluate_vla
from rlt.vla.checkpoint import load_vla, save_vla
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes
from rlt.vla.perception import PerceptionConfig, goal_errors, inside_clip, render_grasp_views, render_views, view_batches
from rlt.vla.train import TrainConfig, pretrain
from vla_single_task import emit, episode_ends, pair, saved_views  # benchmarks/ is on the path when run as a script

def source_grasp_views(src: Path, task: str, n: int, image_size: int, max_yaw: float = 0.0) -> dict:
    """`n` grasp views of stream 0 (`render_grasp_views`, the hand turned by up to `max_yaw`): the
    ones vla_single_task kept in `src` when it rendered the same (views.json), else rendered here."""
    saved = saved_views(src)
    if saved is not None:
        spec, views = saved
        same = {"task": task, "image_size": image_size, "grasp_views": n, "seed": 0,
                "grasp_offset": PerceptionConfig.grasp_offset, "grasp_yaw": max_yaw}
        if all(spec.get(k, 0.0 if k == "grasp_yaw" else None) == v for k, v in same.items()):
            return views[-1]  # collect_views puts a task's grasp views last
    return render_grasp_views(task, n, image_size, seed=0, max_yaw=max_yaw)


def goal_error(vla, views: dict) -> dict:
    """Median |error| (mm) of the right hand's goal x / y on `views` whose label is inside the clip."""
    inside = inside_clip(views["goal"])
    if not inside.any():
        return {"views": 0}
    err = goal_errors(vla, {**views, "images": views["images"][inside], "goal": views["goal"][inside]})
    return {"views": int(inside.sum()), "x_mm": round(err["x_mm"], 2), "y_mm": round(err["y_mm"], 2)}


def learner_views(root: Path, instruction: str) -> dict:
    """The image frames of the full-task relabelled episodes at `root` before the handoff, as
    perception views (images, the operator's goal offsets and the frames' proprio)."""
    ds = load_dataset(root)
    images, goals, proprio = [], [], []
    for _, meta in ds.episodes.iterrows():
        if meta["setting"] != "full":
            continue
        df = ds.load_episode(int(meta["episode"]))
        frames = image_frames(df)
        pre = (df["phase"].to_numpy()[frames] == "pre_critical")
        images.append(np.stack([decode_images(df, cam) for cam in CAMERAS], axis=1)[pre])
        goals.append(stack_vectors(df, "goal")[frames][pre])
        proprio.append(stack_vectors(df, "proprio")[frames][pre])
    return {"images": np.concatenate(images), "goal": np.concatenate(goals), "proprio": np.concatenate(proprio),
            "instruction": instruction}


@click.command()
@click.option("--src", required=True, type=click.Path(exists=True, file_okay=False),
              help="A vla_single_task.py output directory (demos/, corpus/, vla.pt, train.json).")
@click.option("--out", required=True, type=click.Path(file_okay=False))
@click.option("--variant", default="corrective", show_default=True, type=click.Choice(["corrective", "control"]))
@click.option("--mode", default="takeover", show_default=True, type=click.Choice(["takeover", "relabel"]))
@click.option("--episodes", default="0,100", show_default=True, help="Learner rollouts (seeds): critical,full.")
@click.option("--takeovers", default=3, show_default=True, type=click.IntRange(min=1), help="Takeovers per seed.")
@click.option("--operator-share", default=0.0, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="--mode relabel: the chance that the operator drives a chunk.")
@click.option("--approach-execute-steps", default=2, show_default=True, type=click.IntRange(1, 50),
              help="Re-plan every this many steps before the critical-phase detector fires (eval_base's default).")
@click.option("--execute-steps", default=10, show_default=True, type=click.IntRange(1, 50),
              help="Re-plan every this many steps once the critical phase runs (C = 10: RLT's reference).")
@click.option("--steps", default=1500, show_default=True, type=click.IntRange(min=1))
@click.option("--lr", default=3e-4, show_default=True)
@click.option("--eval", "eval_counts", default="50,20", show_default=True, help="Evaluation episodes: critical,full.")
@click.option("--seed-set", default="report", show_default=True, type=click.Choice(["report", "tuning"]))
@click.option("--keep-grasp", default=0, show_default=True, type=click.IntRange(min=0),
              help="Grasp views (rlt.vla.perception.render_grasp_views) kept in the fine-tune's goal loss; 0 = none.")
@click.option("--keep-batch", default=16, show_default=True, type=click.IntRange(min=1),
              help="With --keep-grasp or --keep-source: views per fine-tune step.")
@click.option("--grasp-yaw", default=0.0, show_default=True, type=click.FloatRange(0.0, 0.8),
              help="With --keep-grasp: turn the hand by up to this (rad) in those views (PerceptionConfig.grasp_yaw); "
                   "with --keep-source too, they are added to the source's views.")
@click.option("--keep-source", is_flag=True,
              help="Keep every view the source kept in its training (its views.pkl) in the fine-tune's goal loss.")
@click.option("--train-seed", default=0, show_default=True, help="Seeds the fine-tune (data order, noise, views).")
@click.option("--threads", default=1, show_default=True)
@click.option("--workers", default=1, show_default=True, help="Processes for the rollouts and evaluation.")
def main(src, out, variant, mode, episodes, takeovers, operator_share, approach_execute_steps, execute_steps, steps, lr,
         eval_counts, seed_set, keep_grasp, keep_batch, grasp_yaw, keep_source, train_seed, threads, workers):
    src, out = Path(src), Path(out)
    critical, full = pair(episodes, "--episodes")
    n_crit, n_full = pair(eval_counts, "--eval")
    trained = json.loads((src / "train.json").read_text())
    (task,) = trained["tasks"]
    args = trained["args"]
    vla = load_vla(src / "vla.pt", device="cpu")
    relabel = RelabelConfig(mode=mode, episodes_full=full, episodes_critical=critical, takeovers=takeovers,
                            operator_share=operator_share, chunk_size=vla.config.chunk_size,
                            approach_execute_steps=approach_execute_steps, image_stride=args["corpus_stride"],
                            workers=workers)
    train = TrainConfig(steps=steps, lr=lr, flow_samples=args["flow_samples"], rotation_weight=args["rotation_weight"],
                        goal_weight=args["goal_weight"], seed=train_seed, progress=False)
    if (keep_grasp or keep_source) and not train.goal_weight > 0:
        raise click.BadParameter(f"{src} was trained without the goal loss (goal_weight 0): nothing to keep",
                                 param_hint="--keep-grasp / --keep-source")
    if keep_grasp and keep_source and not grasp_yaw:
        raise click.BadParameter("the source's views hold its grasp views already: keep them or N grasp views, "
                                 "or add N turned ones (--grasp-yaw)", param_hint="--keep-source")
    if grasp_yaw and not keep_grasp:
        raise click.BadParameter("--grasp-yaw turns the hand in the --keep-grasp views: give --keep-grasp N",
                                 param_hint="--grasp-yaw")
    source_views = saved_views(src) if keep_source else None
    if keep_source and source_views is None:
        raise click.BadParameter(f"{src} kept no views (no views.pkl / views.json)", param_hint="--keep-source")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(threads)
    timings = {}
    relabel_dir = out / "data" / task
    relabelled = []
    if variant == "corrective":
        t0 = time.perf_counter()
        if not relabel_dir.exists():
            rep = relabel_rollouts(src / "vla.pt", task, relabel, relabel_dir,
                                   progress=lambda r: print(f"  seed {r.env_seed}: {r.steps} frames", flush=True))
            (out / "relabel.json").write_text(json.dumps(rep, indent=1))
            print(json.dumps(rep["settings"]), flush=True)
        timings["relabel_s"] = round(time.perf_counter() - t0, 1)
        relabelled = load_training_episodes(relabel_dir)
        diag_path = out / "goal_error.json"
        if not diag_path.exists() and full and mode == "relabel":
            # the source VLA's goal head on its own frames vs on operator approach views (same run)
            op = render_views(task, "full", 200, vla.config.image_size, seed=1, rollout_steps=100, rollout_share=1.0)
            diag = {"learner_frames": goal_error(vla, learner_views(relabel_dir, op["instruction"])),
                    "operator_views": goal_error(vla, op)}
            diag_path.write_text(json.dumps(diag, indent=1))
            print("goal head (source VLA):", json.dumps(diag), flush=True)
    run_dir = out / variant
    if not (run_dir / "vla.pt").exists():
        t1 = time.perf_counter()
        subs = ("demos", "corpus") if sum(args["corpus"]) else ("demos",)  # the source's own training data
        data = [ep for sub in subs for ep in load_training_episodes(src / sub / task)] + relabelled
        keep = None
        kept = source_views[1] if keep_source else []  # what the source's own training kept
        if keep_grasp:  # the hand moved (and turned) off the plug at the grasp: what the demos never vary
            kept = kept + [source_grasp_views(src, task, keep_grasp, vla.config.image_size, grasp_yaw)]
        if kept:  # the fine-tune does not wash the reading out
            keep = view_batches(vla, kept, keep_batch, seed=train_seed)
        history = pretrain(vla, ChunkDataset(data, chunk_size=vla.config.chunk_size), train, fit_normalization=False,
                           goal_batches=keep)
        run_dir.mkdir(exist_ok=True)
        save_vla(vla, run_dir / "vla.pt", meta={"stage": "vla_relabel", "variant": variant, "src": str(src)})
        (run_dir / "train.json").write_text(json.dumps(
            {"episodes": len(data), "relabelled": len(relabelled), "keep_grasp": keep_grasp, "grasp_yaw": grasp_yaw,
             "keep_source": keep_source,
             "keep_batch": keep_batch,
             "train_seed": train_seed,
             "steps": steps, "lr": lr, "loss_final": history["loss"][-1],
             "train_s": round(time.perf_counter() - t1, 1)}, indent=1))
    for setting, n in (("critical", n_crit), ("full", n_full)):
        if n == 0:
            continue
        t2 = time.perf_counter()
        rows = evaluate_vla(str(run_dir / "vla.pt"), task, setting, n, execute_steps=execute_steps, workers=workers,
                            seed_set=seed_set, approach_execute_steps=approach_execute_steps)
        result = {"task": task, "src": str(src), "variant": variant, "mode": mode, "seeds": [critical, full],
                  "takeovers": takeovers, "operator_share": operator_share, "steps": steps, "lr": lr, "setting": setting,
                  "keep_grasp": keep_grasp, "grasp_yaw": grasp_yaw, "keep_source": keep_source, "keep_batch": keep_batch,
                  "train_seed": train_seed,
                  "seed_set": seed_set, "execute_steps": execute_steps, "approach_execute_steps": approach_execute_steps,
                  **episode_ends(rows), "cpu": torch.backends.cpu.get_cpu_capability(), **timings,
                  "eval_s": round(time.perf_counter() - t2, 1)}
        emit(result, out / "results.jsonl")


if __name__ == "__main__":
    main()
