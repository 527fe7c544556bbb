"""How much the fine-tuned VLA's final-layer embeddings z_1..z_M, and the RL token made from
them, vary across held-out critical-phase demo frames, per task.

An RL state that barely changes between frames cannot tell the actor-critic what differs
between them. Prints, per task: std across frames / mean |z| (overall, per camera's tokens and
for the proprio token), the same overall spread for the pretrained generalist VLA (data/vla/base/generalist.pt) on
the same frames, the RL token's mean per-feature std, and how much the frames themselves vary
(pixel std, right-hand position std) so that a small spread can be told from similar frames.

    python benchmarks/embedding_spread.py [--frames 256] [--tasks ethernet charger screw zip_tie]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from rlt.envs.base import CAMERAS
from rlt.rl_token.model import rl_token_inputs
from rlt.rl_token.checkpoint import load_vla_and_rl_token
from rlt.vla.checkpoint import load_vla
from rlt.vla.dataset import ChunkDataset, collate_chunks
from rlt.vla.demos import load_training_episodes, split_heldout


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=256)
    p.add_argument("--tasks", nargs="+", default=["ethernet", "charger", "screw", "zip_tie"])
    p.add_argument("--heldout-frac", type=float, default=0.1, help="as finetune_vla.heldout_frac")
    args = p.parse_args()
    torch.set_num_threads(1)
    base = load_vla(Path("data/vla/base") / "generalist.pt")
    base.eval()
    for task in args.tasks:
        vla, tok = load_vla_and_rl_token(Path("data/vla") / f"{task}.pt", Path("data/vla") / f"{task}_rl_token.pt", "cpu")
        vla.eval(), tok.eval()
        _, held = split_heldout(load_training_episodes(Path("data/demos") / task, settings=("critical",)),
                                args.heldout_frac, seed=0)
        ds = ChunkDataset(held, chunk_size=vla.config.chunk_size)
        idx = np.random.default_rng(0).choice(len(ds), size=min(args.frames, len(ds)), replace=False)
        batch = collate_chunks([ds[int(i)] for i in idx])
        with torch.no_grad():
            z = rl_token_inputs(vla, vla.embed(batch), tok.config)  # (B, M, d): images, then proprio
            z_rl = tok(z)
            z_base = rl_token_inputs(base, base.embed(batch), tok.config)
        pixels = torch.as_tensor(np.asarray(batch["images"])).float().std(0).mean().item()
        hand_mm = 1000 * torch.as_tensor(np.asarray(batch["proprio"]))[:, 14:17].std(0).mean().item()
        spread = (z.std(0).mean(-1) / z.abs().mean((0, 2))).numpy()  # per token position
        n = vla.config.tokens_per_camera
        cams = " ".join(f"camera {c} {spread[i * n:(i + 1) * n].mean():.3f}" for i, c in enumerate(CAMERAS))
        print(f"{task:9s} {len(idx)} frames  z spread {(z.std(0).mean() / z.abs().mean()).item():.3f} "
              f"({cams}, proprio {spread[len(CAMERAS) * n:].mean():.3f}); pretrained VLA "
              f"{(z_base.std(0).mean() / z_base.abs().mean()).item():.3f}; RL token per-feature std "
              f"{z_rl.std(0).mean().item():.3f}; frames: pixel std {pixels:.1f}, right hand "
              f"position std {hand_mm:.1f} mm")


if __name__ == "__main__":
    main()
