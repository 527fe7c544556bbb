"""Save/load the VLA and the RL token with their configs, normalization and content hashes.

Each file is a torch pickle of plain data: {"kind", "config" (dict), "state_dict", "hash", ...}.
`hash` is `rlt.utils.state_dict_hash` of the state dict (weights + normalization buffers). An
RL-token checkpoint also records `vla_hash`, the hash of the VLA it was trained against; loading it
with a different VLA raises `CheckpointMismatchError` (mixing checkpoints silently degrades the
policy). Writes go to a temp file in the same folder, then `os.replace` (atomic).
"""

from __future__ import annotations

import os
from dataclasses import asdict

import torch

from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.utils import atomic_torch_save, default_device, state_dict_hash
from rlt.vla.model import VLA, VLAConfig

FORMAT_VERSION = 1


class CheckpointMismatchError(ValueError):
    """An RL-token checkpoint was paired with a VLA other than the one it was trained against."""


def _load(path, kind: str) -> dict:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("kind") != kind:
        raise ValueError(f"{path}: not a {kind} checkpoint (kind={ckpt.get('kind') if isinstance(ckpt, dict) else None!r})")
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {ckpt.get('format_version')!r}, expected {FORMAT_VERSION}")
    if state_dict_hash(ckpt["state_dict"]) != ckpt["hash"]:
        raise ValueError(f"{path}: content hash does not match the stored weights (corrupt file?)")
    return ckpt


def vla_hash(vla: VLA) -> str:
    """Content hash of a VLA's weights and normalization buffers."""
    return state_dict_hash(vla.state_dict())


def save_vla(vla: VLA, path: str | os.PathLike, meta: dict | None = None) -> str:
    """Write the VLA (config, weights, normalization); returns its content hash."""
    sd = {k: v.detach().cpu().clone() for k, v in vla.state_dict().items()}
    h = state_dict_hash(sd)
    atomic_torch_save({"kind": "vla", "format_version": FORMAT_VERSION, "config": asdict(vla.config),
                  "state_dict": sd, "hash": h, "meta": meta or {}}, path)
    return h


def load_vla(path: str | os.PathLike, device: str | torch.device | None = None) -> VLA:
    """Load a VLA saved by `save_vla`; `vla.checkpoint_hash` holds its content hash."""
    ckpt = _load(path, "vla")
    vla = VLA(VLAConfig.from_dict(ckpt["config"]))
    vla.load_state_dict(ckpt["state_dict"], strict=True)
    vla.checkpoint_hash = ckpt["hash"]
    vla.checkpoint_meta = ckpt["meta"]
    return vla.to(device or default_device())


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
    ckpt = _load(path, "rl_token")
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
