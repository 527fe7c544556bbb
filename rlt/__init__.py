"""RL Token (RLT) reproduced in MuJoCo simulation."""

import os
import warnings
from importlib import metadata

# Headless rendering on CPU (Mesa EGL); must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

# The versions whose numerics produced dvc.lock; pyproject.toml pins the same (a test checks).
# Another MuJoCo changes the simulated trajectories (4.1.0 did), so `dvc repro` would not
# reproduce the committed hashes: say so once, at import, instead of letting results drift.
REPRODUCIBLE_VERSIONS = {"mujoco": "4.0.1", "torch": "2.13.0", "numpy": "2.4.6"}


def _check_versions() -> None:
    for name, want in REPRODUCIBLE_VERSIONS.items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
        if have.split("+")[0] != want:
            warnings.warn(f"{name} {have} is installed, but the committed results (dvc.lock) were made with "
                          f"{name} {want}: `dvc repro` will not reproduce them bit for bit "
                          f"(`pip install -e .` installs the pinned versions)", RuntimeWarning, stacklevel=2)


_check_versions()

# `import rlt` registers the Gymnasium ids (rlt/Ethernet-v0, rlt/Charger-v0, rlt/Screw-v0,
# rlt/ZipTie-v0), as Gymnasium's own env packages do on import; the task modules themselves
# load only when an env is made.
from rlt.envs.registry import register_all as _register_all  # noqa: E402

_register_all()
