"""Speed of online RLT (rlt/rl/online.py) on this machine, in one run:

- simulated robot seconds per wall second during online RL, for the synchronous loop (rollout
  with the frozen VLA + RL token + rendering, then the learner's UTD catch-up after every chunk),
  the async learner process (rlt/rl/learner.py: the two use the two cores) and the split learner
  (critic updates in one process; actor updates, and the TD targets of the critic's batches, in
  another beside the rollout); for the async modes the wall time includes the learner's final catch-up,
- learner critic updates per second (time inside agent.update only),
- the learner's achieved GFLOP/s (torch FlopCounterMode per update x updates/s) as a fraction of
  the plain one-thread matmul peak measured in the same run (benchmarks/learner_speed.py), for
  fp32 and, with --bf16, for bf16 (the dtype the autocast matmuls actually run in; only where the
CPU has native bf16: elsewhere the agent warns and runs fp32, and the line says which ran),
- the rollout's per-call cost of the frozen VLA: x alone (`rl_state`) and x with a reference
  chunk (`state_and_reference`), the price of recomputing the reference at every stride offset.
Every figure is printed beside the CPU capability (rlt/rl/precision.py) it belongs to.

Uses data/vla/<task>.pt and its RL token if they exist, else default-size untrained ones (same
compute; the untrained VLA holds the plug and hovers, so episodes run to the time limit).

    python benchmarks/online_speed.py [--task ethernet] [--episodes 3] [--utd 5] [--learner sync,async,async_split] [--bf16]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_speed import matmul_peak_gflops  # noqa: E402

from rlt.rl.config import RLTConfig  # noqa: E402
from rlt.rl.online import TrainOnlineConfig, make_rollout, run_config, train_online, with_images  # noqa: E402
from rlt.rl.precision import cpu_capability  # noqa: E402
from rlt.rl_token.checkpoint import load_vla_and_rl_token  # noqa: E402
from rlt.rl_token.model import RLToken, RLTokenConfig  # noqa: E402
from rlt.vla.model import make_vla  # noqa: E402


def models(task: str):
    vla_path, tok_path = Path("data/vla") / f"{task}.pt", Path("data/vla") / f"{task}_rl_token.pt"
    if vla_path.exists() and tok_path.exists():
        return (*load_vla_and_rl_token(vla_path, tok_path, "cpu"), "trained")
    torch.manual_seed(0)
    vla = make_vla({}, "cpu")
    mean = np.zeros(14)
    mean[[6, 13]] = 1.0
    vla.set_normalization(np.zeros(28), np.ones(28), mean, np.full(14, 0.01))
    return vla, RLToken(RLTokenConfig.for_vla(vla.config)), "untrained default-size"


def vla_call_ms(task: str, vla, tok, cfg: TrainOnlineConfig, n: int = 30) -> dict:
    """Milliseconds per rollout call of the frozen VLA + RL token (one thread, images rendered once)."""
    ro = make_rollout(task, vla, tok, run_config(cfg, tok, 0), "critical", {})
    obs, _ = ro.env.reset(seed=0)
    obs = with_images(ro.env, obs)
    out = {}
    for name, fn in (("rl_state", lambda: ro.frozen.rl_state(obs)),
                     ("state_and_reference", lambda: ro.frozen.state_and_reference(obs, ro.base.sample_noise()))):
        fn()
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        out[name] = (time.thread_time() - t0) / n * 1e3
    ro.env.close()
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="ethernet")
    p.add_argument("--episodes", type=int, default=3, help="training episodes timed (critical setting)")
    p.add_argument("--utd", type=int, default=5)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--warmup-steps", type=int, default=300)
    p.add_argument("--time-limit", type=float, default=12.0, help="critical-phase time limit (s)")
    p.add_argument("--learner", default="sync,async,async_split", help="comma-separated learner modes, each timed in turn")
    p.add_argument("--bf16", action="store_true", help="CPU bf16 autocast in the actor-critic")
    args = p.parse_args()
    torch.set_num_threads(1)
    vla, tok, kind = models(args.task)
    # A first burst of updates with the params' BC weight makes the actor copy the reference (for
    # untrained models: gripper closed, hovering), so episodes last as real ones do.
    cfg = TrainOnlineConfig(rlt=RLTConfig(utd_ratio=args.utd, batch_size=args.batch_size,
                                          warmup_steps=args.warmup_steps, beta=5.0,
                                          bf16_autocast=args.bf16),
                            episodes_critical=args.episodes, initial_updates=300, eval_every=10**6,
                            eval_episodes=0, checkpoint_every=10**6, env={"critical_time_limit": args.time_limit})

    from rlt.rl import agent as agent_mod

    timing = {"n": 0, "s": 0.0, "cpu": 0.0, "flops": None, "critic_flops": None, "td_target_flops": None, "on": False}
    orig = agent_mod.RLTAgent.update

    def count(fn, *a) -> int:
        with FlopCounterMode(display=False) as fc:
            fn(*a)
        return fc.get_total_flops()

    def timed_update(self, batch):
        if timing["flops"] is None and self.num_critic_updates >= 10:
            # one critic-only and one critic+actor update (in the initial burst, every mode)
            timing["flops"] = sum(count(orig, self, batch) for _ in range(2)) / 2
            # the split learner's critic process: a critic update, less the TD target on a prepared batch
            timing["critic_flops"] = count(self.update_critic, batch)
            timing["td_target_flops"] = count(self.td_target, batch)
        if not timing["on"]:  # the initial burst is not part of the online loop's timing
            return orig(self, batch)
        w, c = time.perf_counter(), time.thread_time()
        out = orig(self, batch)
        timing["s"] += time.perf_counter() - w
        timing["cpu"] += time.thread_time() - c
        timing["n"] += 1
        return out

    agent_mod.RLTAgent.update = timed_update
    peak = matmul_peak_gflops(torch.float32, 2.0)
    peak_bf16 = matmul_peak_gflops(torch.bfloat16, 2.0) if args.bf16 else None
    cap = cpu_capability()
    calls = vla_call_ms(args.task, vla, tok, cfg)
    print(f"[cpu {cap}] frozen VLA per call (CPU ms, one thread): rl_state {calls['rl_state']:.1f}, "
          f"state_and_reference {calls['state_and_reference']:.1f}: a reference recomputed at each of the "
          f"{cfg.rlt.chunk // cfg.rlt.stride - 1} stride offsets of a chunk adds "
          f"{(cfg.rlt.chunk // cfg.rlt.stride - 1) * (calls['state_and_reference'] - calls['rl_state']):.0f} ms per "
          f"chunk of {cfg.rlt.chunk} steps")
    print(f"CPU capability {cap}; torch {torch.__version__}, 1 thread per process, {kind} VLA ({vla.config.image_size}px, "
          f"d={vla.config.d_model}, {vla.config.n_layers} layers, {vla.config.num_flow_steps} flow steps), "
          f"RL token {tok.config.token_dim}, actor/critic {'x'.join(map(str, cfg.rlt.hidden_dims))}, "
          f"batch {args.batch_size}, UTD {args.utd}{', bf16 autocast' if args.bf16 else ''}; "
          f"plain fp32 matmul peak {peak['cpu']:.1f} GFLOP/s"
          + (f", bf16 {peak_bf16['cpu']:.1f}" if peak_bf16 else "") + " (one thread, this run)")
    need = args.utd * 50 / cfg.rlt.stride
    for mode in args.learner.split(","):
        timing.update(n=0, s=0.0, cpu=0.0, on=False)
        ckpt = Path("/tmp") / f"online_speed_{args.task}_{mode}.pt"
        ckpt.unlink(missing_ok=True)
        res = train_online(dataclasses.replace(cfg, learner=mode), args.task, 0, vla, tok, ckpt,
                           log=lambda m: timing.update(on=timing["on"] or "learning starts" in m))
        ckpt.unlink(missing_ok=True)
        train = [r for r in res["rows"] if r["phase"] == "train"]
        robot = sum(r["seconds"] for r in train)
        wall = sum(r["wall_seconds"] for r in train)
        if mode != "sync":  # timed inside the learner process (async_split: the critic's)
            st = res["learner"]["critic"] if mode == "async_split" else res["learner"]
            timing.update(n=st["updates"], s=st["update_seconds"], cpu=st["update_cpu_seconds"])
        ups, ups_cpu = timing["n"] / timing["s"], timing["n"] / timing["cpu"]
        gflops = (timing["flops"] or 0) * ups_cpu / 1e9
        # The async learners may still owe up to async_max_lag updates when the last episode
        # ends; the run's final catch-up (no evaluations or checkpoints before it here) is their
        # share of the wall time too.
        tail = res["learner"]["catch_up_seconds"] if mode != "sync" else 0.0
        prec = res["summary"]["precision"]
        print(f"[{mode} learner, {prec}, cpu {cap}] online RL ({len(train)} episodes, {robot:.1f} robot s in "
              f"{wall:.1f} wall s"
              + (f" + {tail:.1f} s of the learner's final catch-up" if mode != "sync" else "")
              + f"): {robot / (wall + tail):.2f} robot s per wall s")
        print(f"  learner: {timing['n']} updates in {timing['s']:.1f} s = {ups:.1f} updates/s wall "
              f"[{ups_cpu:.1f}/s per CPU second]"
              + (f"; rollout waited {res['learner']['waited_seconds']:.1f} s for it" if mode != "sync" else
                 f"; {wall - timing['s']:.1f} s rollout (env + render + VLA + RL token)") + f"  [{prec}, {cap}]")
        if mode == "async_split":
            a, c = res["learner"]["actor"], res["learner"]["critic"]
            if timing["critic_flops"]:
                per = timing["critic_flops"] - c["ready_batches"] / max(1, c["updates"]) * timing["td_target_flops"]
                g = per * ups_cpu / 1e9
                print(f"  critic process {per / 1e6:.0f} MFLOP/update, {g:.1f} GFLOP/s = {g / peak['cpu']:.0%} of the "
                      f"plain fp32 matmul peak" + (f", {g / peak_bf16['cpu']:.0%} of the bf16 one" if peak_bf16 else "")
                      + f"  [{prec}, {cap}]")
            print(f"  (critic updates only, {res['learner']['critic']['ready_batches']} of them on batches the actor "
                  f"process prepared with their TD targets; it also ran {a['updates']} actor updates in "
                  f"{a['update_seconds']:.1f} s, and prepared {a['ready_batches']} batches, beside the rollout)")
        elif timing["flops"]:  # counted in-process (the sync pass, or the initial burst's updates)
            print(f"  learner {timing['flops'] / 1e6:.0f} MFLOP/update, {gflops:.1f} GFLOP/s = "
                  f"{gflops / peak['cpu']:.0%} of the plain fp32 matmul peak"
                  + (f", {gflops / peak_bf16['cpu']:.0%} of the bf16 one" if peak_bf16 else "") + f"  [{prec}, {cap}]")
        print(f"  at UTD {args.utd} the learner needs {need:.0f} updates per robot second: the learner alone "
              f"caps online RL at {ups / need:.2f} robot s per wall s  [{prec}, {cap}]")


if __name__ == "__main__":
    main()
