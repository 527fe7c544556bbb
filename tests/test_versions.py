"""The package versions that make `dvc repro` reproduce dvc.lock are pinned, and checked at import."""

import re
import warnings
from pathlib import Path

import pytest

import rlt

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_pins_the_versions_rlt_checks():
    deps = re.search(r"dependencies = \[(.*?)\]", (ROOT / "pyproject.toml").read_text(), re.S).group(1)
    pins = dict(re.findall(r'"([A-Za-z0-9_-]+)==([^"]+)"', deps))
    for name, version in rlt.REPRODUCIBLE_VERSIONS.items():
        assert pins.get(name) == version, f"pyproject.toml must pin {name}=={version}"


def test_a_version_other_than_the_pinned_one_warns(monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rlt._check_versions()  # the test environment is installed from pyproject.toml
    monkeypatch.setitem(rlt.REPRODUCIBLE_VERSIONS, "mujoco", "0.0.1")
    with pytest.warns(RuntimeWarning, match=r"mujoco .* installed, but .* made with mujoco 0\.0\.1"):
        rlt._check_versions()
