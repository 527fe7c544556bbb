"""Stage generate_demos: teleop statistics + successful demonstrations for one task.

    python stages/generate_demos.py --task ethernet [--params params.yaml]

Writes data/demos/<task>/ (LeRobot-like dataset, see rlt/data/demos.py) and
reports/demos/<task>.json (teleop success rate, speed and hesitation per setting).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click
from tqdm import tqdm

from rlt.config import ConfigError, load_section
from rlt.data.collect import DemosConfig, generate_demos
from rlt.data.demos import write_json
from rlt.envs.base import SETTINGS
from rlt.envs.registry import TASKS, env_class


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to collect demos for.")
@click.option("--params", "params_path", default="params.yaml", show_default=True,
              type=click.Path(dir_okay=False), help="Params file; reads its generate_demos section.")
@click.option("--out-dir", default="data/demos", show_default=True, type=click.Path(file_okay=False),
              help="Datasets go to OUT_DIR/<task>/.")
@click.option("--report-dir", default="reports/demos", show_default=True, type=click.Path(file_okay=False),
              help="The stats JSON goes to REPORT_DIR/<task>.json.")
@click.option("--progress/--no-progress", default=True, help="Show a tqdm progress bar.")
def main(task: str, params_path: str, out_dir: str, report_dir: str, progress: bool) -> None:
    """Run the scripted teleoperator: teleop statistics (unrendered) and saved demos (rendered)."""
    try:
        cfg = load_section(params_path, "generate_demos", DemosConfig)
    except ConfigError as e:
        raise click.ClickException(str(e)) from None
    try:
        env_class(task)  # fail now, not after minutes of work, if the task module is missing
    except ImportError as e:
        raise click.ClickException(f"task {task!r}: its module cannot be imported: {e}") from None

    total = len(SETTINGS) * cfg.stats_episodes + sum(cfg.demo_episodes(s) for s in SETTINGS)
    bar = tqdm(total=total, desc=f"generate_demos {task}", unit="ep", disable=not progress, file=sys.stderr,
               mininterval=1.0 if sys.stderr.isatty() else 10.0)  # keep DVC logs short
    counts = {"stats_ok": 0, "demos_ok": 0, "discarded": 0}

    def on_episode(kind, result):
        if kind == "demos" and not result.success:
            counts["discarded"] += 1
            bar.total += 1  # a discarded take is replaced by another attempt
        else:
            counts[f"{kind}_ok"] += result.success
        bar.set_postfix(counts, refresh=False)
        bar.update(1)

    try:
        report = generate_demos(task, cfg, Path(out_dir) / task, progress=on_episode)
    finally:
        bar.close()
    write_json(Path(report_dir) / f"{task}.json", report)
    s = report["settings"]
    click.echo(f"{task}: teleop success critical {s['critical']['success_rate']}, full {s['full']['success_rate']}; "
               f"{report['demo_episodes']} demos ({report['demo_frames']} frames) in {report['wall_seconds']} s",
               err=True)


if __name__ == "__main__":
    main()
