"""Stage eval_base: the fine-tuned base VLA on fixed seeded episodes of one task.

    python stages/eval_base.py --task ethernet [--params params.yaml]

Writes reports/base/<task>/episodes.parquet (one row per episode) and
reports/base/<task>/metrics.json (success rate, throughput per 10 min, mean steps per setting, and
where episodes end: outcome and furthest phase counts, the critical-phase handover rate; with
`also_execute_steps`, the critical phase's summary at those re-planning cadences too).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import click
import pandas as pd
from tqdm import tqdm

from _common import load_params, require_files, write_json
from rlt.envs.base import SETTINGS
from rlt.envs.registry import TASKS
from rlt.eval.metrics import episode_ends, summarize
from rlt.eval.vla_eval import EvalBaseConfig, evaluate_vla


def json_summary(df: pd.DataFrame) -> pd.DataFrame:
    """`summarize(df)` with NaN (e.g. mean seconds of successes when there are none) as None:
    NaN is not valid JSON."""
    return summarize(df).astype(object).where(lambda d: d.notna(), None)


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to evaluate on.")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its eval_base section.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="Reads VLA_DIR/<task>.pt.")
@click.option("--report-dir", default="reports/base", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/<task>/episodes.parquet and metrics.json.")
def main(task: str, params_path: str, vla_dir: str, report_dir: str) -> None:
    """Evaluate the task's fine-tuned VLA (critical-phase and full-task settings)."""
    cfg = load_params(params_path, "eval_base", EvalBaseConfig)
    vla_path = Path(vla_dir) / f"{task}.pt"
    require_files(vla_path)
    t0 = time.perf_counter()
    rows = []
    for setting in SETTINGS:
        n = cfg.episodes(setting)
        if n:
            with tqdm(total=n, desc=f"eval_base {task}/{setting}", unit="ep", file=sys.stderr) as bar:
                rows += evaluate_vla(str(vla_path), task, setting, n, cfg.execute_steps, cfg.workers,
                                     progress=lambda row: bar.update(1),
                                     approach_execute_steps=cfg.approach_execute_steps)
            click.echo(f"eval_base {task}/{setting}: {sum(r['success'] for r in rows if r['setting'] == setting)}"
                       f"/{n} successes", err=True)
    by_cadence = {}
    n = cfg.episodes("critical")
    for c in cfg.also_execute_steps if n else ():
        with tqdm(total=n, desc=f"eval_base {task}/critical every {c}", unit="ep", file=sys.stderr) as bar:
            extra = evaluate_vla(str(vla_path), task, "critical", n, c, cfg.workers, progress=lambda row: bar.update(1))
        extra = pd.DataFrame(extra)
        by_cadence[str(c)] = {**json_summary(extra).to_dict("records")[0], "ends": episode_ends(extra)["critical"]}
        click.echo(f"eval_base {task}/critical re-planning every {c}: {int(extra['success'].sum())}/{n} successes", err=True)
    df = pd.DataFrame(rows)
    out = Path(report_dir) / task
    out.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out, suffix=".parquet.tmp")
    os.close(fd)
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "episodes.parquet")
    summary = json_summary(df)
    write_json(out / "metrics.json", {"task": task, "vla": str(vla_path), "execute_steps": cfg.execute_steps,
                                      "approach_execute_steps": cfg.approach_execute_steps or cfg.execute_steps,
                                      "wall_seconds": round(time.perf_counter() - t0, 1),
                                      "settings": {r["setting"]: r for r in summary.to_dict("records")},
                                      "episode_ends": episode_ends(df), "critical_by_cadence": by_cadence})
    click.echo(summary.to_string(index=False), err=True)


if __name__ == "__main__":
    main()
