"""Save/load the RL token, bound to the VLA it was trained against.

An RL-token checkpoint has the VLA checkpoint's layout (rlt.vla.checkpoint) plus `vla_hash`, the
content hash of the VLA it was trained against; loading it with a different VLA raises
`CheckpointMismatchError` (mixing checkpoints silently degrades the policy).
"""

from __future__ import annotations

import os
from dataclasses import asdict

import torch

from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.utils import atomic_torch_save, default_device, state_dict_hash
from rlt.vla.checkpoint import FORMAT_VERSION, load_vla, read_checkpoint, vla_hash
from rlt.vla.model import VLA


class CheckpointMismatchError(ValueError):
    """An RL-token checkpoint was paired with a VLA other than the one it was trained against."""


def save_rl_token(rl_token: RLToken, path: str | os.PathLike, vla: VLA | str, meta: dict | None = None) -> str:
    """Write the RL token, recording the hash of the VLA (object or hash string) it was trained against."""
    sd = {k: v.detach().cpu().clone() for k, v in rl_token.state_dict().items()}
    h = state_dict_hash(sd)
    atomic_torch_save({"kind": "rl_token", "format_version": FORMAT_VERSION, "config": asdict(rl_token.config),
                  "state_dict": sd, "hash": h, "vla_hash": vla if isinstance(vla, str) else vla_hash(vla),
                  "meta": meta or {}}, path)
    return h


def load_rl_token(path: str | os.PathLike, vla: VLA | str | None = None,
                  device: str | torch.device | None = None) -> RLToken:
    """Load an RL token; if `vla` (object or hash) is given, refuse it unless it is the VLA it was trained with."""
    ckpt = read_checkpoint(path, "rl_token")
    if vla is not None:
        got = vla if isinstance(vla, str) else vla_hash(vla)
        if got != ckpt["vla_hash"]:
            raise CheckpointMismatchError(
                f"{path}: RL token was trained against VLA {ckpt['vla_hash'][:12]}..., "
                f"but the given VLA is {got[:12]}...; load the matching VLA checkpoint")
    tok = RLToken(RLTokenConfig.from_dict(ckpt["config"]))
    tok.load_state_dict(ckpt["state_dict"], strict=True)
    tok.checkpoint_hash, tok.vla_hash, tok.checkpoint_meta = ckpt["hash"], ckpt["vla_hash"], ckpt["meta"]
    return tok.to(device or default_device())


def load_vla_and_rl_token(vla_path, rl_token_path, device=None) -> tuple[VLA, RLToken]:
    """Load a matched (VLA, RL token) pair; raises CheckpointMismatchError for a mismatched pair."""
    vla = load_vla(vla_path, device)
    return vla, load_rl_token(rl_token_path, vla=vla.checkpoint_hash, device=device)
