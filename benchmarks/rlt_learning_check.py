"""MuJoCo learning check of RLT (issue 19): does online RLT on the Ethernet critical phase beat
the base VLA on the same evaluation episodes (`base_paired`) beyond the 95 % interval, after N
training episodes? Run it before each change that can move results.

    python benchmarks/rlt_learning_check.py [--task ethernet] [--episodes 20] [--eval-episodes 50]
        [--seed 0] [--params params.yaml] [--vla-dir data/vla] [--warmup-dir data/warmup]

It trains one run with train_online's params (episodes_critical = --episodes, no full-task
episodes, one final round of --eval-episodes on eval_base's seeds), evaluates the base VLA on the
same seeds at eval_base's re-planning cadence, and compares throughput (successes per 10 min of
robot time) and success rate with a paired bootstrap over the episodes (same env seeds on both
sides). Exit code 0: RLT's throughput is above the base's beyond the interval; 1: it is not;
2: an input is missing (it needs the trained VLA and RL token under data/vla/, from
`dvc repro finetune_vla`; the warmup buffer is optional, else warmup is collected in the run).
The CPU capability and the precision that ran are printed with every figure. Long: on 2 cores
about one hour for 20 episodes at the default sizes.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np

DEFAULTS = {"task": "ethernet", "episodes": 20, "eval_episodes": 50, "seed": 0, "params": "params.yaml",
            "vla_dir": "data/vla", "warmup_dir": "data/warmup", "resamples": 10_000}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--task", default=DEFAULTS["task"])
    p.add_argument("--episodes", type=int, default=DEFAULTS["episodes"], help="critical-phase training episodes N")
    p.add_argument("--eval-episodes", type=int, default=DEFAULTS["eval_episodes"],
                   help="final-round episodes on eval_base's seeds (both RLT and the base)")
    p.add_argument("--seed", type=int, default=DEFAULTS["seed"], help="run seed")
    p.add_argument("--params", default=DEFAULTS["params"], help="params.yaml (its train_online and eval_base sections)")
    p.add_argument("--vla-dir", default=DEFAULTS["vla_dir"])
    p.add_argument("--warmup-dir", default=DEFAULTS["warmup_dir"])
    p.add_argument("--resamples", type=int, default=DEFAULTS["resamples"], help="bootstrap resamples")
    args = p.parse_args(argv)
    for k in ("episodes", "eval_episodes", "resamples"):
        if getattr(args, k) < 1:
            p.error(f"--{k.replace('_', '-')} must be >= 1, got {getattr(args, k)}")
    return args


def required_inputs(args) -> list[Path]:
    vla_dir = Path(args.vla_dir)
    return [vla_dir / f"{args.task}.pt", vla_dir / f"{args.task}_rl_token.pt"]


def check_inputs(args) -> None:
    """Stop with a message naming the missing file and the stage that makes it."""
    missing = [p for p in required_inputs(args) if not p.exists()]
    if missing:
        raise SystemExit(f"rlt_learning_check: missing {', '.join(map(str, missing))}: this check needs the "
                         f"fine-tuned VLA and RL token of {args.task} (dvc repro finetune_vla@{args.task})")


def paired_bootstrap(rlt: dict, base: dict, resamples: int, seed: int = 0) -> dict:
    """95 % percentile intervals of RLT - base for throughput and success rate, resampling the
    shared env seeds (episode i of both sides is the same reset)."""
    rng = np.random.default_rng(seed)
    n = len(rlt["success"])
    idx = rng.integers(0, n, size=(resamples, n))

    def tp(d, i):
        return 600.0 * d["success"][i].sum(1) / np.maximum(d["seconds"][i].sum(1), 1e-9)

    diff_tp = tp(rlt, idx) - tp(base, idx)
    diff_sr = rlt["success"][idx].mean(1) - base["success"][idx].mean(1)
    return {"throughput_diff": (float(np.percentile(diff_tp, 2.5)), float(np.percentile(diff_tp, 97.5))),
            "success_diff": (float(np.percentile(diff_sr, 2.5)), float(np.percentile(diff_sr, 97.5)))}


def main(argv=None) -> int:
    args = parse_args(argv)
    check_inputs(args)
    import torch

    from rlt.config import load_section
    from rlt.eval.metrics import throughput_per_10min
    from rlt.eval.vla_eval import EvalBaseConfig, evaluate_vla
    from rlt.rl.online import TrainOnlineConfig, load_checkpoint, train_online
    from rlt.rl.precision import cpu_capability
    from rlt.rl_token.checkpoint import load_vla_and_rl_token

    torch.set_num_threads(1)
    cap = cpu_capability()
    vla_path, tok_path = required_inputs(args)
    cfg = load_section(args.params, "train_online", TrainOnlineConfig)
    base_cfg = load_section(args.params, "eval_base", EvalBaseConfig)
    cfg = dataclasses.replace(cfg, episodes_critical=args.episodes, episodes_full={},
                              final_eval_episodes=args.eval_episodes, eval_every=10**6, checkpoint_every=10**6)
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
    warmup_path = Path(args.warmup_dir) / args.task / "buffer.pt"
    warmup = load_checkpoint(warmup_path) if warmup_path.exists() else None
    print(f"[cpu {cap}] RLT on {args.task}, seed {args.seed}: {args.episodes} critical-phase episodes, final round "
          f"{args.eval_episodes} episodes; warmup {'from ' + str(warmup_path) if warmup else 'collected in the run'}",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        res = train_online(cfg, args.task, args.seed, vla, tok, Path(tmp) / "checkpoint.pt", warmup=warmup,
                           log=lambda m: print(m, flush=True))
    last = max(r["train_episode"] for r in res["eval_rows"])
    ev = sorted((r for r in res["eval_rows"] if r["train_episode"] == last and r["setting"] == "critical"),
                key=lambda r: r["env_seed"])
    base_rows = evaluate_vla(str(vla_path), args.task, "critical", args.eval_episodes, base_cfg.execute_steps,
                             workers=1, method="base_paired")
    if [r["env_seed"] for r in ev] != [r["seed"] for r in base_rows]:
        raise SystemExit("rlt_learning_check: RLT's final round and the base ran on different env seeds")
    side = {name: {"success": np.array([float(r["success"]) for r in rows]),
                   "seconds": np.array([float(r["seconds"]) for r in rows])} for name, rows in (("rlt", ev),
                                                                                                ("base", base_rows))}
    prec = res["summary"]["precision"]
    for name, d in side.items():
        print(f"[cpu {cap}, {prec}] {name:5s}: success {d['success'].mean():.2f}, throughput "
              f"{throughput_per_10min(d['success'], d['seconds']):.1f} per 10 min over {len(d['success'])} episodes")
    ci = paired_bootstrap(side["rlt"], side["base"], args.resamples)
    h = res["summary"].get("critic_health", {})
    print(f"[cpu {cap}, {prec}] RLT - base, 95 % paired bootstrap: throughput {ci['throughput_diff'][0]:+.1f} .. "
          f"{ci['throughput_diff'][1]:+.1f}, success {ci['success_diff'][0]:+.2f} .. {ci['success_diff'][1]:+.2f}; "
          f"critic: Q {h.get('q_data')} vs MC return {h.get('mc_return')}, "
          f"TD targets clipped {h.get('target_clipped_frac_run')}")
    passed = ci["throughput_diff"][0] > 0
    print("PASS: RLT beats base_paired beyond the interval" if passed else
          "FAIL: RLT does not beat base_paired beyond the interval")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
