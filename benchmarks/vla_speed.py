"""Batch-1 CPU latency of the default VLA and RL token (one thread), plus parameter counts.

    python benchmarks/vla_speed.py [--image-size 64] [--repeats 50]

Reports the median over repeats (the machine is shared; medians are steadier than means).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from rlt.rl_token.model import RLToken, RLTokenConfig, rl_token_inputs
from rlt.utils import num_params
from rlt.vla.model import VLA, VLAConfig


def median_ms(fn, repeats: int) -> float:
    for _ in range(5):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    vla = VLA(VLAConfig(image_size=args.image_size)).eval()
    tok = RLToken(RLTokenConfig.for_vla(vla.config)).eval()
    n = args.image_size
    batch = {"images": torch.from_numpy(np.random.default_rng(0).integers(0, 256, (1, 3, n, n, 3), dtype=np.uint8)),
             "proprio": torch.zeros(1, 28), "instruction": ["insert the ethernet cable into the port"]}
    print(f"VLA params {num_params(vla):,} (backbone {num_params(vla.backbone):,}, expert {num_params(vla.expert):,}); "
          f"M = {vla.num_tokens} tokens; RL token params {num_params(tok):,}, input {tok.config.num_tokens} tokens, "
          f"z_rl width {tok.config.token_dim}")
    with torch.no_grad():
        steps = vla.config.num_flow_steps
        print(f"sample_chunk (B=1, {n}x{n}, {steps} flow steps): {median_ms(lambda: vla.sample_chunk(batch), args.repeats):.2f} ms")
        print(f"embed (B=1): {median_ms(lambda: vla.embed(batch), args.repeats):.2f} ms")
        print(f"embed + RL token (B=1): "
              f"{median_ms(lambda: tok(rl_token_inputs(vla, vla.embed(batch), tok.config)), args.repeats):.2f} ms")


if __name__ == "__main__":
    main()
