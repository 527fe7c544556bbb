"""The experiment grid on one machine or a Ray cluster: every run of params.yaml's matrices.

    rlt grid                                     # every run, one after another, in this process
    rlt grid --jobs 2                            # two local worker processes
    rlt grid --only rlt/*/ethernet --only baseline/dsrl
    rlt grid --backend ray --address auto        # one Ray task per run on a running cluster

The grid is what dvc.yaml's three run matrices enumerate: train_online tasks x seeds (kind
`rlt`), ablations run x seeds on ablations.task (`ablation`) and baselines run x tasks x seeds
(`baseline`). A run's id is kind/method/task/seed (`rlt/rlt/ethernet/0`,
`ablation/rlt_no_bc/ethernet/0`, `baseline/dsrl/ethernet/0`). Each run calls the function its
DVC stage calls (rlt/runs.py), with the same outputs in the same folder under `--root`, so
`evaluate` and `report` read them unchanged.

Failures: a worker that dies (killed, OOM, a lost node) is retried up to `--max-retries` times,
and an RLT or ablation run resumes from its last checkpoint (train_online's params-hash keyed
resume); a baseline has no checkpoint and starts over. A run that raises is not retried (it
would fail again): it is reported with its error and the others go on. Re-invoking the grid
finishes what is missing: an RLT or ablation run whose checkpoint is finished and has this
run's params hash returns at once (train_online's fast path, so a changed param or input reruns
it); a baseline is skipped when its outputs exist and the grid recorded it finished with the
same inputs (its params section and a content hash of the files it reads). Each run logs to
<root>/logs/grid/<run>.log (every attempt appended) and <run>.json (pid, attempt, checkpoints:
what a watcher reads); the closing summary table is also written to logs/grid/summary.csv.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Callable

import click
from tqdm import tqdm

KINDS = ("rlt", "ablation", "baseline")
LOG_DIR = "logs/grid"
FINISHED_MARK = " (finished)"  # what train_online logs when it finds a finished checkpoint


@dataclass(frozen=True)
class GridRun:
    """One run of the grid: `method` is "rlt", the ablation variant or the baseline method."""

    kind: str
    method: str
    task: str
    seed: int

    @property
    def id(self) -> str:
        return f"{self.kind}/{self.method}/{self.task}/{self.seed}"

    @property
    def slug(self) -> str:
        return self.id.replace("/", "__")

    def out_dir(self, root: str | Path = ".") -> Path:
        """The folder its DVC stage writes."""
        runs = Path(root) / "data/runs"
        if self.kind == "rlt":
            return runs / "rlt" / self.task / str(self.seed)
        sub = {"ablation": "ablations", "baseline": "baselines"}[self.kind]
        return runs / sub / self.method / self.task / str(self.seed)


# --- the grid ------------------------------------------------------------------------------------


def enumerate_grid(params: dict) -> list[GridRun]:
    """Every run of params.yaml's three matrices, in dvc.yaml's order; a missing section has no
    runs. Sections are parsed with their stages' typed configs: a bad key stops here, named."""
    from rlt.ablations import AblationsConfig
    from rlt.baselines.runner import BaselinesConfig
    from rlt.check import task_problems
    from rlt.config import from_dict
    from rlt.rl.online import TrainOnlineConfig

    # A misspelt task would otherwise only fail inside its run, after the others were launched.
    bad_tasks = task_problems(params, "params", ("train_online.tasks", "ablations.task", "baselines.tasks"))
    if bad_tasks:
        raise ValueError("\n".join(bad_tasks))
    runs: list[GridRun] = []
    if "train_online" in params:
        c = from_dict(TrainOnlineConfig, params["train_online"] or {}, where="params: train_online")
        runs += [GridRun("rlt", "rlt", t, s) for t in c.tasks for s in c.seeds]
    if "ablations" in params:
        a = from_dict(AblationsConfig, params["ablations"] or {}, where="params: ablations")
        runs += [GridRun("ablation", v, a.task, s) for v in a.run for s in a.seeds]
    if "baselines" in params:
        b = from_dict(BaselinesConfig, params["baselines"] or {}, where="params: baselines")
        runs += [GridRun("baseline", m, t, s) for m in b.run for t in b.tasks for s in b.seeds]
    return runs


def _matches(run: GridRun, pattern: str) -> bool:
    parts = pattern.strip("/").split("/")
    if len(parts) > 4:
        raise ValueError(f"--only {pattern!r}: at most 4 parts, kind/method/task/seed")
    parts += ["*"] * (4 - len(parts))
    return all(fnmatchcase(v, p) for v, p in zip(run.id.split("/"), parts))


def select(runs: list[GridRun], only: list[str] | tuple[str, ...] = ()) -> list[GridRun]:
    """The runs matching any of the `only` patterns (kind/method/task/seed, shell wildcards,
    trailing parts may be left out: `baseline`, `rlt/*/ethernet`, `*/*/*/0`); all if none.
    A pattern that matches no run is an error (a typo must not silently run nothing)."""
    if not only:
        return list(runs)
    for p in only:
        if not any(_matches(r, p) for r in runs):
            raise ValueError(f"--only {p!r} matches no run of the grid (ids are kind/method/task/seed, "
                             f"e.g. {runs[0].id if runs else 'rlt/rlt/ethernet/0'})")
    return [r for r in runs if any(_matches(r, p) for p in only)]


# --- what a baseline's re-invocation skip is keyed by ------------------------------------------


def _digest_path(h, path: Path) -> None:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        h.update(f"{f.relative_to(path) if path.is_dir() else f.name}\0".encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)


def baseline_key(run: GridRun, params: dict, root: str | Path) -> str | None:
    """A hash of what a baseline run's outputs depend on: its method's params section (what
    dvc.yaml declares) and the content of the files it reads; None while an input is missing."""
    from rlt.baselines.runner import BaselinesConfig
    from rlt.config import from_dict, to_dict
    from rlt.runs import baseline_inputs

    cfg = from_dict(BaselinesConfig, params.get("baselines") or {}, where="params: baselines")
    inputs = baseline_inputs(run.method, run.task, root)
    if not all(p.exists() for p in inputs):
        return None
    h = hashlib.sha256(json.dumps({"run": run.id, "params": to_dict(cfg.config(run.method))},
                                  sort_keys=True, default=str).encode())
    for p in inputs:
        _digest_path(h, p)
    return h.hexdigest()


def _ledger(root: Path, run: GridRun) -> Path:
    return root / LOG_DIR / "finished" / f"{run.slug}.json"


def baseline_is_finished(run: GridRun, root: Path, key: str | None) -> bool:
    out = run.out_dir(root)
    if key is None or not all((out / f).exists() for f in ("episodes.parquet", "eval.parquet", "metrics.json",
                                                           "policy.pt")):
        return False
    try:
        return json.loads(_ledger(root, run).read_text()).get("key") == key
    except (OSError, ValueError):
        return False


# --- one run, in a worker ------------------------------------------------------------------------


def _write_json(path: Path, obj: dict) -> None:
    from rlt.data.demos import write_json

    write_json(path, obj)


def execute_run(run: GridRun, params_path: str, root: str, invocation: str) -> dict:
    """Run one grid run in this process (a local worker or a Ray task) with the function its
    DVC stage calls; returns its summary row. An exception is caught and reported, never
    raised: a deterministic failure must not be retried nor stop the grid."""
    import torch

    from rlt.runs import RunError, run_ablation, run_baseline, run_rlt

    torch.set_num_threads(1)  # one run per core
    log_dir = Path(root) / LOG_DIR
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path, progress_path = log_dir / f"{run.slug}.log", log_dir / f"{run.slug}.json"
    try:
        prev = json.loads(progress_path.read_text())
    except (OSError, ValueError):
        prev = {}
    same = prev.get("invocation") == invocation  # an earlier attempt of this grid invocation died
    progress = {"run": run.id, "invocation": invocation, "attempt": prev.get("attempt", 0) + 1 if same else 1,
                "pid": os.getpid(), "host": socket.gethostname(), "status": "running",
                "started": prev["started"] if same else time.time(), "checkpoints": 0}
    _write_json(progress_path, progress)
    status, error, metrics = "done", "", {}
    with open(log_path, "a") as f:
        found_finished = []

        def log(msg: str) -> None:
            if "resuming" in msg and FINISHED_MARK in msg:
                found_finished.append(msg)
            f.write(msg.rstrip("\n") + "\n")
            f.flush()

        def on_checkpoint(result: dict) -> None:
            progress["checkpoints"] += 1
            progress["episodes"] = result["summary"].get("episodes")
            _write_json(progress_path, progress)

        log(f"=== grid {invocation}: {run.id} attempt {progress['attempt']} pid {progress['pid']} "
            f"on {progress['host']} at {time.strftime('%Y-%m-%d %H:%M:%S')}")
        try:
            if run.kind == "rlt":
                metrics = run_rlt(run.task, run.seed, params_path, root, log=log, on_checkpoint=on_checkpoint)
            elif run.kind == "ablation":
                metrics = run_ablation(run.method, run.seed, params_path, root, log=log, on_checkpoint=on_checkpoint)
            elif run.kind == "baseline":
                metrics = run_baseline(run.method, run.task, run.seed, params_path, root, log=log)
            else:
                raise RunError(f"unknown run kind {run.kind!r}; known: {KINDS}")
            if found_finished:  # train_online found its finished checkpoint: nothing was retrained
                status = "up to date"
        except RunError as e:
            status, error = "failed", str(e)
        except Exception as e:  # noqa: BLE001  (reported in the summary, traceback in the log)
            status, error = "failed", f"{type(e).__name__}: {e}"
            log(traceback.format_exc())
        log(f"=== {status}{': ' + error if error else ''}")
    progress.update(status=status, error=error, finished=time.time())
    _write_json(progress_path, progress)
    return {"run": run.id, "status": status, "attempts": progress["attempt"],
            "wall_seconds": round(progress["finished"] - progress["started"], 1), "error": error,
            "final_eval": metrics.get("final_eval")}


# --- backends ------------------------------------------------------------------------------------


def _failed(run: GridRun, error: str, attempts: int = 1) -> dict:
    return {"run": run.id, "status": "failed", "attempts": attempts, "wall_seconds": float("nan"), "error": error,
            "final_eval": None}


def _run_local(runs, params_path, root, invocation, jobs, max_retries, report) -> dict[GridRun, dict]:
    if jobs <= 1:
        out = {}
        for r in runs:
            out[r] = execute_run(r, params_path, root, invocation)
            report(out[r])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    out, deaths, pending = {}, {r: 0 for r in runs}, list(runs)
    while pending:
        # A dead worker breaks the whole pool (its other workers are stopped too): the runs in
        # flight then count a death and go again, resuming from their checkpoints.
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(execute_run, r, params_path, root, invocation): r for r in pending}
            pending = []
            for fut in as_completed(futures):
                r = futures[fut]
                try:
                    out[r] = fut.result()
                except BrokenProcessPool:
                    if _was_running(r, root, invocation):
                        deaths[r] += 1
                    if deaths[r] > max_retries:
                        out[r] = _failed(r, f"worker died {deaths[r]} times", deaths[r])
                    else:
                        pending.append(r)
                        continue
                report(out[r])
    return out


def _was_running(run: GridRun, root: str, invocation: str) -> bool:
    try:
        p = json.loads((Path(root) / LOG_DIR / f"{run.slug}.json").read_text())
    except (OSError, ValueError):
        return False
    return p.get("invocation") == invocation and p.get("status") == "running"


def _run_ray(runs, params_path, root, invocation, address, num_cpus, num_gpus, max_retries,
             report) -> dict[GridRun, dict]:
    import ray

    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        # max_retries: a dead worker's task is run again (it resumes from its checkpoint);
        # retry_exceptions stays off: execute_run reports a run's own errors instead of raising.
        task = ray.remote(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=max_retries,
                          retry_exceptions=False)(execute_run)
        refs = {task.options(name=r.id).remote(r, params_path, root, invocation): r for r in runs}
        out = {}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            r = refs.pop(done[0])
            try:
                out[r] = ray.get(done[0])
            except ray.exceptions.RayError as e:  # worker died more than max_retries times, node lost...
                out[r] = _failed(r, f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}",
                                 max_retries + 1)
            report(out[r])
        return out
    finally:
        ray.shutdown()


def run_grid(runs: list[GridRun], params_path: str | Path = "params.yaml", root: str | Path = ".",
             backend: str = "local", jobs: int = 1, address: str | None = None, num_cpus: float = 1,
             num_gpus: float = 0, max_retries: int = 3, report: Callable[[dict], None] | None = None) -> list[dict]:
    """Run `runs` and return one summary row per run (run, status, attempts, wall_seconds, error),
    in grid order. status: done, up to date (finished checkpoint, nothing to do), skipped
    (a finished baseline with the same inputs), failed."""
    import yaml

    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be local or ray, got {backend!r}")
    root = Path(root).resolve()  # workers on other nodes see the same absolute path
    params_path = str(Path(params_path).resolve())
    params = yaml.safe_load(Path(params_path).read_text()) or {}
    report = report or (lambda row: None)
    invocation = f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"
    rows: dict[GridRun, dict] = {}
    keys: dict[GridRun, str | None] = {}
    todo = []
    for r in runs:
        if r.kind == "baseline":
            keys[r] = baseline_key(r, params, root)
            if baseline_is_finished(r, root, keys[r]):
                rows[r] = {"run": r.id, "status": "skipped", "attempts": 0, "wall_seconds": 0.0,
                           "error": "", "final_eval": None}
                report(rows[r])
                continue
        todo.append(r)

    def finished(row: dict) -> None:
        r = next(x for x in todo if x.id == row["run"])
        if r.kind == "baseline" and row["status"] == "done" and keys.get(r):
            _write_json(_ledger(root, r), {"run": r.id, "key": keys[r], "finished": time.time()})
        report(row)

    if backend == "local":
        rows |= _run_local(todo, params_path, str(root), invocation, jobs, max_retries, finished)
    else:
        rows |= _run_ray(todo, params_path, str(root), invocation, address, num_cpus, num_gpus, max_retries,
                         finished)
    ordered = [rows[r] for r in runs]
    _write_summary(root / LOG_DIR / "summary.csv", ordered)
    return ordered


SUMMARY_COLUMNS = ("run", "status", "attempts", "wall_seconds", "error")


def _write_summary(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SUMMARY_COLUMNS)
        w.writerows([[r[c] for c in SUMMARY_COLUMNS] for r in rows])
    os.replace(tmp, path)


def format_summary(rows: list[dict]) -> str:
    """The closing table: one line per run."""
    table = [list(SUMMARY_COLUMNS)] + [[r["run"], r["status"], str(r["attempts"]), f"{r['wall_seconds']:.1f}",
                                        r["error"].splitlines()[0] if r["error"] else ""] for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(SUMMARY_COLUMNS) - 1)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)) + "  " + row[-1] for row in table]
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return "\n".join(lines + [", ".join(f"{n} {s}" for s, n in counts.items())])


# --- command line --------------------------------------------------------------------------------


@click.group()
def cli() -> None:
    """RL Token (RLT) reproduction tools."""


@cli.command()
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: this machine (no Ray needed); ray: one Ray task per run")
@click.option("--address", default=None, help="Ray cluster address (auto, host:port, ray://host:10001); "
              "default: RAY_ADDRESS, else a new Ray instance on this machine")
@click.option("--params", "params_path", default=None, type=click.Path(dir_okay=False),
              help="params file  [default: <root>/params.yaml]")
@click.option("--root", default=".", show_default=True, type=click.Path(file_okay=False),
              help="project folder holding data/ (on a cluster: shared storage every node mounts at this path)")
@click.option("--only", multiple=True, help="kind/method/task/seed pattern (wildcards; repeatable), e.g. rlt/*/ethernet")
@click.option("--jobs", "-j", default=1, show_default=True, type=click.IntRange(min=1),
              help="local backend: worker processes (1: one run after another in this process)")
@click.option("--num-cpus", default=1.0, show_default=True, type=float, help="ray backend: CPUs each run reserves")
@click.option("--num-gpus", default=0.0, show_default=True, type=float, help="ray backend: GPUs each run reserves")
@click.option("--max-retries", default=3, show_default=True, type=click.IntRange(min=0),
              help="times a run whose worker died is run again (it resumes from its checkpoint)")
@click.option("--dry-run", is_flag=True, help="list the selected runs and exit")
def grid(backend, address, params_path, root, only, jobs, num_cpus, num_gpus, max_retries, dry_run) -> None:
    """Run the experiment grid (train_online, ablations and baselines matrices of params.yaml)."""
    import yaml

    params_path = params_path or str(Path(root) / "params.yaml")
    try:
        params = yaml.safe_load(Path(params_path).read_text()) or {}
        runs = select(enumerate_grid(params), only)
    except (OSError, ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from None
    if dry_run:
        click.echo("\n".join(r.id for r in runs))
        return
    where = f"ray ({address or os.environ.get('RAY_ADDRESS') or 'new local instance'})" if backend == "ray" else \
        f"local, {jobs} worker{'s' if jobs > 1 else ''}"
    click.echo(f"[grid] {len(runs)} runs on {where}; logs in {Path(root) / LOG_DIR}", err=True)
    t0 = time.perf_counter()
    # Runs take minutes each: a bar over finished runs (each run's own progress is in its log).
    bar = tqdm(total=len(runs), desc="grid", unit="run", file=sys.stderr, dynamic_ncols=True)

    def report(row: dict) -> None:
        err = f": {row['error'].splitlines()[0]}" if row["error"] else ""
        bar.write(f"[grid] {row['run']} {row['status']} ({row['wall_seconds']:.1f} s){err}", file=sys.stderr)
        bar.update(1)

    try:
        rows = run_grid(runs, params_path, root, backend=backend, jobs=jobs, address=address, num_cpus=num_cpus,
                        num_gpus=num_gpus, max_retries=max_retries, report=report)
    finally:
        bar.close()
    click.echo(format_summary(rows))
    click.echo(f"[grid] wall {time.perf_counter() - t0:.1f} s", err=True)
    if any(r["status"] == "failed" for r in rows):
        sys.exit(1)


if __name__ == "__main__":
    # `python -m rlt.grid`: use the importable module's functions, so workers unpickle
    # rlt.grid.execute_run by reference instead of a copy of __main__
    from rlt.grid import cli as _cli

    _cli()
