"""Helpers shared by the stage entry points (params loading, report writing)."""

from __future__ import annotations

import csv
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Callable

import click
from tqdm import tqdm

from rlt.config import ConfigError, load_section
from rlt.data.demos import write_json  # noqa: F401  (re-exported for stages)


def load_params(path: str, section: str, cls):
    """Load and validate a params section; a bad key/value stops the stage before any work."""
    try:
        return load_section(path, section, cls)
    except (ConfigError, ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from None


def require_files(*paths) -> None:
    """Fail early, naming the missing input, instead of after minutes of work."""
    for p in paths:
        if not Path(p).exists():
            raise click.ClickException(f"missing input {p} (run the upstream stage first: dvc repro)")


def write_history_csv(path: str | Path, history: dict) -> None:
    """A training-curve CSV (one row per logged step) that `dvc plots show` can render."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = list(history)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        w.writerows(zip(*(history[k] for k in keys)))
    os.replace(tmp, path)


class LogProgress:
    """A tqdm bar moved by a run's own log lines, for library loops that take a `log` callback
    but no progress callback (rlt/rl/online.py, rlt/baselines/, rlt/vision/pretrain.py): every
    message is still printed (above the bar), and `advance(message, position)` returns the new
    position (or the same one). Under DVC (no terminal) the bar prints at most every 10 s."""

    def __init__(self, desc: str, total: int | None, advance: Callable[[str, int], int], unit: str = "ep"):
        self.advance = advance
        self.bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                        mininterval=1.0 if sys.stderr.isatty() else 10.0)

    def __call__(self, msg: str) -> None:
        self.bar.write(msg, file=sys.stderr)
        n = self.advance(msg, self.bar.n)
        if n != self.bar.n:
            self.bar.update(n - self.bar.n)

    def __enter__(self) -> "LogProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()


# "<run> ep <i>" is a training episode; warmup top-ups and PLD's probe rollouts are not.
_TRAIN_EPISODE = re.compile(r"(?<!warmup )(?<!probe )\bep \d+\b")
_RESUMED_AT = re.compile(r"resuming .* at episode (\d+)/")


def training_episodes(msg: str, n: int) -> int:
    """LogProgress advance: one per training-episode line; a resumed run starts where it stopped."""
    resumed = _RESUMED_AT.search(msg)
    if resumed:
        return int(resumed.group(1))
    return n + 1 if _TRAIN_EPISODE.search(msg) else n


def logged_steps(msg: str, n: int) -> int:
    """LogProgress advance: adds an episode line's `steps=<k>` (warmup control steps)."""
    m = re.search(r"\bsteps=(\d+)", msg)
    return n + int(m.group(1)) if m else n


def logged_step_of(msg: str, n: int) -> int:
    """LogProgress advance: jumps to a training log's `step <i>/<total>`."""
    m = re.search(r"\bstep (\d+)/\d+", msg)
    return int(m.group(1)) if m else n
