"""A small vision-language-action model (VLA) standing in for pi0.6 (paper Sec. III).

Two parts, as in pi0-style VLAs:
  * backbone: image tokens (3 cameras), language-instruction tokens and one proprio token go
    through a transformer encoder; its final-layer outputs are the embeddings z_1..z_M that the
    RL token reads (Sec. IV-A, Eq. 1).
  * action expert: generates an action chunk of H=50 steps x 14 by flow matching, attending to
    the backbone tokens with cross-attention (keys/values of the backbone tokens are computed once
    per call and reused by every denoising step).

Flow-matching convention (pi0's): t=1 is pure noise, t=0 is data,
    x_t = t * noise + (1 - t) * action,     target velocity u = noise - action,
and sampling integrates dx/dt = v(x_t, t) with Euler from t=1 down to t=0 in `num_flow_steps`
equal steps (x <- x - v / N). Everything the expert sees or emits is in *normalized* action units
(per-dimension mean/std from the data); the `noise` argument of `sample_chunk` is the initial
standard-Gaussian x_1 in that normalized space (DSRL steers it). `sample_chunk` returns env units
(de-normalized, clipped to [-1, 1]).

Batch format (a dict; numpy arrays or torch tensors are both accepted):
    "images":      uint8  (B, 3, H, W, 3)  cameras in CAMERAS order (base, left_wrist, right_wrist)
    "proprio":     float32 (B, 28)         raw env proprio (normalized inside the model)
    "instruction": list[str] of length B
  for training (`vla_loss`) also
    "actions":     float32 (B, 50, 14)     a_t..a_{t+49} in env units, padded past the episode end
    "action_mask": bool    (B, 50)         True where the step is real (padding is excluded from the loss)

Token layout of z (B, M, d): [image tokens (camera-major), language tokens (padded to
max_lang_tokens), proprio token]; see `VLA.token_slices` and `VLA.token_indices`.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from functools import lru_cache
import hashlib
from typing import Any, Mapping

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from rlt.utils import config_from_dict, default_device

# Env conventions (mirrors rlt/envs/base.py; tests assert they agree).
CAMERAS = ("base", "left_wrist", "right_wrist")
ACTION_DIM = 14
PROPRIO_DIM = 28
ROTATION_DIMS = (3, 4, 5, 10, 11, 12)  # per arm: 3 translation, 3 rotation, 1 gripper
GOAL_DIM = 12  # the auxiliary pretraining target: per arm, the operator's commanded pose offset (3 + 3)
# Goal offsets in training units: positions in cm, rotations in 0.1 rad, clipped: far goals saturate
# (the head must be exact near contact, not about a part 20 cm away).
GOAL_SCALE = (100.0,) * 3 + (10.0,) * 3
GOAL_CLIP = 5.0
MIN_STD = 1e-2  # floor for normalization std: constant dims (e.g. a fixed quaternion) must not blow up


@dataclass
class VLAConfig:
    # --- inputs ---
    image_size: int = 64  # square camera images (pixels); must be divisible by 4 * patch_size
    proprio_dim: int = PROPRIO_DIM  # proprio vector width (env: 28)
    action_dim: int = ACTION_DIM  # per-step action width (env: 14)
    chunk_size: int = 50  # H: actions per chunk (1 s at 50 Hz, as pi0.6)
    # --- vision stem (shared by the 3 cameras) ---
    stem_channels: int = 32  # output channels of the 2nd stride-2 conv (the 1st has half; image -> image/4)
    patch_size: int = 4  # patch side on the image/4 feature map; tokens/camera = (image_size/(4*patch_size))^2
    # --- language ---
    vocab_size: int = 1024  # hashing word tokenizer buckets (id 0 is padding)
    max_lang_tokens: int = 12  # instruction words kept (padded/truncated to this)
    # --- backbone transformer ---
    d_model: int = 128  # token width d of z_1..z_M
    n_layers: int = 4  # encoder blocks
    n_heads: int = 4  # attention heads (must divide d_model)
    mlp_ratio: int = 4  # MLP hidden = mlp_ratio * width
    dropout: float = 0.0  # dropout in attention/MLP (0 keeps train/eval identical)
    # Training-time probability of replacing a sample's proprio token by a learned "no proprio" token.
    # At the reset the hand's absolute yaw correlates with the rotation the plug needs (the reset draws
    # the plug's yaw around the port's), so a VLA can fit the rotation from proprio alone and never
    # read the port's yaw in the images (causal confusion). Hiding proprio did not make the single-task
    # Ethernet VLA read it either (docs/findings.md, issue 18, 2026-12-20): off by default, kept for
    # the measurement. 1 = never proprio, in training and at inference (an image-only VLA); 0 adds no
    # parameters, so checkpoints without the option load unchanged.
    proprio_dropout: float = 0.0
    # Condition the action expert on the goal head's prediction (the operator's goal offsets, read
    # from z; stop-gradient) besides z itself: the expert gets the pose the hand should go to as 12
    # numbers, as a state-based clone gets its geometry, instead of having to find that feature in z
    # through the flow loss, where the plug's rotation is a small part of the chunk. On its own it did
    # not help the single-task Ethernet VLA (its head read the port's yaw no better than proprio); after
    # perception pretraining (rlt.vla.perception), when the head reads it from the cameras, it did
    # (docs/findings.md, issue 18, 2026-12-20). Needs the goal head trained (TrainConfig.goal_weight > 0).
    # False adds no parameters.
    goal_conditioning: bool = False
    # --- action expert (flow matching) ---
    expert_d_model: int = 128  # expert token width
    expert_layers: int = 2  # expert blocks (self-attn over action tokens + cross-attn to z)
    expert_heads: int = 4  # expert attention heads (must divide expert_d_model)
    expert_steps_per_token: int = 5  # consecutive action steps packed into one expert token (divides chunk_size)
    num_flow_steps: int = 10  # default Euler steps in sample_chunk
    flow_t_sampling: str = "beta"  # training t: "beta" (pi0: 0.999*Beta(1.5,1)+0.001, favours noisy t) or "uniform"

    def __post_init__(self):
        def check(name, ok, what):
            if not ok:
                raise ValueError(f"VLAConfig.{name} {what}, got {getattr(self, name)!r}")

        for name in ("image_size", "proprio_dim", "action_dim", "chunk_size", "stem_channels", "patch_size",
                     "vocab_size", "max_lang_tokens", "d_model", "n_layers", "n_heads", "mlp_ratio",
                     "expert_d_model", "expert_layers", "expert_heads", "expert_steps_per_token", "num_flow_steps"):
            v = getattr(self, name)
            check(name, isinstance(v, int) and not isinstance(v, bool) and v > 0, "must be a positive int")
        check("image_size", self.image_size % (4 * self.patch_size) == 0, f"must be divisible by 4*patch_size={4 * self.patch_size}")
        check("stem_channels", self.stem_channels >= 2, "must be >= 2")
        check("vocab_size", self.vocab_size >= 2, "must be >= 2 (id 0 is padding)")
        check("n_heads", self.d_model % self.n_heads == 0, f"must divide d_model={self.d_model}")
        check("expert_heads", self.expert_d_model % self.expert_heads == 0,
              f"must divide expert_d_model={self.expert_d_model}")
        check("expert_steps_per_token", self.chunk_size % self.expert_steps_per_token == 0,
              f"must divide chunk_size={self.chunk_size}")
        check("dropout", isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0, "must be in [0, 1)")
        check("proprio_dropout", isinstance(self.proprio_dropout, (int, float)) and not isinstance(self.proprio_dropout, bool)
              and 0.0 <= self.proprio_dropout <= 1.0, "must be in [0, 1]")
        check("flow_t_sampling", self.flow_t_sampling in ("beta", "uniform"), "must be 'beta' or 'uniform'")
        check("goal_conditioning", isinstance(self.goal_conditioning, bool), "must be a bool")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "VLAConfig":
        """From params (e.g. params.yaml); an unknown key raises ValueError naming it."""
        return config_from_dict(cls, d)

    @property
    def tokens_per_camera(self) -> int:
        return (self.image_size // (4 * self.patch_size)) ** 2

    @property
    def num_tokens(self) -> int:
        """M: image + language + proprio tokens."""
        return len(CAMERAS) * self.tokens_per_camera + self.max_lang_tokens + 1


# ----------------------------------------------------------------------------------------------
# Language: a deterministic hashing word tokenizer (no vocab file).


@lru_cache(maxsize=4096)
def _word_id(word: str, vocab_size: int) -> int:
    # blake2b, not hash(): Python's str hash is salted per process.
    return 1 + int.from_bytes(hashlib.blake2b(word.encode(), digest_size=8).digest(), "little") % (vocab_size - 1)


def tokenize(instructions: list[str], vocab_size: int, max_len: int) -> torch.Tensor:
    """Lower-cased alphanumeric words -> hashed ids in [1, vocab_size), padded with 0 to max_len."""
    out = torch.zeros(len(instructions), max_len, dtype=torch.long)
    for b, s in enumerate(instructions):
        if not isinstance(s, str):
            raise TypeError(f"instruction {b} must be a str, got {type(s).__name__}")
        ids = [_word_id(w, vocab_size) for w in re.findall(r"[a-z0-9]+", s.lower())][:max_len]
        out[b, : len(ids)] = torch.tensor(ids, dtype=torch.long)
    return out


# ----------------------------------------------------------------------------------------------
# Transformer pieces (shared with rlt/rl_token).


class Attention(nn.Module):
    """Multi-head attention; keys/values may come from another sequence (cross-attention)."""

    def __init__(self, d: int, n_heads: int, dropout: float = 0.0, kv_dim: int | None = None):
        super().__init__()
        self.n_heads, self.dropout = n_heads, dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(kv_dim or d, 2 * d)
        self.proj = nn.Linear(d, d)

    def kv_of(self, src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, S, _ = src.shape
        k, v = self.kv(src).view(B, S, 2, self.n_heads, -1).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(self, x, kv=None, mask=None, causal: bool = False):
        B, T, D = x.shape
        k, v = self.kv_of(x) if kv is None else kv
        q = self.q(x).view(B, T, self.n_heads, -1).transpose(1, 2)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=causal,
                                           dropout_p=self.dropout if self.training else 0.0)
        return self.proj(y.transpose(1, 2).reshape(B, T, D))


class Block(nn.Module):
    """Pre-LayerNorm transformer block: self-attention, optional cross-attention, MLP."""

    def __init__(self, d: int, n_heads: int, mlp_ratio: int = 4, dropout: float = 0.0,
                 cross_dim: int | None = None, causal: bool = False):
        super().__init__()
        self.causal = causal
        self.ln1 = nn.LayerNorm(d)
        self.attn = Attention(d, n_heads, dropout)
        self.cross = None
        if cross_dim is not None:
            self.ln_x = nn.LayerNorm(d)
            self.cross = Attention(d, n_heads, dropout, kv_dim=cross_dim)
        self.ln2 = nn.LayerNorm(d)
        self.mlp = nn.Sequential(nn.Linear(d, mlp_ratio * d), nn.GELU(), nn.Linear(mlp_ratio * d, d), nn.Dropout(dropout))

    def forward(self, x, mask=None, mem_kv=None, mem_mask=None):
        x = x + self.attn(self.ln1(x), mask=mask, causal=self.causal)
        if self.cross is not None:
            x = x + self.cross(self.ln_x(x), kv=mem_kv, mask=mem_mask)
        return x + self.mlp(self.ln2(x))


def pool_tokens(z: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean of z over its valid tokens (padded language tokens excluded): (B, M, d) -> (B, d)."""
    w = valid.to(z.dtype)[..., None]
    return (z * w).sum(1) / w.sum(1)


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of flow time t in [0, 1] -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(torch.linspace(0.0, math.log(1000.0), half, device=t.device))
    ang = t[:, None].float() * freqs[None] * math.pi
    return torch.cat([ang.sin(), ang.cos()], dim=-1)


# ----------------------------------------------------------------------------------------------
# The VLA.


class Backbone(nn.Module):
    def __init__(self, c: VLAConfig):
        super().__init__()
        self.c = c
        d = c.d_model
        self.stem = nn.Sequential(
            nn.Conv2d(3, c.stem_channels // 2, 3, 2, 1), nn.GELU(),
            nn.Conv2d(c.stem_channels // 2, c.stem_channels, 3, 2, 1), nn.GELU(),
            nn.Conv2d(c.stem_channels, d, c.patch_size, c.patch_size),  # patchify
        )
        self.camera_emb = nn.Parameter(torch.randn(len(CAMERAS), 1, d) * 0.02)
        self.image_pos = nn.Parameter(torch.randn(c.tokens_per_camera, d) * 0.02)
        self.word_emb = nn.Embedding(c.vocab_size, d, padding_idx=0)
        self.lang_pos = nn.Parameter(torch.randn(c.max_lang_tokens, d) * 0.02)
        self.proprio_proj = nn.Linear(c.proprio_dim, d)
        if c.proprio_dropout > 0:
            self.no_proprio = nn.Parameter(torch.zeros(d))
        self.blocks = nn.ModuleList(Block(d, c.n_heads, c.mlp_ratio, c.dropout) for _ in range(c.n_layers))
        self.ln_f = nn.LayerNorm(d)
        # PyTorch's default conv init shrinks activations ~sqrt(3)x per layer, which left the image
        # signal far below the learned embeddings (the backbone learned to ignore images): use He init.
        for m in self.stem:
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu" if m is not self.stem[-1] else "linear")
                nn.init.zeros_(m.bias)

    def forward(self, images: torch.Tensor, proprio_n: torch.Tensor, tokens: torch.Tensor, valid: torch.Tensor):
        B, K = images.shape[:2]
        x = images.reshape(B * K, *images.shape[2:]).permute(0, 3, 1, 2).float() / 255.0 - 0.5
        img = self.stem(x).flatten(2).transpose(1, 2)  # (B*K, P, d)
        img = (img.view(B, K, -1, img.shape[-1]) + self.image_pos + self.camera_emb).flatten(1, 2)
        lang = self.word_emb(tokens) + self.lang_pos
        prop = self.proprio_proj(proprio_n)[:, None]
        p = self.c.proprio_dropout
        if p >= 1.0 or (p > 0 and self.training):
            hidden = self.no_proprio.to(prop.dtype).expand_as(prop)
            prop = hidden if p >= 1.0 else torch.where(torch.rand(B, 1, 1, device=prop.device) < p, hidden, prop)
        h = torch.cat([img, lang, prop], dim=1)
        mask = valid[:, None, None, :]  # padded language tokens are never attended to
        for blk in self.blocks:
            h = blk(h, mask=mask)
        return self.ln_f(h)


class ActionExpert(nn.Module):
    """Predicts the flow velocity of a (normalized) action chunk, cross-attending to z."""

    def __init__(self, c: VLAConfig):
        super().__init__()
        self.c = c
        de, g = c.expert_d_model, c.expert_steps_per_token
        self.n_tok = c.chunk_size // g
        self.in_proj = nn.Linear(g * c.action_dim, de)
        self.pos = nn.Parameter(torch.randn(self.n_tok, de) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(de, de), nn.SiLU(), nn.Linear(de, de))
        # A pooled summary of z added to every action token (DiT-style global conditioning) besides
        # cross-attention: without it the expert learned to ignore the images in short CPU runs.
        self.cond = nn.Linear(c.d_model, de)
        if c.goal_conditioning:
            self.goal_in = nn.Linear(GOAL_DIM, de)
        self.blocks = nn.ModuleList(
            Block(de, c.expert_heads, c.mlp_ratio, c.dropout, cross_dim=c.d_model) for _ in range(c.expert_layers)
        )
        self.ln_f = nn.LayerNorm(de)
        self.out = nn.Linear(de, g * c.action_dim)

    def memory(self, z: torch.Tensor, valid: torch.Tensor, goal: torch.Tensor | None = None) -> dict:
        """Everything the expert needs from z (computed once per chunk): per-block cross-attention
        keys/values, the attention mask and the global conditioning (pooled z, plus the predicted
        goal offsets `goal` (B, GOAL_DIM) in training units with `goal_conditioning`)."""
        cond = self.cond(pool_tokens(z, valid))
        if self.c.goal_conditioning:
            cond = cond + self.goal_in(goal)
        return {"kv": [blk.cross.kv_of(z) for blk in self.blocks], "mask": valid[:, None, None, :], "cond": cond}

    def forward(self, x_t, t, memory):
        B = x_t.shape[0]
        h = self.in_proj(x_t.reshape(B, self.n_tok, -1)) + self.pos
        h = h + (self.time_mlp(timestep_embedding(t, h.shape[-1])) + memory["cond"])[:, None]
        mem_mask = memory["mask"]
        for blk, kv in zip(self.blocks, memory["kv"]):
            h = blk(h, mem_kv=kv, mem_mask=mem_mask)
        return self.out(self.ln_f(h)).reshape(B, self.c.chunk_size, self.c.action_dim)


class VLA(nn.Module):
    """Backbone + flow-matching action expert. See the module docstring for the batch format."""

    def __init__(self, config: VLAConfig):
        super().__init__()
        self.config = config
        self.backbone = Backbone(config)
        self.expert = ActionExpert(config)
        # Auxiliary head (pretraining only; never used to act): the operator's goal offsets from the
        # mean of z, so the backbone is pushed to encode where each hand should go. On its own it did
        # not make the base succeed on Ethernet (docs/findings.md, issue 18); off unless goal_weight > 0.
        self.goal_head = nn.Sequential(nn.Linear(config.d_model, 256), nn.GELU(), nn.Linear(256, GOAL_DIM))
        self.register_buffer("goal_scale", torch.tensor(GOAL_SCALE * 2))
        # Normalization stats: buffers, so they are saved with the weights and hashed with them.
        self.register_buffer("proprio_mean", torch.zeros(config.proprio_dim))
        self.register_buffer("proprio_std", torch.ones(config.proprio_dim))
        self.register_buffer("action_mean", torch.zeros(config.action_dim))
        self.register_buffer("action_std", torch.ones(config.action_dim))

    # --- layout -------------------------------------------------------------------------------
    @property
    def num_tokens(self) -> int:
        """M, the number of backbone tokens in z."""
        return self.config.num_tokens

    @property
    def token_slices(self) -> dict[str, slice]:
        n_img = len(CAMERAS) * self.config.tokens_per_camera
        n_lang = self.config.max_lang_tokens
        return {"image": slice(0, n_img), "language": slice(n_img, n_img + n_lang),
                "proprio": slice(n_img + n_lang, n_img + n_lang + 1)}

    def token_indices(self, drop_language: bool = True) -> torch.Tensor:
        """Positions of z fed to the RL token (the paper drops language: one fixed instruction per task)."""
        keep = torch.ones(self.num_tokens, dtype=torch.bool)
        if drop_language:
            keep[self.token_slices["language"]] = False
        return torch.nonzero(keep).squeeze(1)

    @property
    def device(self) -> torch.device:
        return self.proprio_mean.device

    # --- normalization ---------------------------------------------------------------------------
    @torch.no_grad()
    def set_normalization(self, proprio_mean, proprio_std, action_mean, action_std) -> None:
        """Set data statistics (env units); std is floored at MIN_STD."""
        for name, v in (("proprio_mean", proprio_mean), ("proprio_std", proprio_std),
                        ("action_mean", action_mean), ("action_std", action_std)):
            buf = getattr(self, name)
            v = torch.as_tensor(np.asarray(v), dtype=torch.float32)
            if v.shape != buf.shape or not torch.isfinite(v).all():
                raise ValueError(f"{name} must be finite with shape {tuple(buf.shape)}, got {tuple(v.shape)}")
            if name.endswith("std"):
                v = v.clamp_min(MIN_STD)
            buf.copy_(v)

    def normalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self.action_mean) / self.action_std

    def unnormalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        return a * self.action_std + self.action_mean

    # --- backbone --------------------------------------------------------------------------------
    def _inputs(self, batch):
        dev = self.device
        images = torch.as_tensor(batch["images"], device=dev)
        if images.dtype != torch.uint8 or images.ndim != 5 or images.shape[1] != len(CAMERAS) \
                or images.shape[-1] != 3 or images.shape[2] != self.config.image_size:
            raise ValueError(f"batch['images'] must be uint8 (B, {len(CAMERAS)}, {self.config.image_size}, "
                             f"{self.config.image_size}, 3), got {images.dtype} {tuple(images.shape)}")
        proprio = torch.as_tensor(batch["proprio"], dtype=torch.float32, device=dev)
        proprio_n = (proprio - self.proprio_mean) / self.proprio_std
        tokens = tokenize(list(batch["instruction"]), self.config.vocab_size, self.config.max_lang_tokens).to(dev)
        if not (images.shape[0] == proprio.shape[0] == tokens.shape[0]):
            raise ValueError("batch entries disagree on the batch size")
        valid = torch.ones(tokens.shape[0], self.num_tokens, dtype=torch.bool, device=dev)
        valid[:, self.token_slices["language"]] = tokens != 0
        return images, proprio_n, tokens, valid

    def _valid(self, batch) -> torch.Tensor:
        tokens = tokenize(list(batch["instruction"]), self.config.vocab_size, self.config.max_lang_tokens)
        valid = torch.ones(tokens.shape[0], self.num_tokens, dtype=torch.bool)
        valid[:, self.token_slices["language"]] = tokens != 0
        return valid.to(self.device)

    def embed(self, batch) -> torch.Tensor:
        """Final-layer backbone embeddings z_1..z_M, shape (B, M, d_model)."""
        images, proprio_n, tokens, valid = self._inputs(batch)
        return self.backbone(images, proprio_n, tokens, valid)

    # --- action expert ---------------------------------------------------------------------------
    def predict_goal(self, z: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """The goal head's goal offsets (B, GOAL_DIM) in training units (GOAL_SCALE), clipped to GOAL_CLIP."""
        return self.goal_head(pool_tokens(z, valid)).clamp(-GOAL_CLIP, GOAL_CLIP)

    def memory(self, z: torch.Tensor, valid: torch.Tensor) -> dict:
        """The action expert's memory of z (ActionExpert.memory); with `goal_conditioning` it holds
        the goal head's prediction too, stop-gradient: the flow loss must not move what the head
        reads, only the goal loss does."""
        goal = self.predict_goal(z, valid).detach() if self.config.goal_conditioning else None
        return self.expert.memory(z, valid, goal)

    def vla_loss(self, batch, z: torch.Tensor | None = None, noise: torch.Tensor | None = None,
                 t: torch.Tensor | None = None, flow_samples: int = 1,
                 dim_weights: torch.Tensor | None = None) -> torch.Tensor:
        """L_vla: flow-matching MSE on the valid steps of the chunk (normalized units).

        `z` reuses an already computed embedding (joint fine-tuning); `noise`/`t` fix the random
        draws (e.g. for a low-variance evaluation of the loss). `flow_samples` K > 1 draws K
        (noise, t) pairs per frame from one backbone pass: the expert is the small part of the
        cost, so K lowers the variance of the expert's gradient cheaply (K=4: +22 % per training
        step at the default sizes on one CPU thread); `noise`/`t` then have K*B rows, frame-major.
        `dim_weights` (action_dim,) weights each action dimension's squared error (a weighted mean
        over dimensions; None = the plain mean).
        """
        if z is None:
            z = self.embed(batch)
        valid = self._valid(batch)
        dev = self.device
        a = self.normalize_actions(torch.as_tensor(batch["actions"], dtype=torch.float32, device=dev))
        mask = torch.as_tensor(batch["action_mask"], device=dev).float()
        memory = self.memory(z, valid)
        if flow_samples > 1:  # repeat the expert's memory (not z): its keys/values are computed once
            rep = lambda x: x.repeat_interleave(flow_samples, 0)
            memory = {"kv": [(rep(k), rep(v)) for k, v in memory["kv"]], "mask": rep(memory["mask"]),
                      "cond": rep(memory["cond"])}
            a, mask = rep(a), rep(mask)
        B = a.shape[0]
        if noise is None:
            noise = torch.randn_like(a)
        if t is None:
            if self.config.flow_t_sampling == "beta":
                t = 0.999 * torch.distributions.Beta(1.5, 1.0).sample((B,)).to(dev) + 0.001
            else:
                t = torch.rand(B, device=dev)
        tt = t[:, None, None]
        x_t = tt * noise + (1 - tt) * a
        v = self.expert(x_t, t, memory)
        sq = (v - (noise - a)) ** 2
        if dim_weights is None:
            err = sq.mean(-1)  # (B, H)
        else:
            w = torch.as_tensor(dim_weights, dtype=sq.dtype, device=dev)
            err = (sq * w).sum(-1) / w.sum()
        return (err * mask).sum() / mask.sum().clamp_min(1.0)

    def goal_loss(self, batch, z: torch.Tensor | None = None) -> torch.Tensor:
        """Huber loss of the goal head against the operator's goal offsets (batch "goal", scaled by
        GOAL_SCALE and clipped to GOAL_CLIP), over the samples whose goal_mask is True (0 if none)."""
        if z is None:
            z = self.embed(batch)
        pooled = pool_tokens(z, self._valid(batch))
        target = (torch.as_tensor(batch["goal"], dtype=torch.float32, device=self.device) * self.goal_scale)
        target = target.clamp(-GOAL_CLIP, GOAL_CLIP)
        mask = torch.as_tensor(batch["goal_mask"], device=self.device).float()
        err = F.smooth_l1_loss(self.goal_head(pooled), target, reduction="none").mean(-1)
        return (err * mask).sum() / mask.sum().clamp_min(1.0)

    @torch.no_grad()
    def sample_chunk(self, batch, noise: torch.Tensor | None = None, num_steps: int | None = None,
                     generator: torch.Generator | None = None) -> torch.Tensor:
        """Action chunk (B, H, action_dim) in env units, clipped to [-1, 1].

        `noise` (B, H, action_dim) is the initial flow noise x_1 (normalized units): the same noise
        gives the same chunk. The backbone runs once; each Euler step runs only the expert.
        """
        z = self.embed(batch)
        B, c = z.shape[0], self.config
        shape = (B, c.chunk_size, c.action_dim)
        if noise is None:
            noise = torch.randn(shape, generator=generator, device=self.device if generator is None else generator.device)
        noise = torch.as_tensor(noise, dtype=torch.float32).to(self.device)
        if tuple(noise.shape) != shape:
            raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
        n = num_steps or c.num_flow_steps
        memory = self.memory(z, self._valid(batch))
        x = noise
        for i in range(n):
            t = torch.full((B,), 1.0 - i / n, device=self.device)
            x = x - self.expert(x, t, memory) / n
        return self.unnormalize_actions(x).clamp(-1.0, 1.0)


def make_vla(config: VLAConfig | Mapping[str, Any] | None = None, device: str | torch.device | None = None) -> VLA:
    """Build a VLA on `device` (default: CUDA if available, else CPU)."""
    if config is None:
        config = VLAConfig()
    elif not isinstance(config, VLAConfig):
        config = VLAConfig.from_dict(config)
    return VLA(config).to(device or default_device())


def config_dict(config) -> dict:
    return asdict(config)
