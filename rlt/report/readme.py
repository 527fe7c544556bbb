"""reports/README.md: tables, figures, commands and the differences from the paper, generated
from the evaluate stage's tables so the numbers in it are always the measured ones."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from rlt.report import tables

FIGURE_CAPTIONS = {
    "results_throughput": "Critical-phase throughput (successes per 10 min of robot time) per task: the base VLA on "
                          "the same evaluation seeds as RLT, and RLT; the ratio over each pair is RLT / that base "
                          "(the README's ratios use the same rows). Every bar is labelled; a zero is a flat mark on the "
                          "axis (paper Fig. results_throughput).",
    "results_success": "Success rate per task in the critical phase and the full task, the base VLA on RLT's "
                       "evaluation seeds and RLT; hatched: tasks with no RLT run in that setting (the base VLA on "
                       "all its episodes). Zeros are drawn and labelled (paper Fig. results_success).",
    "baseline_comparison": "Every method on Ethernet's critical phase; under each name its throughput ratio to the "
                           "base VLA on the same seeds (the grey bar). The throughput axis ends at 1.35x the tallest "
                           "bar: an interval reaching above it is clipped there, with its upper end written beside "
                           "the arrow (paper Fig. baseline_comparison).",
    "ablation_throughput": "Ethernet throughput at each evaluation round vs minutes of critical-phase data (warmup "
                           "included), RLT and its ablations; bands: 95% over seeds; dashed: the base VLA on the same "
                           "seeds (paper Fig. ablation_throughput).",
    "success_during_training": "Ethernet success rate at each evaluation round vs minutes of critical-phase data, "
                               "RLT and its ablations; dashed: the base VLA on the same seeds (the paper's "
                               "\"Success rate evaluation during training for the Ethernet task\").",
    "learning_curves_success": "Per-task learning curves: success rate at each evaluation round, one panel per task "
                               "and setting, each method a series (mean over seeds, 95% band where there are "
                               "several); dashed: the base VLA on the same seeds.",
    "learning_curves_throughput": "As above, throughput per 10 min (each panel has its own axis).",
    "speed": "Speed on Ethernet (paper Fig. speed): critical-phase durations of successful episodes, overlaid "
             "histograms with dashed medians: the teleoperator's demos (green), the base VLA (grey) and RLT "
             "(yellow), all final evaluation episodes.",
    "speed_by_task": "The speed histograms of every task.",
    "autonomy": "The learned handoff and reward on held-out episodes (issue 21, stage train_autonomy): the "
                "handoff's firing step minus the privileged critical-phase detector's, per full-task episode, "
                "and the success classifier's precision and recall against its check's floors (dashed); a model "
                "whose check says \"refused\" is never used by an RL run.",
}
TELEOP_FALLBACK = ("The teleoperator's per-episode durations come from data/demos (not in this checkout when the "
                   "report was drawn); the green dotted line is the teleop median of reports/demos/<task>.json.")

# What this reproduction does differently from the paper, and why. Kept here, next to the code
# that writes the report, so that a change of method is a change of this list in the same diff.
DIFFERENCES = """\
- **Simulation, not robots.** Four MuJoCo tasks (rlt/envs/tasks) stand in for the paper's
  Ethernet, charger, screw and zip-tie tasks; a scripted, noisy teleoperator (rlt/envs/teleop.py)
  stands in for the human demonstrator and the human who intervenes.
- **A small VLA trained here, not pi0.6.** A 1.6M-parameter transformer VLA (rlt/vla) with
  pi0.6's interface (3 cameras + language + proprio in, H=50 x 14 flow-matching action chunks
  out, final-layer embeddings exposed), pretrained on the four tasks' teleop demos and a corpus of
  operator episodes (generate_corpus, pi0.6's broad robot data in miniature) on 2 CPU cores. It is
  a far weaker base policy than pi0.6, whose base succeeds often on every task: the base-VLA table
  above says how often this one reaches and finishes the critical phase.
- **Scale.** 20 critical-phase training episodes per run (+5 full-task episodes for screw and
  zip tie), 10 final evaluation episodes per seed (paper: 50 evaluation episodes), one seed per
  run in the default pipeline (profiles/three_seeds.yaml runs three; the "seeds" column says how
  many each row has).
  Minutes of data are minutes of simulated robot time in the critical phase, warmup included.
- **No ImageNet.** The ResNet-10 of HIL-SERL and of the "w/o RL token" / "w/o chunk" ablations
  is pretrained in this project on a task-agnostic self-supervised objective over scene renders
  (the pretrain_resnet stage), not on ImageNet.
- **Synchronous learner in the results.** Rollouts and learner updates alternate in one process
  (deterministic); the paper runs them asynchronously, which `train_online.learner: async` does
  with a second process (same UTD budget; not used for these results).
- **bf16 autocast** in RLT's actor-critic (train_online.rlt.bf16_autocast), for speed; over 5
  ethernet seeds (before the TD-target bound below) it averaged 0.52 success against fp32's
  0.42. The baselines run in fp32.
- **Bounded TD targets** (not in the paper): every critic here (RLT, its ablations, DSRL and the
  SAC baselines) clamps its TD target to [0, 1], the range of the sparse return
  (RLTConfig.target_min/target_max). Unbounded, the RLT critic ran away in 5 of 12 runs (mean Q
  of 4.7-560 on replay data; benchmarks/critic_health.py) and the actor left the reference.
- **Interventions** come from a rule (no progress for 6 chunks, or clear regress -> the operator
  drives 3 chunks, 120 steps per episode at most; rlt/rl/interventions.py), not a human's judgement.
"""


def figure_lines(fig_dir: Path, rel_to: Path, teleop_per_episode: bool = True) -> list[str]:
    lines = []
    for name, caption in FIGURE_CAPTIONS.items():
        p = fig_dir / f"{name}.png"
        if p.exists():
            if name.startswith("speed") and not teleop_per_episode:
                caption = f"{caption} {TELEOP_FALLBACK}"
            lines += [f"### {name}", "", f"![{name}]({p.relative_to(rel_to).as_posix()})", "", caption, ""]
    return lines


def task_lines(tasks_dir: Path, rel_to: Path) -> list[str]:
    p = tasks_dir / "tasks.png"
    if not p.exists():
        return ["_no task stills (run the task_stills stage)_", ""]
    return [f"![tasks]({p.relative_to(rel_to).as_posix()})", "",
            "Each task's critical-phase reset (the state RL starts from), from its three cameras (paper Fig. tasks; "
            "rendered by the task_stills stage).", ""]


def video_lines(video_dir: Path, rel_to: Path) -> list[str]:
    gifs = sorted(video_dir.glob("*.gif")) if video_dir.is_dir() else []
    if not gifs:
        return ["_no rollout videos (run the videos stage)_", ""]
    by_task: dict[str, dict[str, Path]] = {}
    for g in gifs:
        task, _, policy = g.stem.rpartition("_")
        by_task.setdefault(task or g.stem, {})[policy] = g
    lines = ["| task | base VLA | RLT |", "|---|---|---|"]
    for task, d in sorted(by_task.items()):
        cells = [f"![{task} {k}]({d[k].relative_to(rel_to).as_posix()})" if k in d else "-" for k in ("base", "rlt")]
        lines.append(f"| {task} | {cells[0]} | {cells[1]} |")
    from PIL import Image

    with Image.open(gifs[0]) as im:
        w, h = im.size
    cams = ("the base, left-wrist and right-wrist cameras side by side" if w >= 2.5 * h else
            "the base camera (GIFs from before the three-camera videos stage)")
    return [*lines, "", f"Each GIF is one critical-phase evaluation episode on the first evaluation seed: {cams}, "
            "every second control step (25 fps).", ""]


def base_vla_lines(base_vla: dict | None) -> list[str]:
    """The base-VLA section: eval_base's episodes per task and setting (rlt.report.tables.base_vla_table)."""
    if base_vla is None:
        return ["_reports/metrics/base_vla.json is missing (written by the evaluate stage since 2026-12-21: "
                "run `dvc repro evaluate`)_", ""]
    return ["All of eval_base's episodes (fixed seeds). RLT takes over when the critical-phase detector hands over, "
            "so a base that rarely reaches the critical phase in the full task leaves RLT nothing to refine there. "
            "*Re-plans every*: the executed chunk prefix before the hand-over (the approach) and after it; the "
            "critical phase's first row per task (eval_base's execute_steps) holds the episodes RLT is compared "
            "with, the other cadences are the base at its best (also_execute_steps).", "", tables.base_vla_table(base_vla), ""]


def render_readme(summary: pd.DataFrame, report_dir: Path, fig_dir: Path, video_dir: Path,
                  run_notes: list[str], tasks_dir: Path | None = None, note: str | None = None,
                  teleop_per_episode: bool = True, base_vla: dict | None = None) -> str:
    lines = [
        "# Results (generated by the report stage; do not edit by hand)", "",
        *([f"> **Note.** {note}", ""] if note else []),
        "Every number below is read from `reports/metrics/summary.json` (the `evaluate` stage), which",
        "gathers the base VLA's evaluation (`eval_base`) and the final evaluation round of every finished",
        "online run on the same fixed seeds. Intervals are 95%: Student-t over seeds where a method has",
        ">= 2 seeds, otherwise a bootstrap over episodes (column *CI over*). *Base VLA* rows appear twice:",
        "on all its evaluation episodes, and restricted to the seeds the online runs were evaluated on (the",
        "paired comparison, which every ratio here and in the figures uses).", "",
        "## The tasks", "",
        *task_lines(tasks_dir if tasks_dir is not None else report_dir / "tasks", report_dir),
        "## The base VLA: where its episodes end", "",
        *base_vla_lines(base_vla),
        "## RLT vs the base VLA", "",
        tables.comparisons(summary), "",
        tables.main_table(summary), "",
        "## Baselines on Ethernet", "",
        tables.baselines_table(summary), "",
        "## Ablations on Ethernet", "",
        tables.ablations_table(summary), "",
        "## Figures", "",
        *figure_lines(fig_dir, report_dir, teleop_per_episode),
        "## Rollouts: base VLA vs RLT", "",
        *video_lines(video_dir, report_dir),
        "## Runs", "",
        *(run_notes or ["_none_"]), "",
        "## How these were made", "",
        "```",
        "dvc repro            # the whole pipeline on params.yaml (README: wall time)",
        "dvc repro report     # just this report from existing results",
        "dvc metrics show     # reports/metrics/headline.json: success and throughput per task and method",
        "dvc plots show       # learning curves per task (reports/metrics/curves.csv), fine-tune losses",
        "```", "",
        "## What differs from the paper", "",
        DIFFERENCES,
    ]
    return "\n".join(lines) + "\n"
