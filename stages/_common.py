"""Helpers shared by the stage entry points (params loading, report writing)."""

from __future__ import annotations

import csv
import os
import tempfile
from pathlib import Path

import click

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
