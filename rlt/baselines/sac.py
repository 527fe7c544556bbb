"""`SACAgent`: single-step soft actor-critic, RLPD-style, for the HIL-SERL and PLD baselines.

    actor:   tanh-Gaussian  u = tanh(mu(s) + sigma(s) * eps),  log pi(u|s) with the tanh correction
    critic:  an ensemble of `num_critics` Q networks (LayerNorm after every hidden layer, RLPD),
             target  y = r + gamma (1 - terminal) [min_{i in K} Q'_i(s', a') - alpha_b log pi(a'|s')],
             a' ~ pi(s'), K a random subset of `num_min_critics` members (RLPD; all members = clipped
             double Q), alpha_b = alpha if `backup_entropy` else 0 (SERL/HIL-SERL back up no entropy)
    actor:   L_pi = mean[alpha log pi(a|s) - mean_i Q_i(s, a)]     (RLPD: ensemble mean)
    alpha:   L_alpha = mean[alpha * (-log pi(a|s) - target_entropy)]  (automatic temperature)

One `update(batch)` is one critic update; every `critic_updates_per_actor_update`-th one also
updates the actor and the temperature (RLPD's UTD: G critic updates per actor update); the
target critics follow by Polyak averaging after every critic update. The high update-to-data
ratio itself is the caller's loop (`utd_ratio` of HILSERLConfig / PLDConfig).

Residual mode (PLD): the actor reads (x, a_base) and the executed action is
    a = clip(a_base + residual_scale * u, -1, 1)          (straight-through clip, as rlt.rl.networks)
and the critic scores the *executed* action, Q((x, a_base), a). Scoring the executed action
(not the residual) is what lets operator actions, which are no residual of anything, be stored
and learned from; a_base is part of the critic's state because the base policy's chunk (of
which a_base is the current step) decides what happens next. log pi is the density of u (the
residual's own entropy; the constant -d log(residual_scale) of the executed-action density is
added only where densities are compared across samplers, in the Cal-QL term).

Cal-QL (Nakamoto et al. 2023), the conservative regularizer for offline critic pretraining,
added to the critic loss when `cql_alpha > 0` (or passed to `update`):
    L_cql = cql_alpha * sum_i mean_s [ T logsumexp_j( q_ij / T ) - Q_i(s, a_data) ],
    q_ij over `cql_n_actions` actions of each kind, importance-weighted (CQL(H), as Cal-QL):
      uniform random a ~ U[-1, 1]^d:              Q_i(s, a) - log(0.5^d)
      policy a ~ pi(.|s) and a ~ pi(.|s'):        max(Q_i(s, a), G_mc(s)) - log pi(a|.)
    where G_mc is the Monte-Carlo return of the data (the Cal-QL lower bound: Q of policy
    actions is never pushed below the return the data actually got). `calql_bound=False` gives
    plain CQL.

State normalization (`state_norm`, default "standardize", as RLTConfig.state_norm): the state
part x of every network input (not a_base, not the action: both are in [-1, 1]) goes through
rlt.rl.networks' per-feature StateStandardizer, (x - mean) / std, with statistics that
`fit_state_normalization` sets once from the data available before learning starts (HIL-SERL:
the demos; PLD: the base rollouts of the Cal-QL pretraining), frozen for the run and saved as
buffers of the networks. The old default, one per-sample LayerNorm over the whole x
(`layer_norm`), removed each sample's mean and scale across features: the 28 proprio features
shared one scale with the image or token features (issue 19, point 5).

NaN guard: a non-finite loss or gradient norm raises FloatingPointError naming the network
and the quantity before any weight changes.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rlt.config import check_ints
from rlt.rl.agent import check_finite, guarded_step
from rlt.rl.networks import STATE_NORMS, StandardizedState, clip_straight_through, mlp, state_norm_module


@dataclass
class SACConfig:
    # --- sizes -------------------------------------------------------------------------------
    state_dim: int = 256  # width of the RL state x; set by the run from its state encoder
    action_dim: int = 14  # per control step: 2 arms x (3 translation + 3 rotation + 1 gripper)

    # --- residual mode (PLD) ------------------------------------------------------------------
    residual: bool = False  # actor reads (x, a_base); executed a = clip(a_base + residual_scale * u)
    residual_scale: float = 0.1  # scale of the tanh residual u in [-1, 1] (residual mode only)

    # --- networks -----------------------------------------------------------------------------
    hidden_dims: tuple[int, ...] = (256, 256)  # actor and every critic (paper/RLT: 2x256)
    num_critics: int = 2  # ensemble size (RLPD uses 10 with num_min_critics=2)
    num_min_critics: int = 0  # target = min over a random subset of this many; 0 = all members
    critic_layer_norm: bool = True  # LayerNorm after each hidden Linear of the critics (RLPD)
    state_norm: str = "standardize"  # normalization of x at every network's input (image features,
    #   RL tokens and proprio have arbitrary scales; actions are already in [-1, 1]): "standardize" =
    #   per-feature (x - mean) / std fitted on the data before learning starts, frozen, checkpointed
    #   (RLT's); "layer_norm" = the old per-sample LayerNorm (no affine) over x, which erases the
    #   state's scale (issue 19); "none" = raw x
    log_std_min: float = -5.0  # actor log std is tanh-squashed into [log_std_min, log_std_max]
    log_std_max: float = 2.0

    # --- return / SAC ---------------------------------------------------------------------------
    gamma: float = 0.99  # per control step (50 Hz); RLT uses the same per-step gamma
    init_temperature: float = 0.01  # alpha at start (SERL/HIL-SERL 1e-2; RLPD 1.0, too large for a
    #   sparse 0/1 reward: it would take ~10^4 updates to shrink, more than a run does)
    target_entropy: float | None = None  # None = -action_dim / 2 (RLPD, SERL)
    backup_entropy: bool = False  # add -alpha log pi(a'|s') to the target (RLPD: True; SERL: False)
    # Bounds on the TD target, as RLTConfig's: the sparse return lies in [0, 1], so every method
    # here gets the same guard against a runaway critic (widen them with backup_entropy: the
    # entropy bonus is not in that range); -inf/inf = unbounded.
    target_min: float = 0.0
    target_max: float = 1.0

    # --- optimisation -------------------------------------------------------------------------
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    temp_lr: float = 3e-4
    tau: float = 0.005  # Polyak rate of the target critics, after every critic update
    batch_size: int = 256
    critic_updates_per_actor_update: int = 1  # RLPD: G (its UTD) critic updates per actor update
    grad_clip: float = 10.0  # global grad-norm clip per network (as RLTConfig)

    # --- Cal-QL (offline critic pretraining) ----------------------------------------------------
    cql_alpha: float = 0.0  # weight of the conservative term; 0 = plain SAC (update() may override)
    cql_n_actions: int = 4  # sampled actions of each kind (random, pi(s), pi(s')) per state
    #   (Cal-QL: 10; each one is a critic forward of the whole batch, 4 keeps an update ~3x SAC's)
    cql_temperature: float = 1.0  # T of the logsumexp
    calql_bound: bool = True  # lower-bound Q of policy actions by the MC return (Cal-QL); False = CQL

    seed: int = 0

    def __post_init__(self):
        self.hidden_dims = tuple(int(h) for h in self.hidden_dims)
        check_ints(self, 1, "state_dim", "action_dim", "num_critics", "batch_size",
                   "critic_updates_per_actor_update", "cql_n_actions")
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            raise ValueError(f"SACConfig.hidden_dims must be a non-empty tuple of ints >= 1, got {self.hidden_dims!r}")
        if self.state_norm not in STATE_NORMS:
            raise ValueError(f"SACConfig.state_norm must be one of {STATE_NORMS}, got {self.state_norm!r}")
        if self.state_norm == "layer_norm" and self.state_dim < 2:
            raise ValueError("SACConfig.state_norm=layer_norm needs state_dim >= 2 (LayerNorm of one feature is 0)")
        if not 0 <= self.num_min_critics <= self.num_critics:
            raise ValueError(f"SACConfig.num_min_critics must be in [0, num_critics={self.num_critics}], "
                             f"got {self.num_min_critics!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"SACConfig.gamma must be in (0, 1], got {self.gamma!r}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"SACConfig.tau must be in (0, 1], got {self.tau!r}")
        for k in ("actor_lr", "critic_lr", "temp_lr", "grad_clip", "init_temperature", "cql_temperature"):
            if not getattr(self, k) > 0:
                raise ValueError(f"SACConfig.{k} must be > 0, got {getattr(self, k)!r}")
        for k in ("residual_scale", "cql_alpha"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"SACConfig.{k} must be >= 0, got {getattr(self, k)!r}")
        if not self.target_min < self.target_max:
            raise ValueError(f"SACConfig.target_min must be < target_max, got {self.target_min!r} >= {self.target_max!r}")
        if not self.log_std_min < self.log_std_max:
            raise ValueError(f"SACConfig.log_std_min must be < log_std_max, got {self.log_std_min!r} >= "
                             f"{self.log_std_max!r}")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ValueError(f"SACConfig.target_entropy must be finite or None, got {self.target_entropy!r}")

    @property
    def entropy_target(self) -> float:
        return -self.action_dim / 2 if self.target_entropy is None else float(self.target_entropy)

    @property
    def policy_input_dim(self) -> int:
        """Width of the actor's input (and the critic's state part): x, plus a_base in residual mode."""
        return self.state_dim + (self.action_dim if self.residual else 0)

    @classmethod
    def from_dict(cls, d: dict) -> "SACConfig":
        from rlt.utils import config_from_dict

        return config_from_dict(cls, d)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden_dims"] = list(self.hidden_dims)
        return d


# --- networks ---------------------------------------------------------------------------------


def input_norm(kind: str, dim: int) -> nn.Module:
    """x's input normalization: RLT's module (rlt.rl.networks.state_norm_module), except that
    "layer_norm" keeps SAC's old form exactly, without an affine (one before a Linear is absorbed
    by it, and the ensemble's members would share it)."""
    if kind == "layer_norm":
        return nn.LayerNorm(dim, elementwise_affine=False)
    return state_norm_module(kind, dim)


class TanhGaussianActor(nn.Module):
    """pi(u | x[, a_base]) = tanh(N(mu, sigma^2)); the input normalization acts on x only (a_base
    is in [-1, 1])."""

    def __init__(self, state_dim: int, extra_dim: int, action_dim: int, hidden_dims: tuple[int, ...],
                 state_norm: str, log_std_min: float, log_std_max: float):
        super().__init__()
        self.action_dim, self.log_std_min, self.log_std_max = action_dim, log_std_min, log_std_max
        self.norm = input_norm(state_norm, state_dim)
        self.net = mlp(state_dim + extra_dim, hidden_dims, 2 * action_dim)

    def zero_mean_head(self) -> None:
        """Mean of the pre-tanh Gaussian starts at exactly 0 (PLD: the residual starts at nothing)."""
        last = self.net[-1]
        with torch.no_grad():
            last.weight[: self.action_dim].zero_()
            last.bias[: self.action_dim].zero_()

    def forward(self, x: torch.Tensor, extra: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.norm(x)
        if extra is not None:
            h = torch.cat([h, extra], dim=-1)
        mean, raw = self.net(h).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def sample(self, x, extra, generator: torch.Generator, n: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterized (u, log pi(u)); u in (-1, 1), shape (B, A) or (B, n, A) with `n` samples per state."""
        mean, log_std = self(x, extra)
        if n is not None:
            mean, log_std = mean[:, None].expand(-1, n, -1), log_std[:, None].expand(-1, n, -1)
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        pre = mean + log_std.exp() * eps
        logp = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log |d tanh(pre)/d pre| = log(1 - tanh^2) = 2 (log 2 - pre - softplus(-2 pre)), stable form
        logp = logp - (2.0 * (math.log(2.0) - pre - F.softplus(-2.0 * pre))).sum(-1)
        return torch.tanh(pre), logp


class EnsembleCritic(nn.Module):
    """`n` independent Q networks evaluated in one batched pass.

    The first layer is split into a state part and an action part, so the state part is
    computed once per state even when many actions per state are scored (the Cal-QL term);
    this is the same function as one Linear over [state, action]. Hidden LayerNorms have
    per-member affine parameters; the input normalization (`input_norm`) is shared by the members.
    """

    def __init__(self, n: int, state_dim: int, action_dim: int, hidden_dims: tuple[int, ...],
                 layer_norm: bool, state_norm: str, norm_dim: int | None = None):
        super().__init__()
        self.n, self.layer_norm = n, layer_norm
        # only the first `norm_dim` state entries (x) are normalized; a_base passes raw
        self.norm_dim = state_dim if norm_dim is None else norm_dim
        self.norm = input_norm(state_norm, self.norm_dim)
        dims = [state_dim + action_dim, *hidden_dims]
        h0 = hidden_dims[0]
        self.w_state = nn.Parameter(torch.empty(n, state_dim, h0))
        self.w_action = nn.Parameter(torch.empty(n, action_dim, h0))
        self.biases = nn.ParameterList([nn.Parameter(torch.empty(n, h)) for h in hidden_dims])
        self.weights = nn.ParameterList([nn.Parameter(torch.empty(n, dims[i], dims[i + 1]))
                                         for i in range(1, len(hidden_dims))])
        self.ln_gain = nn.ParameterList([nn.Parameter(torch.ones(n, h)) for h in hidden_dims])
        self.ln_bias = nn.ParameterList([nn.Parameter(torch.zeros(n, h)) for h in hidden_dims])
        self.w_out = nn.Parameter(torch.empty(n, hidden_dims[-1], 1))
        self.b_out = nn.Parameter(torch.empty(n, 1))
        # nn.Linear's default init, member by member: U(-1/sqrt(fan_in), 1/sqrt(fan_in))
        fan_ins = [dims[0], *hidden_dims[:-1]]
        with torch.no_grad():
            bound = 1.0 / math.sqrt(dims[0])
            self.w_state.uniform_(-bound, bound)
            self.w_action.uniform_(-bound, bound)
            for b, fi in zip(self.biases, fan_ins):
                b.uniform_(-1.0 / math.sqrt(fi), 1.0 / math.sqrt(fi))
            for w, fi in zip(self.weights, fan_ins[1:]):
                w.uniform_(-1.0 / math.sqrt(fi), 1.0 / math.sqrt(fi))
            bound = 1.0 / math.sqrt(hidden_dims[-1])
            self.w_out.uniform_(-bound, bound)
            self.b_out.uniform_(-bound, bound)

    def _hidden(self, z: torch.Tensor, i: int) -> torch.Tensor:
        if self.layer_norm:
            z = F.layer_norm(z, z.shape[-1:]) * self.ln_gain[i][:, None] + self.ln_bias[i][:, None]
        return torch.relu(z)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """s (B, S); a (B, A) -> Q (n, B), or a (B, K, A) -> Q (n, B, K)."""
        single = a.dim() == 2
        a3 = a[:, None] if single else a
        B, K, A = a3.shape
        if not isinstance(self.norm, nn.Identity):
            s = torch.cat([self.norm(s[:, : self.norm_dim]), s[:, self.norm_dim:]], dim=-1)
        # one GEMM over all members' first layers: (B, S) @ (S, n*H)
        H = self.w_state.shape[-1]
        hs = (s @ self.w_state.transpose(0, 1).reshape(-1, self.n * H)).view(B, self.n, H).transpose(0, 1)
        hs = hs + self.biases[0][:, None]  # (n, B, H)
        ha = (a3.reshape(B * K, A) @ self.w_action.transpose(0, 1).reshape(A, self.n * H))
        ha = ha.view(B, K, self.n, H).permute(2, 0, 1, 3)  # (n, B, K, H)
        z = self._hidden((ha + hs[:, :, None]).reshape(self.n, B * K, -1), 0)
        for i, w in enumerate(self.weights, start=1):
            z = self._hidden(torch.baddbmm(self.biases[i][:, None], z, w), i)
        q = torch.baddbmm(self.b_out[:, None], z, self.w_out).view(self.n, B, K)
        return q[..., 0] if single else q


# --- the agent ----------------------------------------------------------------------------------


class SACAgent(StandardizedState):
    def __init__(self, cfg: SACConfig):
        self.cfg = cfg
        extra = cfg.action_dim if cfg.residual else 0
        with torch.random.fork_rng(devices=[]):  # the seed alone fixes the initial weights
            torch.manual_seed(cfg.seed)
            self.actor = TanhGaussianActor(cfg.state_dim, extra, cfg.action_dim, cfg.hidden_dims,
                                           cfg.state_norm, cfg.log_std_min, cfg.log_std_max)
            self.critic = EnsembleCritic(cfg.num_critics, cfg.policy_input_dim, cfg.action_dim, cfg.hidden_dims,
                                         cfg.critic_layer_norm, cfg.state_norm, norm_dim=cfg.state_dim)
        if cfg.residual:
            self.actor.zero_mean_head()
        self.critic_target = EnsembleCritic(cfg.num_critics, cfg.policy_input_dim, cfg.action_dim, cfg.hidden_dims,
                                            cfg.critic_layer_norm, cfg.state_norm, norm_dim=cfg.state_dim)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.init_temperature), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.temp_opt = torch.optim.Adam([self.log_alpha], lr=cfg.temp_lr)
        # separate streams: acting must not shift the learner's noise, and vice versa
        self.update_gen = torch.Generator().manual_seed(cfg.seed + 1)
        self.act_gen = torch.Generator().manual_seed(cfg.seed + 2)
        self.num_critic_updates = 0
        self.num_actor_updates = 0

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    # --- policy -------------------------------------------------------------------------------

    def _policy_in(self, x: torch.Tensor, base: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        if self.cfg.residual:
            if base is None:
                raise ValueError("SACAgent in residual mode needs the base action")
            return x, base
        return x, None

    def _critic_state(self, x: torch.Tensor, base: torch.Tensor | None) -> torch.Tensor:
        return torch.cat([x, base], dim=-1) if self.cfg.residual else x

    def _executed(self, u: torch.Tensor, base: torch.Tensor | None, straight_through: bool = False) -> torch.Tensor:
        """Env action from the actor's u: u itself, or clip(a_base + scale * u) in residual mode
        (the exact clip, or its straight-through version where the actor needs a gradient)."""
        if not self.cfg.residual:
            return u
        if u.dim() == 3:
            base = base[:, None]
        a = base + self.cfg.residual_scale * u
        return clip_straight_through(a) if straight_through else a.clamp(-1.0, 1.0)

    def _exec_log_density_offset(self) -> float:
        """log pi_exec(a) = log pi(u) + this (the change of variables a = base + scale * u)."""
        if not self.cfg.residual:
            return 0.0
        return -self.cfg.action_dim * math.log(max(self.cfg.residual_scale, 1e-6))

    @torch.no_grad()
    def act(self, x, base_action=None, deterministic: bool = False) -> np.ndarray:
        """Env action (action_dim,) in [-1, 1] for state x (and the base action in residual mode);
        batched (B, state_dim) gives (B, action_dim). deterministic=True: tanh of the mean."""
        x_t = torch.as_tensor(np.asarray(x, np.float32))
        single = x_t.dim() == 1
        b_t = None if base_action is None else torch.as_tensor(np.asarray(base_action, np.float32))
        if single:
            x_t = x_t[None]
            b_t = None if b_t is None else b_t[None]
        if x_t.shape[-1] != self.cfg.state_dim:
            raise ValueError(f"act: x must have {self.cfg.state_dim} features, got {x_t.shape[-1]}")
        inp, extra = self._policy_in(x_t, b_t)
        if deterministic:
            u = torch.tanh(self.actor(inp, extra)[0])
        else:
            u = self.actor.sample(inp, extra, self.act_gen)[0]
        a = self._executed(u, b_t).clamp(-1.0, 1.0).numpy()
        return a[0] if single else a

    @torch.no_grad()
    def q_values(self, x, action, base_action=None) -> np.ndarray:
        """Q_i(x, a) of every ensemble member, (num_critics, B) (diagnostics and tests)."""
        x_t = torch.as_tensor(np.asarray(x, np.float32))
        b_t = None if base_action is None else torch.as_tensor(np.asarray(base_action, np.float32))
        a_t = torch.as_tensor(np.asarray(action, np.float32))
        return self.critic(self._critic_state(x_t, b_t), a_t).numpy()

    # --- learning -----------------------------------------------------------------------------

    def update(self, batch: dict[str, torch.Tensor], cql_alpha: float | None = None,
               update_actor: bool = True) -> dict[str, float]:
        """One critic update (+ the Cal-QL term when cql_alpha > 0; default cfg.cql_alpha), an
        actor + temperature update every `critic_updates_per_actor_update` calls (unless
        `update_actor` is False: critic-only pretraining), then the Polyak step."""
        alpha_cql = self.cfg.cql_alpha if cql_alpha is None else float(cql_alpha)
        if not alpha_cql >= 0:
            raise ValueError(f"cql_alpha must be >= 0, got {cql_alpha!r}")
        if not self.state_normalization_fitted:
            # An owner with no data before learning starts (no demos, no base rollouts) gets the
            # statistics from its first batch, the data learning starts on (RLTAgent does the same).
            self.fit_state_normalization(torch.cat([batch["x"], batch["next_x"][batch["terminal"] == 0]]))
        info = self._update_critic(batch, alpha_cql)
        self.num_critic_updates += 1
        if update_actor and self.num_critic_updates % self.cfg.critic_updates_per_actor_update == 0:
            info.update(self._update_actor(batch))
            self.num_actor_updates += 1
        self._polyak()
        info["num_critic_updates"] = self.num_critic_updates
        info["num_actor_updates"] = self.num_actor_updates
        return info

    def _min_target(self, q: torch.Tensor) -> torch.Tensor:
        k = self.cfg.num_min_critics
        if k and k < self.cfg.num_critics:
            idx = torch.randperm(self.cfg.num_critics, generator=self.update_gen)[:k]
            q = q[idx]
        return q.min(dim=0).values

    def _update_critic(self, b: dict[str, torch.Tensor], alpha_cql: float) -> dict[str, float]:
        cfg = self.cfg
        base, next_base = b.get("base_action"), b.get("next_base_action")
        s, s_next = self._critic_state(b["x"], base), self._critic_state(b["next_x"], next_base)
        with torch.no_grad():
            u_next, logp_next = self.actor.sample(*self._policy_in(b["next_x"], next_base), self.update_gen)
            q_next = self._min_target(self.critic_target(s_next, self._executed(u_next, next_base)))
            if cfg.backup_entropy:
                q_next = q_next - self.alpha * logp_next
            target = (b["reward"] + cfg.gamma * (1.0 - b["terminal"]) * q_next).clamp(cfg.target_min, cfg.target_max)
        q = self.critic(s, b["action"])  # (n, B)
        td = (q - target).pow(2).mean(dim=1).sum()
        info = {"critic/td_loss": td.item(), "critic/q": q.mean().item(), "critic/target": target.mean().item()}
        loss = td
        if alpha_cql > 0:
            cql, cinfo = self._cql_term(b, s, q)
            loss = loss + alpha_cql * cql
            info.update(cinfo)
        info["critic/loss"] = loss.item()
        info["critic/grad_norm"] = self._step("critic", loss, self.critic, self.critic_opt).item()
        return info

    def _cql_term(self, b, s, q_data) -> tuple[torch.Tensor, dict[str, float]]:
        """sum_i mean_s [T lse_j(q_ij / T) - Q_i(s, a_data)] with Cal-QL's MC lower bound."""
        cfg, n = self.cfg, self.cfg.cql_n_actions
        base, next_base = b.get("base_action"), b.get("next_base_action")
        B, A = b["action"].shape
        with torch.no_grad():
            u_cur, logp_cur = self.actor.sample(*self._policy_in(b["x"], base), self.update_gen, n=n)
            u_nxt, logp_nxt = self.actor.sample(*self._policy_in(b["next_x"], next_base), self.update_gen, n=n)
            a_cur, a_nxt = self._executed(u_cur, base), self._executed(u_nxt, next_base)
            a_rand = torch.rand((B, n, A), generator=self.update_gen) * 2.0 - 1.0
            off = self._exec_log_density_offset()
            logp_cur, logp_nxt = logp_cur + off, logp_nxt + off
        q_all = self.critic(s, torch.cat([a_rand, a_cur, a_nxt], dim=1))  # (n_critics, B, 3n)
        q_rand, q_cur, q_nxt = q_all.split(n, dim=-1)
        if cfg.calql_bound:
            mc = b["mc_return"][None, :, None]
            q_cur, q_nxt = torch.maximum(q_cur, mc), torch.maximum(q_nxt, mc)
        log_unif = A * math.log(0.5)
        cat = torch.cat([q_rand - log_unif, q_cur - logp_cur[None], q_nxt - logp_nxt[None]], dim=-1)
        T = cfg.cql_temperature
        lse = T * torch.logsumexp(cat / T, dim=-1)  # (n_critics, B)
        gap = (lse - q_data).mean(dim=1)  # per member
        return gap.sum(), {"cql/gap": gap.mean().item(), "cql/q_random": q_rand.mean().item(),
                           "cql/q_policy": q_cur.mean().item()}

    def _update_actor(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        base = b.get("base_action")
        u, logp = self.actor.sample(*self._policy_in(b["x"], base), self.update_gen)
        s = self._critic_state(b["x"], base)
        for p in self.critic.parameters():  # actor loss: gradients to the actions only
            p.requires_grad_(False)
        try:
            q = self.critic(s, self._executed(u, base, straight_through=True)).mean(dim=0)
        finally:
            for p in self.critic.parameters():
                p.requires_grad_(True)
        alpha = self.log_alpha.exp().detach()
        loss = (alpha * logp - q).mean()
        grad_norm = self._step("actor", loss, self.actor, self.actor_opt)
        # temperature: raise alpha when the entropy -log pi is below target, lower it when above
        temp_loss = (self.log_alpha.exp() * (-logp.detach() - self.cfg.entropy_target)).mean()
        check_finite("SACAgent", "temperature loss", temp_loss, self.num_critic_updates)
        self.temp_opt.zero_grad(set_to_none=True)
        temp_loss.backward()
        self.temp_opt.step()
        return {"actor/loss": loss.item(), "actor/q": q.mean().item(), "actor/entropy": -logp.mean().item(),
                "actor/grad_norm": grad_norm.item(), "alpha": self.alpha}

    def _step(self, name: str, loss: torch.Tensor, net: nn.Module, opt) -> torch.Tensor:
        return guarded_step("SACAgent", name, loss, net, opt, self.cfg.grad_clip, self.num_critic_updates)

    @torch.no_grad()
    def _polyak(self):
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.lerp_(p, self.cfg.tau)

    # --- checkpointing -----------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Networks, optimizers, temperature, RNG streams and counters (a bit-identical resume).
        A snapshot: later updates do not change it (optimizer states are live tensors otherwise)."""
        return copy.deepcopy({
                "config": self.cfg.to_dict(), "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "temp_opt": self.temp_opt.state_dict(), "update_gen": self.update_gen.get_state(),
                "act_gen": self.act_gen.get_state(), "num_critic_updates": self.num_critic_updates,
                "num_actor_updates": self.num_actor_updates})

    def load_state_dict(self, state: dict):
        saved, mine = state["config"], self.cfg.to_dict()
        diff = {k: (saved.get(k), v) for k, v in mine.items() if saved.get(k) != v}
        if diff:
            raise ValueError(f"SACAgent.load_state_dict: config mismatch (saved, this): {diff}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.temp_opt.load_state_dict(state["temp_opt"])
        self.update_gen.set_state(state["update_gen"])
        self.act_gen.set_state(state["act_gen"])
        self.num_critic_updates = int(state["num_critic_updates"])
        self.num_actor_updates = int(state["num_actor_updates"])
