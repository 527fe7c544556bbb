"""Stage evaluate: every method's evaluation episodes in one table, aggregated with 95% CIs.

    python stages/evaluate.py [--base-dir reports/base] [--runs-dir data/runs/rlt ...]

All methods are evaluated on the same fixed seeds (rlt.eval.rollout.eval_seeds): the base VLA by
eval_base, every online run (RLT, baselines, ablations) by its own final evaluation round of the
deterministic policy, which is that run's result. This stage does not roll anything out again;
it gathers, checks and aggregates (rlt.eval.aggregate.evaluate). A run whose metrics.json does
not say `done` is left out (and named); no base evaluation or no finished run at all is an error
that names what is missing. Writes reports/metrics/: episodes.parquet (one row per evaluation
episode), per_seed.csv, summary.csv, summary.json (every cell of the report's tables),
headline.json (the DVC metrics: success and throughput per task, setting and method),
curves.csv (every evaluation round: the learning curves, DVC plots) and base_vla.json (where the
base VLA's episodes end: per phase and outcome, hand-overs, other cadences).
"""

from __future__ import annotations

from pathlib import Path

import click

from _common import write_json
from rlt.eval.aggregate import MissingResultsError, evaluate, headline, summary_nested
from rlt.runs import write_csv, write_parquet

DEFAULT_RUNS = ("data/runs/rlt", "data/runs/baselines", "data/runs/ablations")


@click.command()
@click.option("--base-dir", default="reports/base", show_default=True, type=click.Path(file_okay=False),
              help="eval_base's output: <task>/episodes.parquet")
@click.option("--runs-dir", "runs_dirs", multiple=True, default=DEFAULT_RUNS, show_default=True,
              type=click.Path(file_okay=False), help="roots of <method...>/<task>/<seed>/eval.parquet (missing ones are skipped)")
@click.option("--out-dir", default="reports/metrics", show_default=True, type=click.Path(file_okay=False),
              help="Writes the evaluation episodes, per-seed table, summary and curves here.")
def main(base_dir: str, runs_dirs: tuple[str, ...], out_dir: str) -> None:
    """Collect and aggregate the evaluation episodes of the base VLA and every finished online run."""
    try:
        ev = evaluate(base_dir, list(runs_dirs))
    except MissingResultsError as e:
        raise click.ClickException(str(e)) from None
    if ev.runs.unfinished:
        click.echo(f"evaluate: left out {len(ev.runs.unfinished)} unfinished run(s): {ev.runs.describe_unfinished()}",
                   err=True)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_parquet(ev.episodes, out / "episodes.parquet")
    for name, df in (("per_seed", ev.per_seed), ("summary", ev.summary), ("curves", ev.curves)):
        write_csv(df, out / f"{name}.csv")
    write_json(out / "summary.json", summary_nested(ev.summary))
    write_json(out / "headline.json", headline(ev.summary))
    write_json(out / "base_vla.json", ev.base_vla)
    click.echo(ev.summary[["task", "setting", "method", "seeds", "episodes", "success_rate",
                           "throughput_per_10min"]].to_string(index=False), err=True)


if __name__ == "__main__":
    main()
