"""The RL token (paper Sec. IV-A, Eq. 1-2): a compact readout of the VLA's embeddings for RL.

Encoder (Eq. 1):  z_rl = g_phi([z_1..z_M, e_rl])_{M+1}
    a learned <rl> embedding is appended to the (stop-gradient) VLA tokens, a small bidirectional
    transformer runs over them, and its output at the appended position is the RL token
    (optionally projected to `token_dim`).
Decoder (Eq. 2):  L_ro = mean_i || h(d([z_rl, sg(z_1..z_{i-1})]))_i - sg(z_i) ||^2
    a causal transformer d with linear head h predicts z_i from z_rl and the teacher-forced
    previous tokens. We average over tokens i and feature dims (Eq. 2 up to the constant 1/(M d)).

"AR leak": with full teacher forcing a causal decoder can predict z_i from z_{i-1} and ignore z_rl.
Guard: context dropout -- during training each teacher-forced context token is zeroed (its
embedding set to 0 before the position embedding is added) with probability `context_dropout`
(default 0.9, a peer's working value), so most predictions must come from z_rl.

`diagnostics` measures whether z_rl carries information; its protocol is documented there.
The VLA never gets a gradient from L_ro: z is detached inside `loss`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import torch
import torch.nn as nn

from rlt.utils import config_from_dict
from rlt.vla.model import VLA, Block, VLAConfig


@dataclass
class RLTokenConfig:
    input_dim: int = 128  # d of the VLA embeddings z_i (= VLAConfig.d_model)
    num_tokens: int = 49  # M: VLA tokens fed in (default VLA without its 12 language tokens: 48 image + 1 proprio)
    drop_language: bool = True  # drop the VLA's language tokens from the input (paper: one fixed instruction per task)
    width: int = 128  # internal width of encoder and decoder
    token_dim: int = 128  # width of z_rl (a linear projection from `width` when they differ)
    enc_layers: int = 2  # encoder g_phi blocks (bidirectional)
    dec_layers: int = 2  # decoder d_phi blocks (causal)
    n_heads: int = 4  # attention heads (must divide width)
    mlp_ratio: int = 4  # MLP hidden = mlp_ratio * width
    dropout: float = 0.0  # attention/MLP dropout
    context_dropout: float = 0.9  # training: fraction of teacher-forced context tokens zeroed (anti AR-leak)

    def __post_init__(self):
        for name in ("input_dim", "num_tokens", "width", "token_dim", "enc_layers", "dec_layers", "n_heads", "mlp_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
                raise ValueError(f"RLTokenConfig.{name} must be a positive int, got {v!r}")
        if self.width % self.n_heads:
            raise ValueError(f"RLTokenConfig.n_heads must divide width={self.width}, got {self.n_heads}")
        if not isinstance(self.drop_language, bool):
            raise ValueError(f"RLTokenConfig.drop_language must be a bool, got {self.drop_language!r}")
        if not (isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"RLTokenConfig.dropout must be in [0, 1), got {self.dropout!r}")
        if not (isinstance(self.context_dropout, (int, float)) and 0.0 <= self.context_dropout <= 1.0):
            raise ValueError(f"RLTokenConfig.context_dropout must be in [0, 1], got {self.context_dropout!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RLTokenConfig":
        """From params; an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)

    @classmethod
    def for_vla(cls, vla_config: VLAConfig, **overrides) -> "RLTokenConfig":
        """input_dim and num_tokens derived from the VLA's layout; other fields from `overrides`."""
        drop = overrides.get("drop_language", True)
        m = vla_config.num_tokens - (vla_config.max_lang_tokens if drop else 0)
        return cls.from_dict({"input_dim": vla_config.d_model, "num_tokens": m, **overrides})


class RLToken(nn.Module):
    """Encoder-decoder bottleneck over VLA embeddings; `forward(z) -> z_rl`."""

    def __init__(self, config: RLTokenConfig):
        super().__init__()
        self.config = c = config
        w = c.width
        # encoder g_phi
        self.enc_in = nn.Linear(c.input_dim, w)
        self.enc_pos = nn.Parameter(torch.randn(c.num_tokens + 1, w) * 0.02)
        self.rl_embedding = nn.Parameter(torch.randn(w) * 0.02)  # e_phi(<rl>)
        self.encoder = nn.ModuleList(Block(w, c.n_heads, c.mlp_ratio, c.dropout) for _ in range(c.enc_layers))
        self.enc_ln = nn.LayerNorm(w)
        self.token_proj = nn.Linear(w, c.token_dim) if c.token_dim != w else nn.Identity()
        # decoder d_phi and head h_phi
        self.dec_token_in = nn.Linear(c.token_dim, w)
        self.dec_ctx_in = nn.Linear(c.input_dim, w)
        self.dec_pos = nn.Parameter(torch.randn(c.num_tokens, w) * 0.02)
        self.decoder = nn.ModuleList(Block(w, c.n_heads, c.mlp_ratio, c.dropout, causal=True) for _ in range(c.dec_layers))
        self.dec_ln = nn.LayerNorm(w)
        self.head = nn.Linear(w, c.input_dim)

    def _check(self, z: torch.Tensor) -> None:
        c = self.config
        if z.ndim != 3 or z.shape[1:] != (c.num_tokens, c.input_dim):
            raise ValueError(f"RLToken expects z of shape (B, {c.num_tokens}, {c.input_dim}), got {tuple(z.shape)}")

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Eq. 1: z_rl (B, token_dim) from VLA tokens z (B, M, input_dim)."""
        self._check(z)
        B = z.shape[0]
        h = torch.cat([self.enc_in(z), self.rl_embedding.expand(B, 1, -1)], dim=1) + self.enc_pos
        for blk in self.encoder:
            h = blk(h)
        return self.token_proj(self.enc_ln(h[:, -1]))

    def decode(self, z_rl: torch.Tensor, z: torch.Tensor, context_keep: torch.Tensor | None = None) -> torch.Tensor:
        """Predictions of z_1..z_M from [z_rl, z_1..z_{M-1}]; `context_keep` (B, M-1) zeroes context tokens."""
        ctx = self.dec_ctx_in(z[:, :-1])
        if context_keep is not None:
            ctx = ctx * context_keep[..., None].to(ctx.dtype)
        h = torch.cat([self.dec_token_in(z_rl)[:, None], ctx], dim=1) + self.dec_pos
        for blk in self.decoder:
            h = blk(h)
        return self.head(self.dec_ln(h))

    def _keep_mask(self, B: int, p: float, generator: torch.Generator | None = None, device=None) -> torch.Tensor | None:
        if p <= 0.0:
            return None
        M = self.config.num_tokens
        if p >= 1.0:
            return torch.zeros(B, M - 1, dtype=torch.bool, device=device)
        r = torch.rand(B, M - 1, generator=generator, device=generator.device if generator is not None else device)
        return (r >= p).to(device)

    def loss(self, z: torch.Tensor, context_dropout: float | None = None) -> torch.Tensor:
        """L_ro (Eq. 2) on VLA tokens z; z is detached (no gradient reaches the VLA)."""
        z = z.detach()
        self._check(z)
        p = self.config.context_dropout if context_dropout is None else context_dropout
        keep = self._keep_mask(z.shape[0], p, device=z.device) if self.training else None
        pred = self.decode(self(z), z, keep)
        return ((pred - z) ** 2).mean()

    @torch.no_grad()
    def diagnostics(self, z: torch.Tensor, seed: int = 0) -> dict[str, float]:
        """Does z_rl carry information? Reconstruction MSE of z with three tokens fed to the decoder:
            true:     z_rl of the sample itself,
            zero:     a zero vector,
            shuffled: the z_rl of another sample of the batch (batch rolled by one),
        each under three context protocols, the SAME context for all three tokens:
            "no_ctx":    every teacher-forced context token zeroed (p=1): the decoder sees only the
                         token and positions, so any gap is information carried by z_rl (primary);
            "train_ctx": context zeroed with the training rate `context_dropout`, one fixed mask
                         (seeded by `seed`) shared by the three variants;
            "full_ctx":  plain teacher forcing (p=0); a small gap here but a large one under no_ctx is
                         the AR-leak signature (the decoder can copy the context instead).
        Keys "<protocol>/loss_{true,zero,shuffled}" and "<protocol>/gap_{zero,shuffled}" (= loss - loss_true).
        Runs in eval mode; needs a batch of at least 2. Restores the training flag.
        """
        if z.shape[0] < 2:
            raise ValueError("diagnostics needs a batch of at least 2 (for the shuffled token)")
        was_training = self.training
        self.eval()
        z = z.detach()
        self._check(z)
        B = z.shape[0]
        z_rl = self(z)
        tokens = {"true": z_rl, "zero": torch.zeros_like(z_rl), "shuffled": z_rl.roll(1, dims=0)}
        gen = torch.Generator(device="cpu").manual_seed(seed)
        protocols = {"no_ctx": self._keep_mask(B, 1.0, device=z.device),
                     "train_ctx": self._keep_mask(B, self.config.context_dropout, gen, device=z.device),
                     "full_ctx": None}
        out = {}
        for pname, keep in protocols.items():
            for tname, tok in tokens.items():
                out[f"{pname}/loss_{tname}"] = float(((self.decode(tok, z, keep) - z) ** 2).mean())
            for tname in ("zero", "shuffled"):
                out[f"{pname}/gap_{tname}"] = out[f"{pname}/loss_{tname}"] - out[f"{pname}/loss_true"]
        self.train(was_training)
        return out


def rl_token_inputs(vla: VLA, z: torch.Tensor, config: RLTokenConfig) -> torch.Tensor:
    """The VLA tokens the RL token reads: z without the language tokens if `config.drop_language`."""
    idx = vla.token_indices(drop_language=config.drop_language).to(z.device)
    if len(idx) != config.num_tokens:
        raise ValueError(f"RLTokenConfig.num_tokens={config.num_tokens} but the VLA gives {len(idx)} tokens "
                         f"(drop_language={config.drop_language}); use RLTokenConfig.for_vla")
    return z.index_select(1, idx)


@torch.no_grad()
def rl_state_token(vla: VLA, rl_token: RLToken, batch) -> torch.Tensor:
    """z_rl (B, token_dim) for an observation batch: VLA backbone -> (drop language) -> RL token."""
    return rl_token(rl_token_inputs(vla, vla.embed(batch), rl_token.config))
