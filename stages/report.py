"""Stage report: the paper's figures and reports/README.md from the evaluate stage's tables.

    python stages/report.py [--metrics-dir reports/metrics] [--demos-dir data/demos] [--note TEXT]

Writes reports/figures/<name>.png (rlt/report/figures.py: one pure function per figure) and
reports/README.md (tables, figures, task stills, videos, commands, differences from the paper);
the work is rlt.report.build.build_report.
"""

from __future__ import annotations

import click

from rlt.report.build import build_report


@click.command()
@click.option("--metrics-dir", default="reports/metrics", show_default=True, type=click.Path(file_okay=False),
              help="the evaluate stage's tables (summary.json, episodes.parquet, curves.csv)")
@click.option("--demos-dir", default="data/demos", show_default=True, type=click.Path(file_okay=False),
              help="demos whose meta/episodes.jsonl give the teleop durations of the speed figure")
@click.option("--demos-report-dir", default="reports/demos", show_default=True, type=click.Path(file_okay=False),
              help="generate_demos reports (teleop medians, used when the demos are not there)")
@click.option("--report-dir", default="reports", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/figures/*.png and REPORT_DIR/README.md.")
@click.option("--note", default=None, help="a line printed at the top of the README (e.g. which task version)")
def main(metrics_dir: str, demos_dir: str, demos_report_dir: str, report_dir: str, note: str | None) -> None:
    """Render the figures and reports/README.md."""
    try:
        build_report(metrics_dir, report_dir, demos_dir=demos_dir, demos_report_dir=demos_report_dir, note=note,
                     log=lambda m: click.echo(m, err=True))
    except FileNotFoundError as e:
        raise click.ClickException(str(e)) from None


if __name__ == "__main__":
    main()
