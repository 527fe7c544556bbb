"""A single-task VLA from scratch, end to end: record its data, train it, evaluate it as eval_base.

    python benchmarks/vla_single_task.py --task ethernet --out /tmp/vla_eth [--demos 40,10]
        [--corpus 200,0] [--corpus-stride 2] [--steps 5000] [--lr 1e-3] [--flow-samples 4] [--rotation-weight 1]
        [--goal-weight 0] [--perception-steps 0] [--perception-resets 6000,0] [--perception-rollout 0] [--perception-rollout-share 0.5]
        [--perception-grasp 0] [--perception-grasp-yaw 0] [--perception-mouth 0] [--perception-keep 0] [--perception PATH] [--train-seed 0]
        [--episodes 20] [--full-episodes 0] [--approach-execute-steps 10] [--seed-set report]
        [--model patch_size=2 ...] [--noise-scales 1,0] [--threads 1] [--workers 1]

The measurement behind the base-VLA levers of issue 18 (docs/findings.md): the task's demos
(`generate_demos`, critical,full counts) and a DART-free operator corpus (`generate_corpus`) are
recorded under `--out` (reused when present), a VLA is pretrained on them from scratch
(`rlt.vla.recipes.run_pretrain`, one task), and evaluated from the critical reset on the first
`--episodes` of eval_base's fixed seeds (or, with `--seed-set tuning`, of the range that no reported
number uses: choose a recipe there), re-planning every C = 10 steps (`evaluate_vla`), and with
`--full-episodes` also from the full-task reset (how often it reaches the critical phase). Everything
else is the code on disk, so a lever in the environment (cameras, operator) is measured by running
this in a worktree that has it (with PYTHONPATH at the worktree: an editable install resolves `rlt`
to the main checkout); `--model KEY=VALUE` overrides `VLAConfig` for levers in the model. `--perception-steps N`
first pretrains the backbone and goal head on reset views (`rlt.vla.perception`; written to
`--out`/perception.pt, reused when present), `--perception PATH` starts from such a checkpoint
made elsewhere (so two recipes can share one). The views render on `--workers` processes and stay in
`--out`/views.pkl (their options in views.json, checked against these before any work), so a second
recipe can share them (symlink both files into its `--out`). `--perception-grasp N` adds N grasp views (the hand
moved sideways off the plug just before the grasp, `PerceptionConfig.grasp_views`; turned by up to
`--perception-grasp-yaw` rad, `grasp_yaw`), `--perception-mouth N`
N mouth views (the port moved off the plug just above it, `PerceptionConfig.mouth_views`), `--perception-keep K`
keeps K of the views in every step of the VLA's goal loss (`PerceptionConfig.keep_batch`; with
`--perception PATH` the views described by the other `--perception-*` options are rendered for it). A second
call with the same `--out` reuses the data and the trained VLA and evaluates again, e.g. at other
flow-noise temperatures (`--noise-scales`); every evaluation appends a line to `results.jsonl`.
"""

from __future__ import annotations

import collections
import json
import pickle
import time
from pathlib import Path

import click
import torch
import yaml

from rlt.data.collect import DartConfig, DemosConfig, generate_demos
from rlt.data.corpus import CorpusConfig, generate_corpus
from rlt.envs.registry import TASKS
from rlt.eval.vla_eval import evaluate_vla
from rlt.vla.model import VLAConfig
from rlt.vla.perception import PerceptionConfig, collect_views, run_perception
from rlt.vla.recipes import PretrainConfig, run_pretrain
from rlt.vla.train import TrainConfig


VIEWS, VIEWS_SPEC = "views.pkl", "views.json"
VIEW_FIELDS = ("resets_critical", "resets_full", "rollout_steps", "rollout_share", "grasp_views", "grasp_offset",
               "mouth_views", "mouth_offset", "mouth_yaw", "seed")


def views_spec(task: str, perception: PerceptionConfig, image_size: int) -> dict:
    """The options the views depend on (views.json). `grasp_yaw` only where the grasp views turn the
    hand: the views without a turn, and so their earlier views.json, are what they were."""
    spec = {"task": task, "image_size": image_size, **{k: getattr(perception, k) for k in VIEW_FIELDS}}
    return spec | ({"grasp_yaw": perception.grasp_yaw} if perception.grasp_yaw else {})


def temperatures(text: str) -> list[float]:
    """`--noise-scales`: comma-separated flow-noise temperatures, each >= 0."""
    try:
        scales = [float(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{text!r} is not a comma-separated list of numbers", param_hint="--noise-scales") from None
    if any(not v >= 0 for v in scales):
        raise click.BadParameter(f"temperatures must be >= 0, got {text}", param_hint="--noise-scales")
    return scales


def episode_ends(rows: list[dict]) -> dict:
    """What a result row says of evaluation episodes: successes, where they ended, hand-overs."""
    ends = collections.Counter(r["outcome"] for r in rows)
    return {"success": ends["success"], "episodes": len(rows), "ends": dict(ends.most_common()),
            "handed_over": sum(r["handed_over"] for r in rows),
            "furthest_phase": dict(collections.Counter(r["furthest_phase"] for r in rows).most_common())}


def emit(row: dict, path: Path | str | None) -> None:
    """Print a result row and append it to the JSONL file `path` (if given)."""
    print(json.dumps(row), flush=True)
    if path:
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")


def saved_views(out: Path) -> tuple[dict, list] | None:
    """(spec, views) that an earlier call kept in `out`, or None."""
    if not ((out / VIEWS).exists() and (out / VIEWS_SPEC).exists()):
        return None
    with open(out / VIEWS, "rb") as f:
        return json.loads((out / VIEWS_SPEC).read_text()), pickle.load(f)


def cached_views(out: Path, task: str, perception: PerceptionConfig, image_size: int, workers: int) -> list:
    """The perception views of these options: from `out` when an earlier call rendered them (its
    views.json was checked against the options before any work), else rendered on `workers`
    processes and kept there (written to a temporary file, then renamed)."""
    saved = saved_views(out)
    if saved is not None:
        return saved[1]
    views = collect_views((task,), perception, image_size, workers=workers)
    tmp = out / (VIEWS + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(views, f, protocol=pickle.HIGHEST_PROTOCOL)
    tmp.rename(out / VIEWS)
    (out / VIEWS_SPEC).write_text(json.dumps(views_spec(task, perception, image_size)))
    return views


def pair(value: str, name: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not CRITICAL,FULL", param_hint=name) from None
    if a < 0 or b < 0:
        raise click.BadParameter(f"{value!r}: counts must be >= 0", param_hint=name)
    return a, b


@click.command()
@click.option("--task", default="ethernet", show_default=True, type=click.Choice(sorted(TASKS)))
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Data, checkpoint and results go here.")
@click.option("--demos", default="40,10", show_default=True, help="Demo episodes: critical,full.")
@click.option("--corpus", default="200,0", show_default=True, help="Corpus episodes: critical,full (0,0: none).")
@click.option("--corpus-stride", default=2, show_default=True, help="Corpus cameras on every this-many-th frame.")
@click.option("--image-size", default=64, show_default=True, help="Camera image side for the data and the model.")
@click.option("--steps", default=5000, show_default=True)
@click.option("--lr", default=1e-3, show_default=True)
@click.option("--train-seed", default=0, show_default=True, help="TrainConfig.seed: data order, training noise, new weights.")
@click.option("--flow-samples", default=4, show_default=True)
@click.option("--rotation-weight", default=1.0, show_default=True, type=click.FloatRange(min=0.0, min_open=True),
              help="Weight of the rotation dims in the flow loss (TrainConfig.rotation_weight).")
@click.option("--goal-weight", default=0.0, show_default=True, type=click.FloatRange(min=0.0),
              help="Weight of the auxiliary goal loss (TrainConfig.goal_weight; needed by --model goal_conditioning=true).")
@click.option("--perception-steps", default=0, show_default=True, type=click.IntRange(min=0),
              help="Perception pretraining steps before the VLA's (rlt.vla.perception); 0 = none.")
@click.option("--perception-resets", default="6000,0", show_default=True, help="Perception views: critical,full resets.")
@click.option("--perception-rollout", default=0, show_default=True, type=click.IntRange(min=0),
              help="Perception views up to this many operator steps after their reset (PerceptionConfig.rollout_steps).")
@click.option("--perception-rollout-share", default=PerceptionConfig.rollout_share, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="The share of perception views taken along the approach (PerceptionConfig.rollout_share).")
@click.option("--perception-grasp", default=0, show_default=True, type=click.IntRange(min=0),
              help="Grasp views, the hand moved off the part (PerceptionConfig.grasp_views).")
@click.option("--perception-grasp-yaw", default=0.0, show_default=True, type=click.FloatRange(0.0, 0.8),
              help="Turn the hand in the grasp views by up to this (rad; PerceptionConfig.grasp_yaw).")
@click.option("--perception-mouth", default=0, show_default=True, type=click.IntRange(min=0),
              help="Mouth views, the port moved off the plug just above it (PerceptionConfig.mouth_views).")
@click.option("--perception-keep", default=0, show_default=True, type=click.IntRange(min=0),
              help="Views per VLA training step kept in the goal loss (PerceptionConfig.keep_batch).")
@click.option("--perception", "perception_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help="Start from this perception checkpoint (run_perception's) instead of training one.")
@click.option("--model", "model_specs", multiple=True, metavar="KEY=VALUE", help="VLAConfig override (repeatable).")
@click.option("--episodes", default=20, show_default=True, type=click.IntRange(min=0), help="Critical-phase evaluation episodes (eval_base's seeds).")
@click.option("--full-episodes", default=0, show_default=True, type=click.IntRange(min=0),
              help="Full-task evaluation episodes (eval_base's seeds): success, hand-overs and furthest phases.")
@click.option("--approach-execute-steps", default=None, type=click.IntRange(1, 50),
              help="Re-plan every this many steps before the critical-phase detector fires (default: C = 10).")
@click.option("--execute-steps", type=click.IntRange(1, 50), default=10, show_default=True,
              help="Re-plan every this many steps once the critical phase runs (C = 10: what RLT's reference uses).")
@click.option("--seed-set", default="report", show_default=True, type=click.Choice(["report", "tuning"]),
              help="Evaluation seeds: eval_base's (report) or the range no reported number uses (tuning).")
@click.option("--noise-scales", default="1", show_default=True,
              help="Flow-noise temperatures to evaluate at (comma-separated; VLAPolicy.noise_scale).")
@click.option("--ema-decay", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
              help="TrainConfig.ema_decay: vla.pt holds the weights' moving average, vla_raw.pt the last "
                   "step's, and both are evaluated (0 = off).")
@click.option("--threads", default=1, show_default=True, help="Torch threads for training.")
@click.option("--workers", default=1, show_default=True, help="Processes for recording and evaluation.")
def main(task, out, demos, corpus, corpus_stride, image_size, steps, lr, train_seed, flow_samples, rotation_weight, goal_weight, perception_steps, perception_resets,
         perception_rollout, perception_rollout_share, perception_grasp, perception_grasp_yaw, perception_mouth, perception_keep, perception_path, model_specs, episodes, full_episodes,
         approach_execute_steps, execute_steps, seed_set, noise_scales, ema_decay, threads, workers):
    demos, corpus = pair(demos, "--demos"), pair(corpus, "--corpus")
    perception_resets = pair(perception_resets, "--perception-resets")
    if perception_steps and perception_path:
        raise click.BadParameter("give --perception-steps (train one here) or --perception (reuse one), not both",
                                 param_hint="--perception")
    scales = temperatures(noise_scales)
    model = {"image_size": image_size}
    for spec in model_specs:
        key, _, value = spec.partition("=")
        model[key] = yaml.safe_load(value)
    use_corpus = sum(corpus) > 0
    try:  # the whole training config is checked before anything is recorded
        perception = PerceptionConfig(steps=perception_steps, resets_critical=perception_resets[0],
                                      resets_full=perception_resets[1], rollout_steps=perception_rollout,
                                      rollout_share=perception_rollout_share, grasp_views=perception_grasp,
                                      grasp_yaw=perception_grasp_yaw, mouth_views=perception_mouth)
        # the perception stage itself runs apart (its checkpoint is reused); the training keeps the views
        keep = PerceptionConfig(**{**perception.__dict__, "steps": 0, "keep_batch": perception_keep})
        cfg = PretrainConfig(tasks=(task,), use_corpus=use_corpus, model=VLAConfig.from_dict(model), threads=threads,
                             perception=keep,
                             train=TrainConfig(steps=steps, lr=lr, seed=train_seed, flow_samples=flow_samples,
                                               rotation_weight=rotation_weight, goal_weight=goal_weight, ema_decay=ema_decay,
                                               progress=False))
    except (TypeError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="--model / training options") from None
    out = Path(out)
    trained = json.loads((out / "train.json").read_text()) if (out / "train.json").exists() else None
    if trained is not None and trained["tasks"] != [task]:  # before any recording
        raise click.BadParameter(f"{out} holds a VLA trained on {trained['tasks']}, not {task}", param_hint="--out")
    if trained is None and (out / VIEWS_SPEC).exists() and json.loads((out / VIEWS_SPEC).read_text()) != views_spec(task, perception, image_size):
        raise click.BadParameter(f"{out / VIEWS_SPEC} describes other views than these options': "
                                 f"{(out / VIEWS_SPEC).read_text()}; use another --out", param_hint="--out")
    out.mkdir(parents=True, exist_ok=True)
    timings = {}  # of this invocation (0 where the data were there already)
    t0 = time.perf_counter()
    if not (out / "demos" / task).exists():
        generate_demos(task, DemosConfig(tasks=(task,), image_size=image_size, episodes_critical=demos[0],
                                         episodes_full=demos[1], stats_episodes=1, workers=workers), out / "demos" / task)
    timings["demos_s"] = round(time.perf_counter() - t0, 1)
    if use_corpus and not (out / "corpus" / task).exists():
        generate_corpus(task, CorpusConfig(tasks=(task,), image_size=image_size, episodes_critical=corpus[0],
                                           episodes_full=corpus[1], dart=DartConfig(noise_std=0.0), image_stride=corpus_stride,
                                           workers=workers), out / "corpus" / task)
    timings["corpus_s"] = round(time.perf_counter() - t0 - timings["demos_s"], 1)
    views = None  # rendered once (and kept in --out) for the perception stage and the training that keeps them
    if trained is None and (perception_keep or (perception.enabled and not (out / "perception.pt").exists())):
        t_v = time.perf_counter()
        views = cached_views(out, task, perception, image_size, workers)
        timings["views_s"] = round(time.perf_counter() - t_v, 1)
    if perception.enabled and trained is None:
        perception_path = out / "perception.pt"
        if not perception_path.exists():
            t_p = time.perf_counter()
            torch.set_num_threads(threads)
            rep = run_perception(perception, cfg.model, (task,), perception_path, views=views)
            (out / "perception.json").write_text(json.dumps(rep, indent=1))
            timings["perception_s"] = round(time.perf_counter() - t_p, 1)
    t1 = time.perf_counter()
    if trained is not None:  # evaluate again (e.g. at other temperatures)
        report = trained
    else:
        report, _ = run_pretrain(cfg, out / "demos", out / "vla.pt", corpus_root=out / "corpus",
                                 perception_path=perception_path, views=views,
                                 raw_path=out / "vla_raw.pt" if ema_decay > 0 else None)
        report["train_s"] = round(time.perf_counter() - t1, 1)
        report["args"] = {"demos": demos, "corpus": corpus, "corpus_stride": corpus_stride, "model": model, "steps": steps, "lr": lr, "train_seed": train_seed,
                          "flow_samples": flow_samples, "rotation_weight": rotation_weight, "goal_weight": goal_weight,
                          "perception": str(perception_path) if perception_path else None,
                          "perception_steps": perception_steps, "perception_resets": perception_resets,
                          "perception_rollout": perception_rollout, "perception_rollout_share": perception_rollout_share,
                          "perception_grasp": perception_grasp, "perception_grasp_yaw": perception_grasp_yaw,
                          "perception_mouth": perception_mouth,
                          "perception_keep": perception_keep, "ema_decay": ema_decay}
        (out / "train.json").write_text(json.dumps(report, indent=1))
    weights = ["vla.pt"] + (["vla_raw.pt"] if (out / "vla_raw.pt").exists() else [])
    runs = [(setting, n, scale, w) for w in weights for scale in scales
            for setting, n in (("critical", episodes), ("full", full_episodes)) if n > 0]
    for setting, n, scale, w in runs:
        t2 = time.perf_counter()
        rows = evaluate_vla(str(out / w), task, setting, n, execute_steps=execute_steps, workers=workers, noise_scale=scale,
                            seed_set=seed_set, approach_execute_steps=approach_execute_steps)
        averaged = w == "vla.pt" and report["args"].get("ema_decay")
        result = {"task": task, **report["args"], "frames": report["frames"], "loss_final": report["loss_final"],
                  "weights": "ema" if averaged else "raw", "setting": setting, "seed_set": seed_set, "noise_scale": scale,
                  "execute_steps": execute_steps, "approach_execute_steps": approach_execute_steps or execute_steps,
                  **episode_ends(rows), "cpu": torch.backends.cpu.get_cpu_capability(),
                  **timings, "train_s": report.get("train_s"), "eval_s": round(time.perf_counter() - t2, 1)}
        emit(result, out / "results.jsonl")


if __name__ == "__main__":
    main()
