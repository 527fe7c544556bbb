"""Stage finetune_vla: per-task SFT of the base VLA + RL-token training (Alg. 1 lines 1-3).

    python stages/finetune_vla.py --task ethernet [--params params.yaml]

Starts from the task's base VLA: data/vla/base/<task>.pt when pretrain_vla.bases has the task,
else data/vla/base/generalist.pt (`PretrainConfig.base_for`). Writes data/vla/<task>.pt (task
VLA), data/vla/<task>_rl_token.pt (RL token, bound to that VLA by content hash),
reports/vla/<task>/metrics.json (losses + RL-token diagnostics: held-out reconstruction with the
true vs a zeroed vs a shuffled token) and reports/vla/<task>/loss.csv.
"""

from __future__ import annotations

from pathlib import Path

import click

from _common import load_params, require_files, write_history_csv, write_json
from rlt.envs.registry import TASKS
from rlt.rl_token.finetune import FinetuneConfig, run_finetune
from rlt.vla.recipes import PretrainConfig


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)))
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False))
@click.option("--base", "base_path", default=None, type=click.Path(dir_okay=False),
              help="The base VLA checkpoint [default: BASE_DIR/<pretrain_vla.base_for(TASK)>.pt].")
@click.option("--base-dir", default="data/vla/base", show_default=True, type=click.Path(file_okay=False),
              help="pretrain_vla's checkpoints.")
@click.option("--demos", "demo_root", default="data/demos", show_default=True, type=click.Path(file_okay=False))
@click.option("--out-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False))
@click.option("--report-dir", default="reports/vla", show_default=True, type=click.Path(file_okay=False))
def main(task: str, params_path: str, base_path: str | None, base_dir: str, demo_root: str, out_dir: str,
         report_dir: str) -> None:
    """Fine-tune the VLA on TASK's demos while training its RL token (L_ro + alpha * L_vla)."""
    cfg = load_params(params_path, "finetune_vla", FinetuneConfig)
    if base_path is None:
        try:
            base_path = Path(base_dir) / f"{load_params(params_path, 'pretrain_vla', PretrainConfig).base_for(task)}.pt"
        except ValueError as e:
            raise click.ClickException(str(e)) from None
    require_files(base_path, Path(demo_root) / task / "meta" / "info.json")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report, history = run_finetune(cfg, task, base_path, demo_root, out / f"{task}.pt", out / f"{task}_rl_token.pt")
    write_json(Path(report_dir) / task / "metrics.json", report)
    write_history_csv(Path(report_dir) / task / "loss.csv", history)
    d = report["diagnostics"]
    click.echo(f"finetune_vla {task}: L_ro {report['loss_ro_final']:.4f}, L_vla {report['loss_vla_final']:.4f}; "
               f"held-out diagnostics {d} in {report['wall_seconds']} s", err=True)


if __name__ == "__main__":
    main()
