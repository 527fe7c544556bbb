"""The paper's four RLT ablations (Sec. V-B) as params of the same online loop, not code forks,
plus one the paper does not run (issue 19):

    rlt_no_rl_token      state: resnet10          x = frozen ResNet-10 features + proprio
    rlt_no_chunk         state: resnet10, rlt: {chunk: 1, stride: 1, ...}   single-step actor
    rlt_no_bc            rlt: {beta: 0.0}         actor trained with -Q alone
    rlt_no_pass_through  rlt: {use_reference_in_actor: false}   actor input x only
    rlt_no_interventions interventions: {enabled: false}   the operator never takes over, so
                         RL's own share of the gain is known (everything else is RLT's)

Each variant is `train_online`'s params with the variant's overrides on top (`rlt` and
`interventions` merged key by key into train_online's), run by rlt.rl.online.train_online
under the variant's name.
A ResNet-10 variant collects its own warmup data (the shared warmup buffer holds RL-token
states); the others start from the shared warmup buffer, like RLT.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable

from rlt.rl.config import RLTConfig
from rlt.rl.interventions import InterventionConfig
from rlt.rl.online import TrainOnlineConfig, train_online

STATES = ("rl_token", "resnet10")
DEFAULT_VARIANTS = {
    "rlt_no_rl_token": {"state": "resnet10"},
    # C=1 at stride 1: utd_ratio 2 keeps the learner near RLT's updates per robot second
    # (RLT: 5 per stride-2 transition = 2.5 per control step; here 2 per control step).
    "rlt_no_chunk": {"state": "resnet10", "rlt": {"chunk": 1, "stride": 1, "utd_ratio": 2}},
    "rlt_no_bc": {"rlt": {"beta": 0.0}},
    "rlt_no_pass_through": {"rlt": {"use_reference_in_actor": False}},
    "rlt_no_interventions": {"interventions": {"enabled": False}},
}
_VARIANT_KEYS = {"state", "rlt", "interventions", "replan_every"}


@dataclass
class AblationsConfig:
    """`ablations` section of params.yaml."""

    task: str = "ethernet"  # the paper ablates on Ethernet
    run: list[str] = field(default_factory=lambda: list(DEFAULT_VARIANTS))  # DVC matrix: which variants
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # DVC matrix
    variants: dict[str, dict[str, Any]] = field(default_factory=lambda: {k: dict(v) for k, v in DEFAULT_VARIANTS.items()})

    def __post_init__(self):
        unknown = [v for v in self.run if v not in self.variants]
        if unknown:
            raise ValueError(f"ablations.run: {unknown} not in ablations.variants ({sorted(self.variants)})")
        for name, v in self.variants.items():
            bad = sorted(set(v) - _VARIANT_KEYS)
            if bad:
                raise ValueError(f"ablations.variants.{name}: unknown key(s) {bad}; known: {sorted(_VARIANT_KEYS)}")
            if v.get("state", "rl_token") not in STATES:
                raise ValueError(f"ablations.variants.{name}.state must be one of {STATES}, got {v['state']!r}")
            RLTConfig.from_dict({**RLTConfig().to_dict(), **v.get("rlt", {})})  # bad rlt keys stop here
            _interventions(InterventionConfig(), v, name)  # and bad interventions keys


def _interventions(base: InterventionConfig, variant: dict, name: str = "") -> InterventionConfig:
    over = variant.get("interventions", {})
    known = {f.name for f in dataclasses.fields(InterventionConfig)}
    bad = sorted(set(over) - known)
    if bad:
        raise ValueError(f"ablations.variants.{name}.interventions: unknown key(s) {bad}; known: {sorted(known)}")
    return InterventionConfig(**{**dataclasses.asdict(base), **over})


def variant_config(base: TrainOnlineConfig, variant: dict) -> TrainOnlineConfig:
    """train_online's config with the variant's `rlt` and `interventions` overrides merged in."""
    rlt = RLTConfig.from_dict({**base.rlt.to_dict(), **variant.get("rlt", {})})
    return dataclasses.replace(base, rlt=rlt, interventions=_interventions(base.interventions, variant))


def run_variant(name: str, variant: dict, base: TrainOnlineConfig, task: str, seed: int, vla, rl_token,
                checkpoint_path, warmup: dict | None, resnet=None, on_checkpoint=None,
                log: Callable[[str], None] = print) -> dict:
    """One ablation run; `resnet` is required for state: resnet10 (and then `warmup` is ignored)."""
    cfg = variant_config(base, variant)
    extra: dict[str, Any] = {"method": name, "variant": variant}
    kwargs: dict[str, Any] = {}
    if variant.get("state", "rl_token") == "resnet10":
        if resnet is None:
            raise ValueError(f"ablation {name}: state resnet10 needs the pretrained ResNet-10 (pretrain_resnet stage)")
        from rlt.vision.state import ResNetState

        replan = int(variant.get("replan_every", 10))
        kwargs["state_factory"] = lambda instruction, chunk: ResNetState(vla, resnet, instruction, chunk, replan)
        kwargs["state_dim"] = ResNetState(vla, resnet, "", cfg.rlt.chunk, replan).state_dim
        extra["resnet"] = getattr(resnet, "checkpoint_hash", None)
        warmup = None  # its states are RL tokens: collect ResNet-state warmup data instead
    return train_online(cfg, task, seed, vla, rl_token, checkpoint_path, warmup=warmup, on_checkpoint=on_checkpoint,
                        log=log, method=name, extra_hash=extra, **kwargs)
