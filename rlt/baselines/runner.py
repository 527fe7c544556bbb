"""The baselines' common entry point: `baselines` params -> one run of a method on a task/seed.

Every method gets RLT's environment, action space (14-D deltas at 50 Hz), intervention rule and
budget (20 critical-phase training episodes) and issue 19's protocol (rlt/baselines/common.py):
evaluation on eval_base's fixed seeds (rlt.rl.online.evaluation_seeds) with a final round of 50,
the base VLA (PLD, DAgger) re-planning every 10 steps like eval_base and RLT, and x standardized
per feature with statistics from the data before learning starts (DSRL, HIL-SERL, PLD). Every run
returns {"rows", "eval_rows", "summary", ...} in the per-episode schema of
rlt.rl.online.episode_row, so evaluation and plots treat all methods alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from rlt.utils import config_from_dict

METHODS = ("hil_serl", "pld", "dsrl", "dagger")


def method_config(method: str, overrides: dict):
    """The method's typed config from its params overrides (unknown keys are errors)."""
    if method == "hil_serl":
        from rlt.baselines.hil_serl import HILSERLConfig as C
    elif method == "pld":
        from rlt.baselines.pld import PLDConfig as C
    elif method == "dsrl":
        from rlt.baselines.dsrl import DSRLConfig as C
    elif method == "dagger":
        from rlt.baselines.dagger import DAggerConfig as C
    else:
        raise ValueError(f"unknown baseline {method!r}; known: {METHODS}")
    return config_from_dict(C, overrides or {})


@dataclass
class BaselinesConfig:
    """`baselines` section of params.yaml (DVC matrix method x task x seed)."""

    run: list[str] = field(default_factory=lambda: list(METHODS))  # matrix: which methods
    tasks: list[str] = field(default_factory=lambda: ["ethernet"])  # matrix (paper: Ethernet)
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # matrix
    hil_serl: dict[str, Any] = field(default_factory=dict)  # rlt.baselines.hil_serl.HILSERLConfig overrides
    pld: dict[str, Any] = field(default_factory=dict)  # rlt.baselines.pld.PLDConfig overrides
    dsrl: dict[str, Any] = field(default_factory=dict)  # rlt.baselines.dsrl.DSRLConfig overrides
    dagger: dict[str, Any] = field(default_factory=dict)  # rlt.baselines.dagger.DAggerConfig overrides

    def __post_init__(self):
        bad = [m for m in self.run if m not in METHODS]
        if bad:
            raise ValueError(f"baselines.run: unknown method(s) {bad}; known: {list(METHODS)}")
        for m in METHODS:  # every method's section is checked, run or not
            try:
                method_config(m, getattr(self, m))
            except (ValueError, TypeError) as e:
                raise ValueError(f"baselines.{m}: {e}") from None

    def config(self, method: str):
        return method_config(method, getattr(self, method))


def run_baseline(method: str, cfg: BaselinesConfig, task: str, seed: int, vla_path: Path, rl_token_path: Path,
                 demo_root: Path, resnet_path: Path, log: Callable[[str], None] = print,
                 progress: Callable[[dict], None] | None = None) -> dict:
    """One run of `method`; inputs are loaded here (only those the method reads)."""
    from rlt.rl_token.checkpoint import load_vla_and_rl_token
    from rlt.vla.checkpoint import load_vla

    mcfg = cfg.config(method)
    if method == "hil_serl":  # no VLA at all
        from rlt.baselines.hil_serl import train_hil_serl
        from rlt.vision.resnet10 import load_resnet10

        return train_hil_serl(mcfg, task, seed, load_resnet10(resnet_path), log=log, progress=progress,
                              demo_root=demo_root)
    if method == "dagger":  # the VLA only
        from rlt.baselines.dagger import train_dagger

        return train_dagger(mcfg, task, seed, load_vla(vla_path, device="cpu"), demo_root, log=log)
    vla, tok = load_vla_and_rl_token(vla_path, rl_token_path, device="cpu")
    if method == "pld":
        from rlt.baselines.pld import train_pld

        return train_pld(mcfg, task, seed, vla, tok, log=log, progress=progress)
    from rlt.baselines.dsrl import train_dsrl

    return train_dsrl(mcfg, task, seed, vla, tok, log=log)
