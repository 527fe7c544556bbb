"""Stage pretrain_vla: one base VLA of pretrain_vla.bases, the generalist on every task's demos and
corpus (multi-task, language-conditioned) or one task's own.

    python stages/pretrain_vla.py --base generalist [--params params.yaml]

Writes data/vla/base/<base>.pt, reports/vla/pretrain/<base>.json and <base>_loss.csv.
"""

from __future__ import annotations

import os

# Before torch loads OpenMP: with `threads` > 1, idle threads sleep instead of spinning, so a
# process beside this one slows it ~20 % instead of 2x or more (docs/speed.md, 2026-12-18).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path  # noqa: E402

import click  # noqa: E402

from _common import load_params, require_files, write_history_csv, write_json  # noqa: E402
from rlt.vla.recipes import GENERALIST, PretrainConfig, run_pretrain  # noqa: E402


@click.command()
@click.option("--base", default=GENERALIST, show_default=True,
              help=f"Which of pretrain_vla.bases: {GENERALIST!r} or a task name (that task's own base).")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its pretrain_vla section.")
@click.option("--demos", "demo_root", default="data/demos", show_default=True, type=click.Path(file_okay=False),
              help="Reads DEMOS/<task>/ for every task of the base.")
@click.option("--corpus", "corpus_root", default="data/corpus", show_default=True, type=click.Path(file_okay=False),
              help="Reads CORPUS/<task>/ for every task of the base too, if pretrain_vla.use_corpus.")
@click.option("--out-dir", default="data/vla/base", show_default=True, type=click.Path(file_okay=False),
              help="Writes the checkpoint OUT_DIR/<base>.pt.")
@click.option("--report-dir", default="reports/vla/pretrain", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/<base>.json and <base>_loss.csv.")
def main(base: str, params_path: str, demo_root: str, corpus_root: str, out_dir: str, report_dir: str) -> None:
    """Pretrain a base VLA with flow matching on its tasks' demonstrations and corpus."""
    cfg = load_params(params_path, "pretrain_vla", PretrainConfig)
    if base not in cfg.bases:
        raise click.BadParameter(f"{base!r} is not in pretrain_vla.bases {list(cfg.bases)}", param_hint="--base")
    tasks = cfg.base_tasks(base)
    require_files(*(Path(demo_root) / t / "meta" / "info.json" for t in tasks))
    if cfg.use_corpus:
        require_files(*(Path(corpus_root) / t / "meta" / "info.json" for t in tasks))
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    report, history = run_pretrain(cfg, demo_root, Path(out_dir) / f"{base}.pt", corpus_root=corpus_root, base=base)
    write_json(Path(report_dir) / f"{base}.json", report)
    write_history_csv(Path(report_dir) / f"{base}_loss.csv", history)
    click.echo(f"pretrain_vla {base}: {report['frames']} frames, loss {report['loss_first']:.3f} -> "
               f"{report['loss_final']:.3f} in {report['wall_seconds']} s", err=True)


if __name__ == "__main__":
    main()
