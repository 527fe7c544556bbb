"""`RLTConfig`: every knob of the online actor-critic (Sec. IV-B, Alg. 1, App. "Additional
experiment details"), one commented field each.

The paper's ablations are keys, not code forks:
    w/o chunk          -> chunk=1, stride=1  (with a ResNet-10 state upstream, not this module's job)
    beta = 0 (w/o BC)  -> beta=0.0
    w/o pass-through   -> use_reference_in_actor=False

Update-to-data ratio, precisely. `utd_ratio` counts gradient updates (critic updates) per
*stored stride-`stride` chunk transition*. A chunk step of the actor executes `chunk` control
steps and yields chunk/stride transitions, so the paper's G (updates per env chunk step in
Alg. 1) is `G = utd_ratio * chunk / stride` = 5 * 10 / 2 = 25. At 50 Hz that is
25 transitions/s * 5 = 125 critic updates per second of robot data (DESIGN.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rlt.config import check_ints

BC_REDUCTIONS = ("step_mean", "sum", "mean")
STATE_NORMS = ("standardize", "layer_norm", "none")  # = rlt.rl.networks.STATE_NORMS


@dataclass
class RLTConfig:
    # --- sizes -------------------------------------------------------------------------------
    state_dim: int = 128 + 28  # width of x = (z_rl, proprio); set from the RL token + env proprio
    action_dim: int = 14  # per control step: 2 arms x (3 translation + 3 rotation + 1 gripper)
    chunk: int = 10  # C: actions per actor/critic chunk (paper: 10 at 50 Hz)
    stride: int = 2  # replay stores a chunk transition every `stride` control steps

    # --- return -------------------------------------------------------------------------------
    gamma: float = 0.99  # per control step; a chunk of n steps is discounted by gamma**n

    # --- networks -----------------------------------------------------------------------------
    hidden_dims: tuple[int, ...] = (256, 256)  # paper: 2x256; (512, 512, 512) for screw
    state_norm: str = "standardize"  # normalization of the state part x of every MLP input
    #   (actions and references are already in [-1, 1]): "standardize" = per-feature (x - mean)
    #   / std with statistics from the warmup data, frozen for the run and saved with it;
    #   "layer_norm" = one per-sample LayerNorm over the whole x (the old default: it removes each
    #   sample's mean and scale across features, so the 28 proprio features' millimetres share one
    #   scale with the 128 token features; plain TD3 on a 4-D benchmark stalled with it, issue 19);
    #   "none" = raw x.
    hidden_layer_norm: bool = False  # LayerNorm after each hidden Linear (RLPD-style critic)
    actor_std: float = 0.05  # fixed std of the Gaussian actor, in normalized action units
    use_reference_in_actor: bool = True  # False = "w/o pass-through": actor sees x only

    # --- losses -------------------------------------------------------------------------------
    beta: float = 0.1  # BC weight in  -Q + beta * ||a - ref||^2 ; 0 = "w/o BC" ablation
    bc_reduction: str = "step_mean"  # how ||a - ref||^2 over a (C, action_dim) chunk becomes
    #   one number per sample: "step_mean" = sum over action dims, mean over the C steps (beta
    #   then means the same thing for C=10 and C=1); "sum" = the literal squared 2-norm of the
    #   flattened chunk (C times larger); "mean" = mean over all C*action_dim entries.
    reference_dropout: float = 0.5  # fraction of each actor batch whose reference is zeroed
    target_noise_std: float = 0.05  # a' = pi(x', ref') + this noise (TD3 target smoothing;
    #   equal to actor_std it means "a' is a sample of the actor", as in Eq. 3); 0 = mean
    target_noise_clip: float = 0.1  # |noise| clipped here (TD3's c); 0 = no clipping
    # Bounds on the TD target Q_hat. The reward is sparse (+1 on success, which ends the
    # episode), so every return lies in [0, 1]. Unbounded, the critic ran away in 5 of 12
    # default runs (Q ~ 5-770 on replay data) and the actor chased it out of the data; -inf/inf
    # restore the unbounded target.
    target_min: float = 0.0
    target_max: float = 1.0

    # --- optimisation -------------------------------------------------------------------------
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    grad_clip: float = 10.0  # global grad-norm clip for each network
    tau: float = 0.005  # Polyak rate of the target critics, applied after every critic update
    batch_size: int = 256
    critic_updates_per_actor_update: int = 2  # paper: two critic updates per actor update
    utd_ratio: int = 5  # critic updates per stored chunk transition (see module docstring)
    bf16_autocast: bool = False  # opt-in CPU bf16 autocast for forward passes: ~1.5x where the CPU
    #   has native bf16 (AVX512_BF16 / AMX), 12x *slower* on AVX2-only CPUs, and results then depend
    #   on the CPU; without native bf16 the agent warns and runs fp32 (rlt/rl/precision.py)

    # --- data / schedule ----------------------------------------------------------------------
    replay_capacity: int = 100_000  # chunk transitions (~3 KB each at the default widths)
    warmup_steps: int = 5000  # N_warm: control steps of VLA rollouts that pre-fill the replay
    seed: int = 0

    def __post_init__(self):
        self.hidden_dims = tuple(int(h) for h in self.hidden_dims)
        check_ints(self, 1, "state_dim", "action_dim", "chunk", "stride", "batch_size",
                   "critic_updates_per_actor_update", "utd_ratio", "replay_capacity")
        if self.stride > self.chunk:
            raise ValueError(f"RLTConfig.stride must be <= chunk ({self.chunk}), got {self.stride}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"RLTConfig.gamma must be in (0, 1], got {self.gamma!r}")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            raise ValueError(f"RLTConfig.hidden_dims must be a non-empty tuple of ints >= 1, "
                             f"got {self.hidden_dims!r}")
        if not self.actor_std >= 0.0:
            raise ValueError(f"RLTConfig.actor_std must be >= 0, got {self.actor_std!r}")
        if not self.beta >= 0.0:
            raise ValueError(f"RLTConfig.beta must be >= 0, got {self.beta!r}")
        if self.state_norm not in STATE_NORMS:
            raise ValueError(f"RLTConfig.state_norm must be one of {STATE_NORMS}, got {self.state_norm!r}")
        if self.bc_reduction not in BC_REDUCTIONS:
            raise ValueError(f"RLTConfig.bc_reduction must be one of {BC_REDUCTIONS}, "
                             f"got {self.bc_reduction!r}")
        if not 0.0 <= self.reference_dropout < 1.0:
            raise ValueError(f"RLTConfig.reference_dropout must be in [0, 1), got {self.reference_dropout!r}")
        for k in ("target_noise_std", "target_noise_clip", "warmup_steps"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"RLTConfig.{k} must be >= 0, got {getattr(self, k)!r}")
        for k in ("actor_lr", "critic_lr", "grad_clip"):
            if not getattr(self, k) > 0:
                raise ValueError(f"RLTConfig.{k} must be > 0, got {getattr(self, k)!r}")
        if not self.target_min < self.target_max:
            raise ValueError(f"RLTConfig.target_min must be < target_max, got {self.target_min!r} >= {self.target_max!r}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"RLTConfig.tau must be in (0, 1], got {self.tau!r}")

    @property
    def updates_per_chunk_step(self) -> float:
        """The paper's G: critic updates per executed chunk of `chunk` control steps."""
        return self.utd_ratio * self.chunk / self.stride

    @classmethod
    def from_dict(cls, d: dict) -> "RLTConfig":
        """Build from a params dict; an unknown key or a wrong type is an error that names it."""
        from rlt.utils import config_from_dict

        return config_from_dict(cls, d)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden_dims"] = list(self.hidden_dims)
        return d
