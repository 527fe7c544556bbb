"""Stage generate_corpus: the pretraining corpus for one task (DART-perturbed teleop episodes).

    python stages/generate_corpus.py --task ethernet [--params params.yaml]

Writes data/corpus/<task>/ (the demo layout, rlt/data/demos.py, with cameras every
`image_stride`-th frame) and reports/corpus/<task>.json (episodes, the operator's outcomes under
the perturbation, frames). See rlt/data/corpus.py for what the corpus stands in for.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click
from _common import load_params, write_json
from tqdm import tqdm

from rlt.data.corpus import CorpusConfig, generate_corpus
from rlt.envs.base import SETTINGS
from rlt.envs.registry import TASKS, env_class


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to record the corpus for.")
@click.option("--params", "params_path", default="params.yaml", show_default=True,
              type=click.Path(dir_okay=False), help="Params file; reads its generate_corpus section.")
@click.option("--out-dir", default="data/corpus", show_default=True, type=click.Path(file_okay=False),
              help="The dataset goes to OUT_DIR/<task>/.")
@click.option("--report-dir", default="reports/corpus", show_default=True, type=click.Path(file_okay=False),
              help="The report goes to REPORT_DIR/<task>.json.")
@click.option("--progress/--no-progress", default=True, help="Show a tqdm progress bar.")
def main(task: str, params_path: str, out_dir: str, report_dir: str, progress: bool) -> None:
    """Record DART-perturbed teleop episodes of TASK for VLA pretraining."""
    cfg = load_params(params_path, "generate_corpus", CorpusConfig)
    try:
        env_class(task)  # fail now, not after minutes of work, if the task module is missing
    except ImportError as e:
        raise click.ClickException(f"task {task!r}: its module cannot be imported: {e}") from None
    bar = tqdm(total=sum(cfg.episodes(s) for s in SETTINGS), desc=f"generate_corpus {task}", unit="ep",
               disable=not progress, file=sys.stderr, mininterval=1.0 if sys.stderr.isatty() else 10.0)
    try:
        report = generate_corpus(task, cfg, Path(out_dir) / task, progress=lambda r: bar.update(1))
    finally:
        bar.close()
    write_json(Path(report_dir) / f"{task}.json", report)
    click.echo(f"{task}: corpus of {report['episodes']} episodes ({report['frames']} frames, "
               f"{report['image_frames']} with images) in {report['wall_seconds']} s", err=True)


if __name__ == "__main__":
    main()
