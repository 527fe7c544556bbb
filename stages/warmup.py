"""Stage warmup: N_warm control steps of the frozen VLA's reference chunks (Alg. 1, "t < N_warm";
Sec. "The Complete System", Warmup), shared by every seed's `train_online` run of the task.

    python stages/warmup.py --task ethernet [--params params.yaml]

Writes data/warmup/<task>/buffer.pt (the filled stride-2 chunk replay, its params hash and the
VLA / RL-token hashes it was collected with) and reports/warmup/<task>.json. The buffer's
geometry (chunk, stride, gamma) is train_online.rlt's: the stored returns depend on it.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import click
import torch

from _common import LogProgress, load_params, logged_steps, require_files, write_json
from rlt.config import to_dict
from rlt.envs.registry import TASKS
from rlt.rl.online import TrainOnlineConfig, WarmupConfig, atomic_torch_save, collect_warmup
from rlt.rl_token.checkpoint import load_vla_and_rl_token


@click.command()
@click.option("--task", required=True, type=click.Choice(sorted(TASKS)), help="Task to collect warmup data on.")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its warmup (and train_online.rlt's buffer geometry) section.")
@click.option("--vla-dir", default="data/vla", show_default=True, type=click.Path(file_okay=False),
              help="Reads VLA_DIR/<task>.pt and <task>_rl_token.pt.")
@click.option("--out-dir", default="data/warmup", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<task>/buffer.pt.")
@click.option("--report-dir", default="reports/warmup", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/<task>.json.")
def main(task: str, params_path: str, vla_dir: str, out_dir: str, report_dir: str) -> None:
    """Pre-fill the task's replay buffer with frozen-VLA rollouts."""
    cfg = load_params(params_path, "warmup", WarmupConfig)
    rlt_cfg = load_params(params_path, "train_online", TrainOnlineConfig).rlt
    vla_path, tok_path = Path(vla_dir) / f"{task}.pt", Path(vla_dir) / f"{task}_rl_token.pt"
    require_files(vla_path, tok_path)
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
    with LogProgress(f"warmup {task}", cfg.steps, logged_steps, unit="step") as log:
        res = collect_warmup(task, vla, tok, cfg, rlt_cfg, log=log)
    geometry = {k: getattr(rlt_cfg, k) for k in ("chunk", "stride", "gamma")}
    res["params_hash"] = hashlib.sha256(json.dumps(
        {"warmup": to_dict(cfg), "geometry": geometry, "task": task, "vla": res["vla_hash"],
         "rl_token": res["rl_token_hash"]}, sort_keys=True).encode()).hexdigest()
    atomic_torch_save({"kind": "warmup_buffer", "task": task, **res}, Path(out_dir) / task / "buffer.pt")
    rows = res["rows"]
    write_json(Path(report_dir) / f"{task}.json", {
        "task": task, "steps": res["buffer"]["num_steps"], "robot_seconds": res["robot_steps"] * 0.02,
        "transitions": res["buffer"]["num_added"], "episodes": len(rows),
        "success_rate": sum(r["success"] for r in rows) / max(len(rows), 1), "params_hash": res["params_hash"],
        "vla_hash": res["vla_hash"], "wall_seconds": round(time.perf_counter() - t0, 1)})


if __name__ == "__main__":
    main()
