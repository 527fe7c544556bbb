"""The small actor and twin critic of Sec. IV-B, on the RL state x = (z_rl, proprio).

Chunks are (B, C, action_dim) tensors at the interface and flattened to C*action_dim inside.

Squashing: the actor mean is tanh(MLP(.)), so it lies in (-1, 1) like the env's actions; the
Gaussian sample mean + std * eps is then clipped to [-1, 1]. A reference entry of exactly +-1
(e.g. a gripper command) is approached asymptotically by the mean, never met; with a fixed
std of 0.05 the clipped sample reaches it anyway.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


STATE_NORMS = ("standardize", "layer_norm", "none")


class StateStandardizer(nn.Module):
    """Per-feature standardization of the RL state x: (x - mean) / std, clipped to +-`clip`.

    The statistics are buffers: `RLTAgent.fit_state_normalization` sets them once from the warmup
    data, they stay frozen for the run and travel in the agent's checkpoint. Unlike a per-sample
    LayerNorm over x (issue 19), this keeps each feature's scale and offset: a proprio feature
    that moves by a millimetre moves the input by the same amount in every sample. Until fitted
    it is the identity. `min_std` keeps a feature that was constant in the warmup data from being
    blown up once it moves; `clip` (10 standard deviations, as Stable-Baselines3's VecNormalize)
    bounds what a state far outside the warmup data can do to the first layer."""

    def __init__(self, dim: int, min_std: float = 1e-3, clip: float = 10.0):
        super().__init__()
        self.min_std, self.clip = min_std, clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean.copy_(mean)
        self.std.copy_(std.clamp_min(self.min_std))
        self.fitted.fill_(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)


def standardizers(*nets: nn.Module) -> list[StateStandardizer]:
    """The StateStandardizer modules inside `nets` (an agent's actor, critics and target critics)."""
    return [m for net in nets for m in net.modules() if isinstance(m, StateStandardizer)]


def fit_standardizers(mods: list[StateStandardizer], xs, state_dim: int, owner: str) -> None:
    """Set the per-feature mean and std of x in every module of `mods` from the rows of `xs` (the
    states of the data available before learning starts), alike in the actor, the critics and the
    target critics. Once per run: the statistics are part of the run's networks and stay frozen,
    so a second call is an error. No modules (state_norm other than "standardize"): nothing to do."""
    if not mods:
        return
    if all(bool(m.fitted) for m in mods):
        raise RuntimeError(f"{owner}.fit_state_normalization: already fitted (the statistics are frozen for the run)")
    xs = torch.as_tensor(np.asarray(xs, np.float32))
    if xs.dim() != 2 or xs.shape[1] != state_dim or xs.shape[0] < 2:
        raise ValueError(f"fit_state_normalization: need (N >= 2, state_dim={state_dim}) states, got {tuple(xs.shape)}")
    mean, std = xs.mean(0), xs.std(0)
    for m in mods:
        m.fit(mean, std)


class StandardizedState:
    """State normalization for an agent with `actor`, `critic`, `critic_target` and
    `cfg.state_dim` (RLTAgent, SACAgent): one fit of the StateStandardizers inside them."""

    def _standardizers(self) -> list[StateStandardizer]:
        return standardizers(self.actor, self.critic, self.critic_target)

    @property
    def state_normalization_fitted(self) -> bool:
        """True once the statistics are set (always True for state_norm other than "standardize")."""
        return all(bool(m.fitted) for m in self._standardizers())

    def fit_state_normalization(self, xs) -> None:
        """Set the per-feature mean and std of x (state_norm "standardize") from the rows of `xs`,
        the states of the data available before learning starts (RLT: the warmup data), in the
        actor, the critics and the target critics alike. Once per run: a second call is an error."""
        fit_standardizers(self._standardizers(), xs, self.cfg.state_dim, type(self).__name__)


def state_norm_module(kind: str, state_dim: int) -> nn.Module:
    """The input normalization of x named by RLTConfig.state_norm."""
    if kind == "standardize":
        return StateStandardizer(state_dim)
    if kind == "layer_norm":  # the old default: one per-sample LayerNorm over the whole x
        return nn.LayerNorm(state_dim)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"RLTConfig.state_norm must be one of {STATE_NORMS}, got {kind!r}")


def mlp(in_dim: int, hidden_dims: tuple[int, ...], out_dim: int, hidden_layer_norm: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden_dims:
        layers.append(nn.Linear(d, h))
        if hidden_layer_norm:
            layers.append(nn.LayerNorm(h))
        layers.append(nn.ReLU())
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def clip_straight_through(a: torch.Tensor) -> torch.Tensor:
    """Clip to [-1, 1] in the forward pass, identity gradient in the backward pass, so a sample
    that lands just outside the box still tells the actor which way the critic prefers."""
    return a + (a.clamp(-1.0, 1.0) - a).detach()


class Actor(nn.Module):
    """pi(a_1:C | x, ref_1:C) = N(mu(x, ref), std^2 I) over the flattened chunk (Eq. 4).

    With use_reference=False ("w/o pass-through") the reference never enters the network.
    """

    def __init__(self, state_dim: int, action_dim: int, chunk: int, hidden_dims: tuple[int, ...],
                 std: float, use_reference: bool = True, state_norm: str = "standardize",
                 hidden_layer_norm: bool = False):
        super().__init__()
        self.action_dim, self.chunk, self.std, self.use_reference = action_dim, chunk, std, use_reference
        self.state_norm = state_norm_module(state_norm, state_dim)
        in_dim = state_dim + (chunk * action_dim if use_reference else 0)
        self.net = mlp(in_dim, hidden_dims, chunk * action_dim, hidden_layer_norm)

    def forward(self, x: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Mean chunk mu(x, ref), shape (B, C, action_dim), in (-1, 1)."""
        h = self.state_norm(x)
        if self.use_reference:
            h = torch.cat([h, reference.flatten(1).to(h.dtype)], dim=-1)
        return torch.tanh(self.net(h)).view(-1, self.chunk, self.action_dim)

    def sample(self, x: torch.Tensor, reference: torch.Tensor, generator: torch.Generator,
               noise_std: float | None = None, noise_clip: float = 0.0) -> torch.Tensor:
        """A reparameterized sample mu + noise, clipped (straight-through) to [-1, 1].

        noise_std defaults to the actor's fixed std; noise_clip > 0 bounds |noise| (TD3 target
        policy smoothing)."""
        mean = self(x, reference)
        std = self.std if noise_std is None else noise_std
        if std == 0.0:
            return mean
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype) * std
        if noise_clip > 0.0:
            noise = noise.clamp(-noise_clip, noise_clip)
        return clip_straight_through(mean + noise)


class QNetwork(nn.Module):
    """Q(x, a_1:C) -> (B,)."""

    def __init__(self, state_dim: int, action_dim: int, chunk: int, hidden_dims: tuple[int, ...],
                 state_norm: str = "standardize", hidden_layer_norm: bool = False):
        super().__init__()
        self.state_norm = state_norm_module(state_norm, state_dim)
        self.net = mlp(state_dim + chunk * action_dim, hidden_dims, 1, hidden_layer_norm)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = self.state_norm(x)
        return self.net(torch.cat([h, action.flatten(1).to(h.dtype)], dim=-1)).squeeze(-1)


class TwinCritic(nn.Module):
    """Two independent Q networks (TD3's clipped double Q)."""

    def __init__(self, *args, **kwargs):
        super().__init__()
        self.q1 = QNetwork(*args, **kwargs)
        self.q2 = QNetwork(*args, **kwargs)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(x, action), self.q2(x, action)
