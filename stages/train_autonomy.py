"""Stage train_autonomy: the learned handoff and the learned reward of one task (issue 21).

    python stages/train_autonomy.py --task ethernet [--params params.yaml]

Records operator and near-miss episodes on seeds no demo used, trains both heads on the frozen
fine-tuned VLA's features (data/vla/<task>.pt) and checks them on held-out episodes
(rlt.autonomy.pipeline). Writes data/autonomy/<task>/handoff.pt and reward.pt (each with its
check's verdict and thresholds) and reports/autonomy/<task>.json (handoff timing error, reward
precision / recall / false-positive rate, false-success episodes, both verdicts). A failed check
does not fail the stage: it is a result, and a run with train_online.handoff / reward: learned
refuses that model.
"""

from __future__ import annotations

import time
from pathlib import Path

import click
import torch

from _common import load_params, require_files, write_json
from rlt.autonomy.pipeline import AutonomyConfig, save_models, summary_lines, train_autonomy
from rlt.envs.registry import TASKS
from rlt.vla.checkpoint import load_vla


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task whose handoff and reward to train.")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its autonomy section.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="Reads VLA_DIR/<task>.pt (the fine-tuned VLA whose features both heads read).")
@click.option("--out-dir", default="data/autonomy", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<task>/handoff.pt and reward.pt.")
@click.option("--report-dir", default="reports/autonomy", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/<task>.json.")
def main(task: str, params_path: str, vla_dir: str, out_dir: str, report_dir: str) -> None:
    """Train and check the learned handoff and reward of one task."""
    cfg = load_params(params_path, "autonomy", AutonomyConfig)
    vla_path = Path(vla_dir) / f"{task}.pt"
    require_files(vla_path)
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    vla = load_vla(vla_path, device="cpu").eval()
    handoff, reward, result = train_autonomy(task, vla, cfg, log=lambda m: click.echo(m, err=True))
    save_models(Path(out_dir) / task, handoff, reward, result, cfg.classifier)
    result["vla"], result["threads"] = str(vla_path), cfg.threads
    result["seconds"]["total"] = round(time.perf_counter() - t0, 2)
    write_json(Path(report_dir) / f"{task}.json", result)
    for line in summary_lines(result):
        click.echo(line, err=True)


if __name__ == "__main__":
    main()
