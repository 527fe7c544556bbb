"""Stage demos_report: gather every task's teleop report into reports/demos/metrics.json.

    python stages/demos_report.py [--params params.yaml]
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from rlt.config import ConfigError, load_section
from rlt.data.collect import DemosConfig, aggregate_reports
from rlt.data.demos import write_json


@click.command()
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; its generate_demos.tasks lists the tasks to gather.")
@click.option("--report-dir", default="reports/demos", show_default=True, type=click.Path(file_okay=False),
              help="Reads REPORT_DIR/<task>.json, writes REPORT_DIR/metrics.json.")
def main(params_path: str, report_dir: str) -> None:
    """Merge reports/demos/<task>.json of all tasks into reports/demos/metrics.json."""
    try:
        cfg = load_section(params_path, "generate_demos", DemosConfig)
    except ConfigError as e:
        raise click.ClickException(str(e)) from None
    reports = {}
    for task in cfg.tasks:
        path = Path(report_dir) / f"{task}.json"
        if not path.exists():
            raise click.ClickException(f"{path}: missing; run `dvc repro generate_demos@{task}` first")
        reports[task] = json.loads(path.read_text())
    write_json(Path(report_dir) / "metrics.json", aggregate_reports(reports))


if __name__ == "__main__":
    main()
