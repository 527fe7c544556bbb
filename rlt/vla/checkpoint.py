"""Save/load the VLA with its config, normalization and content hash.

Each file is a torch pickle of plain data: {"kind", "config" (dict), "state_dict", "hash", ...}.
`hash` is `rlt.utils.state_dict_hash` of the state dict (weights + normalization buffers).
`read_checkpoint` checks kind, format version and hash for any kind; the RL token's checkpoints
(rlt.rl_token.checkpoint) use it too. Writes go to a temp file in the same folder, then
`os.replace` (atomic).
"""

from __future__ import annotations

import os
from dataclasses import asdict

import torch

from rlt.utils import atomic_torch_save, default_device, state_dict_hash
from rlt.vla.model import VLA, VLAConfig

FORMAT_VERSION = 1


def read_checkpoint(path, kind: str) -> dict:
    """The checkpoint dict at `path`, checked: its kind, format version and content hash."""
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
    ckpt = read_checkpoint(path, "vla")
    vla = VLA(VLAConfig.from_dict(ckpt["config"]))
    # The goal head (pretraining only, never used to act) came after the first checkpoints: one
    # saved without it loads with a fresh head; any other missing or extra key is an error.
    missing, unexpected = vla.load_state_dict(ckpt["state_dict"], strict=False)
    if unexpected or any(not (k.startswith("goal_head.") or k == "goal_scale") for k in missing):
        raise RuntimeError(f"{path}: state dict does not match the VLA: missing {missing}, unexpected {unexpected}")
    vla.checkpoint_hash = ckpt["hash"]
    vla.checkpoint_meta = ckpt["meta"]
    return vla.to(device or default_device())
