"""Learner speed of the RLT actor-critic on one CPU thread.

Prints, per setting: critic updates/s (each `agent.update`, with an actor update every 2nd call,
as in training; with and without sampling the batch from a ChunkReplayBuffer), the matmul FLOPs
of one update (forward + backward, counted by torch's FlopCounterMode, averaged over a critic-only
and a critic+actor update), the achieved GFLOP/s, and that as a fraction of the plain one-thread
matmul peak measured in the same run. With --bf16 the same with CPU bf16 autocast, forced on
even where the CPU has no native bf16 (training refuses it there, rlt/rl/precision.py: this
shows why). Every line ends with the CPU capability the figure belongs to.

    python benchmarks/learner_speed.py            # default config, RL token 64/128/256 wide
    python benchmarks/learner_speed.py --bf16 --screw
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from rlt.rl import ChunkReplayBuffer, RLTAgent, RLTConfig
from rlt.rl.precision import cpu_capability, native_bf16

PROPRIO_DIM = 28  # per arm: position 3, quaternion 4, gripper 1, linear vel 3, angular vel 3


def rate(fn, seconds: float, even: bool = False) -> dict:
    """Calls per second of fn, by wall clock and by this thread's CPU time. The machine is shared
    (other processes compete for the 2 cores), so CPU time says what one dedicated core gives and
    wall time what this run got; the best of 3 windows is kept for each."""
    best = {"wall": 0.0, "cpu": 0.0}
    for _ in range(3):
        n, w0, c0 = 0, time.perf_counter(), time.thread_time()
        while time.perf_counter() - w0 < seconds / 3 or (even and n % 2):
            fn()
            n += 1
        best["wall"] = max(best["wall"], n / (time.perf_counter() - w0))
        best["cpu"] = max(best["cpu"], n / (time.thread_time() - c0))
    return best


def matmul_peak_gflops(dtype: torch.dtype, seconds: float, n: int = 1024) -> dict:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    for _ in range(3):
        a @ b
    return {k: 2 * n**3 * v / 1e9 for k, v in rate(lambda: a @ b, seconds).items()}


def filled_buffer(cfg: RLTConfig, n_transitions: int, rng: np.random.Generator) -> ChunkReplayBuffer:
    buf = ChunkReplayBuffer(n_transitions, cfg.state_dim, cfg.action_dim, cfg.chunk, cfg.stride, cfg.gamma)
    T = 200
    while buf.num_added < n_transitions:
        xs = rng.normal(size=(T, cfg.state_dim)).astype(np.float32)
        acts = rng.uniform(-1, 1, (T, cfg.action_dim)).astype(np.float32)
        ref = rng.uniform(-1, 1, (cfg.chunk, cfg.action_dim)).astype(np.float32)
        for t in range(T):
            buf.add(xs[t], acts[t], ref, float(t == T - 1))
        buf.end_episode(xs[-1], terminated=True)
    return buf


def flops_per_update(agent: RLTAgent, batch: dict) -> float:
    total = 0
    for _ in range(2):  # one critic-only and one critic+actor update
        with FlopCounterMode(display=False) as fc:
            agent.update(batch)
        total += fc.get_total_flops()
    return total / 2


def bench(cfg: RLTConfig, seconds: float, bf16: bool = False) -> dict:
    rng = np.random.default_rng(0)
    agent = RLTAgent(cfg)
    agent.bf16 = bf16  # what is timed, native or not
    buf = filled_buffer(cfg, 5000, rng)
    batch = buf.sample(cfg.batch_size, rng)
    for _ in range(10):
        agent.update(batch)
    flops = flops_per_update(agent, batch)
    ups = rate(lambda: agent.update(batch), seconds, even=True)
    ups_sampled = rate(lambda: agent.update(buf.sample(cfg.batch_size, rng)), seconds, even=True)
    return {"ups": ups, "ups_sampled": ups_sampled, "mflop_per_update": flops / 1e6}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="timing window per measurement")
    p.add_argument("--tokens", type=int, nargs="+", default=[64, 128, 256], help="RL token widths")
    p.add_argument("--bf16", action="store_true", help="also time bf16 autocast")
    p.add_argument("--screw", action="store_true", help="also time the 3x512 networks (screw task)")
    args = p.parse_args()
    torch.set_num_threads(1)

    cap = cpu_capability()
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, CPU capability {cap} (native bf16: "
          f"{'yes' if native_bf16() else 'no'}); rates are best-of-3 windows, "
          f"per CPU-second of this thread (= one dedicated core) and [per wall second of this run]")
    print(f"{'setting':<32} {'upd/s':>14} {'upd/s+sample':>14} {'MFLOP/upd':>9} {'GFLOP/s':>8} "
          f"{'matmul peak':>12} {'of peak':>7}  cpu")
    settings = [((256, 256), tok) for tok in args.tokens]
    if args.screw:
        settings.append(((512, 512, 512), 128))
    for hidden, tok in settings:
        for bf16 in ([False, True] if args.bf16 else [False]):
            cfg = RLTConfig(state_dim=tok + PROPRIO_DIM, hidden_dims=hidden)
            # the peak is measured right beside each setting, so both see the same machine load
            peak = matmul_peak_gflops(torch.bfloat16 if bf16 else torch.float32, args.seconds / 2)
            r = bench(cfg, args.seconds, bf16)
            gflops = r["mflop_per_update"] * r["ups"]["cpu"] / 1e3
            name = f"{'x'.join(map(str, hidden))} x={tok}+{PROPRIO_DIM} B={cfg.batch_size} {'bf16' if bf16 else 'fp32'}"
            print(f"{name:<32} {r['ups']['cpu']:>6.1f} [{r['ups']['wall']:>5.1f}] "
                  f"{r['ups_sampled']['cpu']:>6.1f} [{r['ups_sampled']['wall']:>5.1f}] {r['mflop_per_update']:>9.0f} "
                  f"{gflops:>8.1f} {peak['cpu']:>12.1f} {gflops / peak['cpu']:>7.0%}  {cap}"
                  + (" (bf16 emulated: no native bf16)" if bf16 and not native_bf16() else ""))
    cfg = RLTConfig()
    print(f"UTD {cfg.utd_ratio} per stride-{cfg.stride} transition at 50 Hz = {cfg.utd_ratio * 50 / cfg.stride:.0f} "
          f"updates per second of robot data (G = {cfg.updates_per_chunk_step:.0f} per chunk of {cfg.chunk})")


if __name__ == "__main__":
    main()
