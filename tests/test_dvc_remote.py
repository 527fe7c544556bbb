"""docs/sharing.md's recipe works: a pipeline's outputs pushed to a local-directory DVC remote
come back in a fresh copy with `dvc pull`, and the copy's `dvc status` says nothing must rerun.

A real round trip through DVC's command line, on a tiny one-stage pipeline in a temporary folder
(not this project's .dvc/config, which has no default remote)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path


def dvc(cwd: Path, *args: str) -> str:
    """`dvc <args>` in `cwd`, in this process (DVC's own CLI entry point, without a new
    interpreter's ~2 s start per command)."""
    import contextlib
    import io
    import os

    from dvc.cli import main

    out, old = io.StringIO(), os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            rc = main(list(args))
    finally:
        os.chdir(old)
    assert rc == 0, f"dvc {' '.join(args)} (exit {rc}):\n{out.getvalue()}"
    return out.getvalue()


def test_push_then_pull_in_a_fresh_copy(tmp_path, monkeypatch):
    monkeypatch.setenv("DVC_NO_ANALYTICS", "1")  # CI may have no network
    lab, remote, clone = tmp_path / "lab", tmp_path / "remote", tmp_path / "clone"
    lab.mkdir()
    # One stage writing a directory output, as the demo and VLA stages do.
    (lab / "make.py").write_text("import pathlib, sys\nd = pathlib.Path('out'); d.mkdir(exist_ok=True)\n"
                                 "(d / 'a.txt').write_text('demo ' * 100)\n(d / 'b.bin').write_bytes(bytes(range(256)))\n")
    (lab / "dvc.yaml").write_text(f"stages:\n  make:\n    cmd: {sys.executable} make.py\n    deps: [make.py]\n"
                                  f"    outs: [out]\n")
    dvc(lab, "init", "--no-scm", "-q")
    dvc(lab, "repro", "-q")
    dvc(lab, "remote", "add", "-d", "lab", str(remote))  # the recipe's one set-up line
    dvc(lab, "push", "-q")
    assert any(p.is_file() for p in remote.rglob("*"))

    # A fresh copy: the code, dvc.yaml, dvc.lock and .dvc/config, no cache and no outputs.
    clone.mkdir()
    for name in ("make.py", "dvc.yaml", "dvc.lock"):
        shutil.copy(lab / name, clone / name)
    (clone / ".dvc").mkdir()
    shutil.copy(lab / ".dvc/config", clone / ".dvc/config")
    dvc(clone, "pull", "-q")
    for name in ("a.txt", "b.bin"):
        assert (clone / "out" / name).read_bytes() == (lab / "out" / name).read_bytes()
    assert "up to date" in dvc(clone, "status")  # nothing to recompute in the copy
