"""Params profiles: overlays of params.yaml for `dvc exp run` (smoke test, paper scale).

    dvc exp run --temp $(python -m rlt.profiles smoke)      # every stage for real, tiny, in a temp copy
    dvc exp run --queue $(python -m rlt.profiles paper) && dvc queue start -j 1

A profile (profiles/<name>.yaml) has params.yaml's layout and lists only what it changes. This
prints one DVC/Hydra `-S` override per changed leaf (`key=value`, or `+key=value` for a key that
params.yaml does not have), values in YAML flow style without spaces, so the shell splits them
safely. Lists replace lists whole; dicts merge key by key.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

PROFILES_DIR = Path(__file__).resolve().parents[1] / "profiles"


def _flow(v) -> str:
    s = json.dumps(v, separators=(",", ":"))
    if " " in s:
        raise ValueError(f"profile value {s} contains a space; the shell would split it")
    return s


def _has(d: dict, path: list[str]) -> bool:
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return False
        d = d[k]
    return True


def overrides(profile: dict, params: dict, prefix: list[str] | None = None) -> list[str]:
    """`-S` override arguments turning `params` into params + `profile`."""
    prefix = prefix or []
    out: list[str] = []
    for k, v in profile.items():
        path = [*prefix, str(k)]
        if isinstance(v, dict) and v:
            out += overrides(v, params, path)
            continue
        key = ".".join(path)
        out += ["-S", f"{'' if _has(params, path) else '+'}{key}={_flow(v)}"]
    return out


def merged(profile: dict, params: dict) -> dict:
    """params + profile with the same semantics as the printed overrides (what DVC will run)."""
    out = dict(params)
    for k, v in profile.items():
        if isinstance(v, dict) and v and isinstance(out.get(k), dict):
            out[k] = merged(v, out[k])
        else:
            out[k] = v
    return out


def load_profile(name: str) -> dict:
    path = PROFILES_DIR / f"{name}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in PROFILES_DIR.glob("*.yaml"))
        raise SystemExit(f"unknown profile {name!r}; known: {known} (in {PROFILES_DIR})")
    return yaml.safe_load(path.read_text()) or {}


def describe(path: Path) -> str:
    """A profile's one-line description: the first line of its leading comment."""
    for line in Path(path).read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").rstrip(":").strip()
        if line.strip():
            break
    return "(no description: start the file with a # comment)"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: python -m rlt.profiles <profile>   (prints dvc exp run -S overrides)")
    params = yaml.safe_load((PROFILES_DIR.parent / "params.yaml").read_text())
    print(" ".join(overrides(load_profile(argv[0]), params)))


if __name__ == "__main__":
    main()
