"""`dvc repro` with independent stages run side by side (`make -j` for the DVC pipeline).

    python -m rlt.repro -j 2                 # the whole pipeline, two stages at a time
    python -m rlt.repro -j 2 train_online    # a stage (and what it needs)

`dvc repro` runs one stage at a time, but most of this pipeline is independent runs (tasks x
seeds x methods), each a single-threaded process: on a 2-core machine two at a time halve the
wall time. DVC's documented way to parallelize is to launch `dvc repro` on independent stages
several times (https://dvc.org/doc/command-reference/repro#parallel-stage-execution); this does
exactly that, in dependency order: a stage starts once every stage it depends on has finished,
as `dvc repro --single-item <stage>` (which skips it if it is up to date, exactly as `dvc repro`
would). DVC holds its repo lock only while it checks and records a stage, so a launch that
meets "Unable to acquire lock" is retried. A failed stage stops only what depends on it; the
rest finishes, the failures are listed and the exit status is 1.

Before launching anything it checks params.yaml (`rlt check`: every section through its typed
config, every task name), so a typo stops the run at once instead of ~35 minutes in. While it
runs it prints each stage's start (with its log file), its end (ran / up to date / FAILED,
elapsed time) and, every minute, what is still running with the last line of its log (e.g. a
tqdm bar). Each stage's full output goes to logs/repro/<stage>.log (`--log-dir`).
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import click

LOCK_ERROR = "Unable to acquire lock"
LOCK_RETRIES = 60
HEARTBEAT_S = 60.0  # how often the stages still running are listed


def stage_graph(targets: list[str]) -> dict[str, set[str]]:
    """{stage: the stages it depends on} for `targets` and everything upstream (all if empty)."""
    import networkx as nx
    from dvc.repo import Repo

    with Repo(".") as repo:
        g = repo.index.graph  # edges: stage -> stages it depends on
        by_name = {s.addressing: s for s in g.nodes}
        if targets:
            unknown = [t for t in targets if t not in by_name and not any(n.startswith(t + "@") for n in by_name)]
            if unknown:
                raise SystemExit(f"unknown stage(s) {unknown}; see `dvc stage list`")
            roots = [s for n, s in by_name.items() if n in targets or n.split("@")[0] in targets]
            keep = set(roots).union(*(nx.descendants(g, s) for s in roots))
        else:
            keep = set(g.nodes)
        return {s.addressing: {d.addressing for d in g.successors(s) if d in keep} for s in keep}


# Among stages of equal chain length, these families go first, in this order: the RLT runs are
# the paper's main result, so a pipeline cut short (or read while it runs) has them first. By
# name alone the default pipeline ran all ablations and baselines before any RLT run.
FIRST_AMONG_EQUALS = ("train_online",)


def launch_priority(graph: dict[str, set[str]]) -> list[str]:
    """Stages in the order to prefer among ready ones: longest chain of dependents first (the
    critical path: a fine-tuning stage that eval_base, warmup and the RLT runs wait on goes before
    a baseline that only evaluate waits on), then FIRST_AMONG_EQUALS, then by name. With
    alphabetical order alone the default pipeline ran the four Ethernet baselines before
    fine-tuning screw and zip tie."""
    dependents: dict[str, set[str]] = {s: set() for s in graph}
    for s, deps in graph.items():
        for d in deps:
            dependents[d].add(s)
    height: dict[str, int] = {}

    def h(s: str) -> int:  # stages on the longest chain from s to the end of the pipeline
        if s not in height:
            height[s] = 1 + max((h(d) for d in dependents[s]), default=0)
        return height[s]

    def family_rank(s: str) -> int:
        family = s.split("@")[0]
        return FIRST_AMONG_EQUALS.index(family) if family in FIRST_AMONG_EQUALS else len(FIRST_AMONG_EQUALS)

    return sorted(graph, key=lambda s: (-h(s), family_rank(s), s))


def _log_name(stage: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stage)


def _elapsed(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    return f"{m // 60}h{m % 60:02d}m{s:02d}s" if m >= 60 else f"{m}m{s:02d}s" if m else f"{s}s"


def last_log_line(path: Path, width: int = 100) -> str:
    """The newest line of a stage log; a tqdm bar rewrites its line with \\r, so split on that too."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [x.strip() for x in re.split(r"[\r\n]", re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", tail)) if x.strip()]
    return lines[-1][:width] if lines else ""


def run(targets: list[str], jobs: int, log_dir: Path, dry: bool = False) -> int:
    graph = stage_graph(targets)
    log_dir.mkdir(parents=True, exist_ok=True)
    done, failed, skipped = set(), {}, set()
    running: dict[str, tuple[subprocess.Popen, float, int]] = {}
    order = launch_priority(graph)  # deterministic launch order among ready stages
    t0 = last_beat = time.perf_counter()
    if not dry:
        print(f"[repro] {len(graph)} stages, {jobs} at a time; each stage's output: {log_dir}/<stage>.log",
              flush=True)

    def launch(stage: str, attempt: int = 0, started: float | None = None):
        if dry:
            print(f"[repro] would run {stage}")
            done.add(stage)
            return
        log = log_dir / f"{_log_name(stage)}.log"
        f = open(log, "w")
        p = subprocess.Popen(["dvc", "repro", "--single-item", stage], stdout=f, stderr=subprocess.STDOUT)
        f.close()  # the child holds its own copy of the file
        if attempt == 0:
            print(f"[repro] start {stage}  (log: {log})", flush=True)
        running[stage] = (p, time.perf_counter() if started is None else started, attempt)

    while len(done) + len(failed) + len(skipped) < len(graph):
        for stage in order:
            if stage in done or stage in failed or stage in skipped or stage in running:
                continue
            deps = graph[stage]
            if deps & (set(failed) | skipped):
                skipped.add(stage)
                print(f"[repro] skip {stage}: an upstream stage failed", flush=True)
            elif deps <= done and len(running) < jobs:
                launch(stage)
        for stage, (p, started, attempt) in list(running.items()):
            rc = p.poll()
            if rc is None:
                continue
            del running[stage]
            text = (log_dir / f"{_log_name(stage)}.log").read_text(errors="replace")
            if rc != 0 and LOCK_ERROR in text and attempt < LOCK_RETRIES:
                time.sleep(1.0 + attempt % 5)
                launch(stage, attempt + 1, started)
                continue
            took = time.perf_counter() - started
            if rc == 0:
                done.add(stage)
                ran = "didn't change" not in text and "is cached" not in text and "up to date" not in text
                print(f"[repro] {'done' if ran else 'up to date'} {stage} in {_elapsed(took)}  "
                      f"[{len(done)}/{len(graph)} done, {_elapsed(time.perf_counter() - t0)} in]", flush=True)
            else:
                failed[stage] = rc
                print(f"[repro] FAILED {stage} after {_elapsed(took)} (exit {rc}; log: "
                      f"{log_dir / _log_name(stage)}.log)", flush=True)
        now = time.perf_counter()
        if running and now - last_beat >= HEARTBEAT_S:
            last_beat = now
            for stage, (_, started, _) in running.items():
                print(f"[repro] running {stage} for {_elapsed(now - started)}: "
                      f"{last_log_line(log_dir / f'{_log_name(stage)}.log')}", flush=True)
        time.sleep(0.2 if not dry else 0)
    print(f"[repro] {len(done)} stages done, {len(failed)} failed, {len(skipped)} skipped in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    for s, rc in failed.items():
        print(f"[repro]   failed: {s} (exit {rc})")
    return 1 if failed or skipped else 0


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("targets", nargs=-1)
@click.option("-j", "--jobs", default=2, show_default=True, type=click.IntRange(min=1),
              help="Stages run side by side (2: one per core of a 2-core machine).")
@click.option("--log-dir", default="logs/repro", show_default=True, type=click.Path(file_okay=False, path_type=Path),
              help="Each stage's output goes to LOG_DIR/<stage>.log.")
@click.option("--dry", is_flag=True, help="Check params.yaml and print the launch order; run nothing.")
def repro(targets: tuple[str, ...], jobs: int, log_dir: Path, dry: bool) -> None:
    """`dvc repro` with independent stages side by side; TARGETS are stages (default: all).

    params.yaml is checked first (`rlt check`); nothing is launched if it has a problem."""
    from rlt.check import check_file

    problems = check_file("params.yaml")  # what every DVC stage reads
    if problems:
        raise click.ClickException(f"{len(problems)} problem(s) in the params, nothing launched:\n  "
                                   + "\n  ".join(problems))
    sys.exit(run(list(targets), jobs, log_dir, dry))


def main(argv: list[str] | None = None) -> None:
    repro.main(args=argv, prog_name="python -m rlt.repro")


if __name__ == "__main__":
    main()
