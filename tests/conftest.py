"""Shared test helpers. Tasks whose module is not written yet are skipped, not failed."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from rlt.envs.registry import TASKS  # noqa: E402

ALL_TASKS = sorted(TASKS)


def require_task(task: str):
    """The task's env class, or skip the test if the task's module does not exist yet.

    Only a *missing* module skips; a module that exists but fails to import fails the test.
    """
    module, cls, _ = TASKS[task]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name == module:
            pytest.skip(f"{task}: {module} is not written yet")
        raise
    return getattr(mod, cls)


def load_benchmark(name: str):
    """benchmarks/<name>.py as a module (the scripts are not a package). benchmarks/ goes on the
    path, as when a script runs, so one benchmark can import another."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
