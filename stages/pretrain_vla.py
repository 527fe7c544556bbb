"""Stage pretrain_vla: one generalist VLA on all tasks' demos and corpus (multi-task, language-conditioned).

    python stages/pretrain_vla.py [--params params.yaml]

Writes data/vla/base.pt, reports/vla/pretrain.json and reports/vla/pretrain_loss.csv.
"""

from __future__ import annotations

import os

# Before torch loads OpenMP: with `threads` > 1, idle threads sleep instead of spinning, so a
# process beside this one slows it ~20 % instead of 2x or more (docs/speed.md, 2026-12-18).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path  # noqa: E402

import click  # noqa: E402

from _common import load_params, require_files, write_history_csv, write_json  # noqa: E402
from rlt.vla.recipes import PretrainConfig, run_pretrain  # noqa: E402


@click.command()
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its pretrain_vla section.")
@click.option("--demos", "demo_root", default="data/demos", show_default=True, type=click.Path(file_okay=False),
              help="Reads DEMOS/<task>/ for every task in pretrain_vla.tasks.")
@click.option("--corpus", "corpus_root", default="data/corpus", show_default=True, type=click.Path(file_okay=False),
              help="Reads CORPUS/<task>/ for every task too, if pretrain_vla.use_corpus.")
@click.option("--out", "out_path", default="data/vla/base.pt", show_default=True, type=click.Path(dir_okay=False),
              help="The pretrained VLA checkpoint.")
@click.option("--report-dir", default="reports/vla", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/pretrain.json and pretrain_loss.csv.")
def main(params_path: str, demo_root: str, corpus_root: str, out_path: str, report_dir: str) -> None:
    """Pretrain the base VLA with flow matching on every task's demonstrations and corpus."""
    cfg = load_params(params_path, "pretrain_vla", PretrainConfig)
    require_files(*(Path(demo_root) / t / "meta" / "info.json" for t in cfg.tasks))
    if cfg.use_corpus:
        require_files(*(Path(corpus_root) / t / "meta" / "info.json" for t in cfg.tasks))
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    report, history = run_pretrain(cfg, demo_root, out_path, corpus_root=corpus_root)
    write_json(Path(report_dir) / "pretrain.json", report)
    write_history_csv(Path(report_dir) / "pretrain_loss.csv", history)
    click.echo(f"pretrain_vla: {report['frames']} frames, loss {report['loss_first']:.3f} -> "
               f"{report['loss_final']:.3f} in {report['wall_seconds']} s", err=True)


if __name__ == "__main__":
    main()
