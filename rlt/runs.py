"""One run of each kind in the experiment grid: what the DVC stages and `rlt grid` both call.

    run_rlt(task, seed)              stage train_online  -> data/runs/rlt/<task>/<seed>/
    run_ablation(variant, seed)      stage ablations     -> data/runs/ablations/<variant>/<task>/<seed>/
    run_baseline(method, task, seed) stage baselines     -> data/runs/baselines/<method>/<task>/<seed>/

Each loads its params section(s), checks its inputs before any work, loads the checkpoints it
reads, runs, and writes the run's outputs atomically (episodes.parquet, eval.parquet,
metrics.json, plus checkpoint.pt or policy.pt), so `evaluate` and `report` read a run the same
way whoever launched it. Paths are relative to `root` (the project folder, or shared storage on
a cluster). A problem the user must fix (bad params, a missing input, a diverged run) raises
`RunError` with the message the stage prints; the stages turn it into a click error.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Callable

from rlt.config import ConfigError, load_section

Log = Callable[[str], None]


class RunError(RuntimeError):
    """A run that cannot start or stopped for a reason the user must fix (message says what)."""


def _load_params(path, section: str, cls):
    # A bad key/value stops the run before any work (the message names the key).
    try:
        return load_section(path, section, cls)
    except (ConfigError, ValueError, TypeError) as e:
        raise RunError(str(e)) from None


def _require_files(*paths) -> None:
    """Fail early, naming the missing input, instead of after minutes of work."""
    for p in paths:
        if not Path(p).exists():
            raise RunError(f"missing input {p} (run the upstream stage first: dvc repro)")


def _atomic_write(path: str | Path, suffix: str, write: Callable[[str], None]) -> None:
    """write(tmp) to a temp file beside `path`, then rename: a killed run never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=suffix)
    os.close(fd)
    write(tmp)
    os.replace(tmp, path)


def write_parquet(df, path: str | Path) -> None:
    _atomic_write(path, ".parquet.tmp", lambda tmp: df.to_parquet(tmp, index=False))


def write_csv(df, path: str | Path) -> None:
    _atomic_write(path, ".csv.tmp", lambda tmp: df.to_csv(tmp, index=False))


def write_run_outputs(out: Path, result: dict) -> None:
    """An online run's episodes.parquet, eval.parquet and metrics.json (rewritten at every checkpoint)."""
    import pandas as pd

    from rlt.data.demos import write_json
    from rlt.rl.online import summarize_run

    write_parquet(pd.DataFrame(result["rows"]), out / "episodes.parquet")
    write_parquet(pd.DataFrame(result["eval_rows"]), out / "eval.parquet")
    write_json(out / "metrics.json", summarize_run(result))


def _then(first: Callable[[dict], None], extra: Callable[[dict], None] | None) -> Callable[[dict], None]:
    if extra is None:
        return first

    def both(result: dict) -> None:
        first(result)
        extra(result)

    return both


def run_rlt(task: str, seed: int, params_path: str | Path = "params.yaml", root: str | Path = ".", *,
            vla_dir: str | Path | None = None, warmup_dir: str | Path | None = None,
            out_dir: str | Path | None = None, log: Log = print,
            on_checkpoint: Callable[[dict], None] | None = None, autonomy_dir: str | Path | None = None) -> dict:
    """One RLT run (Alg. 1) on `task` with `seed`, resumable; returns its metrics (summarize_run).

    Writes <out_dir>/<task>/<seed>/ (default out_dir: <root>/data/runs/rlt): checkpoint.pt keyed
    by the run's params hash, episodes.parquet, eval.parquet, metrics.json, rewritten at every
    checkpoint. A checkpoint with this run's params hash is resumed (a finished one returns its
    rows at once); another hash starts fresh and says so. `on_checkpoint(result)` runs after the
    outputs of each checkpoint are written. train_online.handoff / reward "learned" read
    <autonomy_dir>/<task>/handoff.pt / reward.pt (default <root>/data/autonomy, the train_autonomy
    stage's) and refuse, before any work, a missing model or one whose check failed; a learned
    reward also leaves the warmup stage's buffer out (its rewards are the privileged detector's)."""
    from rlt.envs.registry import TASKS
    from rlt.rl.online import TrainOnlineConfig, load_checkpoint, summarize_run, train_online
    from rlt.rl_token.checkpoint import load_vla_and_rl_token

    root = Path(root)
    vla_dir = root / "data/vla" if vla_dir is None else Path(vla_dir)
    warmup_dir = root / "data/warmup" if warmup_dir is None else Path(warmup_dir)
    out_dir = root / "data/runs/rlt" if out_dir is None else Path(out_dir)
    if task not in TASKS:
        raise RunError(f"unknown task {task!r}; known: {sorted(TASKS)}")
    cfg = _load_params(params_path, "train_online", TrainOnlineConfig)
    vla_path, tok_path = vla_dir / f"{task}.pt", vla_dir / f"{task}_rl_token.pt"
    warmup_path = warmup_dir / task / "buffer.pt"
    _require_files(vla_path, tok_path, *([] if cfg.reward == "learned" else [warmup_path]))
    autonomy = autonomy_paths(cfg, task, root / "data/autonomy" if autonomy_dir is None else autonomy_dir)
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
    learned = load_autonomy(autonomy, vla)
    out = out_dir / task / str(seed)
    out.mkdir(parents=True, exist_ok=True)
    warmup = None
    if cfg.reward == "learned":
        log(f"train_online {task}/{seed}: learned reward: the warmup stage's buffer (the privileged detector's "
            f"rewards) is not used; the run collects its own {cfg.rlt.warmup_steps} warmup steps")
    else:
        warmup = load_checkpoint(warmup_path)
    try:
        result = train_online(cfg, task, seed, vla, tok, out / "checkpoint.pt", warmup=warmup,
                              on_checkpoint=_then(lambda r: write_run_outputs(out, r), on_checkpoint), log=log,
                              **learned)
    except FloatingPointError as e:
        raise RunError(f"train_online {task}/{seed} diverged: {e}. The last good checkpoint "
                       f"{out / 'checkpoint.pt'} is intact; lower the learning rates or fix the "
                       f"cause, then rerun") from None
    write_run_outputs(out, result)
    s = summarize_run(result)
    log(f"train_online {task}/{seed}: {s.get('final_eval')} robot s / wall s = "
        f"{s.get('robot_seconds_per_wall_second', float('nan')):.2f}")
    return s


def autonomy_paths(cfg, task: str, autonomy_dir: str | Path) -> dict[str, Path]:
    """The learned models train_online's `handoff` / `reward` options ask for ({} by default),
    checked now: RunError if one is missing or failed its check in the train_autonomy stage."""
    from rlt.autonomy.pipeline import checked_meta

    paths = {k: Path(autonomy_dir) / task / f"{k}.pt" for k in ("handoff", "reward") if getattr(cfg, k) == "learned"}
    for key, path in paths.items():
        try:
            meta = checked_meta(path)
        except ValueError as e:
            raise RunError(f"train_online.{key}: learned: {e}") from None
        # The handoff's hysteresis counts re-plans: checked at another cadence, its verdict and
        # its lag would not be this run's.
        cadence = cfg.approach_execute_steps or cfg.execute_steps
        if key == "handoff" and meta.get("stride") not in (None, cadence):
            raise RunError(f"train_online.handoff: learned: {path} was checked with a re-plan every {meta['stride']} "
                           f"steps (autonomy.stride), this run's base re-plans every {cadence} "
                           f"(train_online.approach_execute_steps): set autonomy.stride: {cadence} and rerun "
                           f"train_autonomy")
    return paths


def load_autonomy(paths: dict[str, Path], vla) -> dict:
    """autonomy_paths' models on `vla`, as train_online's `handoff` / `reward` arguments."""
    from rlt.autonomy.pipeline import load_handoff, load_reward

    try:
        return {k: (load_handoff if k == "handoff" else load_reward)(p, vla) for k, p in paths.items()}
    except ValueError as e:  # e.g. trained on another VLA than this run's
        raise RunError(str(e)) from None


def run_ablation(variant: str, seed: int, params_path: str | Path = "params.yaml", root: str | Path = ".", *,
                 resnet_path: str | Path | None = None, out_dir: str | Path | None = None, log: Log = print,
                 on_checkpoint: Callable[[dict], None] | None = None) -> dict:
    """One RLT ablation (params.yaml `ablations.variants[variant]` over `train_online`) on the
    ablation task with `seed`, resumable like run_rlt; returns its metrics. Writes
    <out_dir>/<variant>/<task>/<seed>/ (default out_dir: <root>/data/runs/ablations)."""
    from rlt.ablations import AblationsConfig, run_variant
    from rlt.rl.online import TrainOnlineConfig, load_checkpoint, summarize_run
    from rlt.rl_token.checkpoint import load_vla_and_rl_token

    root = Path(root)
    resnet_path = root / "data/vision/resnet10.pt" if resnet_path is None else resnet_path
    out_dir = root / "data/runs/ablations" if out_dir is None else Path(out_dir)
    acfg = _load_params(params_path, "ablations", AblationsConfig)
    # The ablations measure RLT's parts with the privileged handoff and reward: train_online's
    # learned ones (issue 21) are an experiment on RLT itself, and their params hash is unchanged.
    cfg = dataclasses.replace(_load_params(params_path, "train_online", TrainOnlineConfig),
                              handoff="detector", reward="detector")
    if variant not in acfg.variants:
        raise RunError(f"--variant {variant!r} is not in params.yaml ablations.variants ({sorted(acfg.variants)})")
    spec, task = acfg.variants[variant], acfg.task
    vla_path, tok_path = root / "data/vla" / f"{task}.pt", root / "data/vla" / f"{task}_rl_token.pt"
    warmup_path = root / "data/warmup" / task / "buffer.pt"
    uses_resnet = spec.get("state", "rl_token") == "resnet10"
    _require_files(vla_path, tok_path, *([resnet_path] if uses_resnet else [warmup_path]))
    vla, tok = load_vla_and_rl_token(vla_path, tok_path, device="cpu")
    resnet = None
    if uses_resnet:
        from rlt.vision.resnet10 import load_resnet10

        resnet = load_resnet10(resnet_path)
    warmup = None if uses_resnet else load_checkpoint(warmup_path)
    out = out_dir / variant / task / str(seed)
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = run_variant(variant, spec, cfg, task, seed, vla, tok, out / "checkpoint.pt", warmup, resnet,
                             on_checkpoint=_then(lambda r: write_run_outputs(out, r), on_checkpoint), log=log)
    except FloatingPointError as e:
        raise RunError(f"ablation {variant} {task}/{seed} diverged: {e}. The last good checkpoint "
                       f"{out / 'checkpoint.pt'} is intact") from None
    write_run_outputs(out, result)
    s = summarize_run(result)
    log(f"ablation {variant} {task}/{seed}: {s.get('final_eval')}")
    return s


def baseline_inputs(method: str, task: str, root: str | Path = ".") -> list[Path]:
    """The inputs a baseline run reads (HIL-SERL no VLA, DAgger no RL token)."""
    root = Path(root)
    vla_path, tok_path = root / "data/vla" / f"{task}.pt", root / "data/vla" / f"{task}_rl_token.pt"
    demo_root, resnet_path = root / "data/demos" / task, root / "data/vision/resnet10.pt"
    return {"hil_serl": [demo_root, resnet_path], "dagger": [vla_path, demo_root]}.get(method, [vla_path, tok_path])


def run_baseline(method: str, task: str, seed: int, params_path: str | Path = "params.yaml", root: str | Path = ".",
                 *, out_dir: str | Path | None = None, log: Log = print) -> dict:
    """One baseline run (HIL-SERL, PLD, DSRL, DAgger) on `task` with `seed`; returns its metrics.

    Writes <out_dir>/<method>/<task>/<seed>/ (default out_dir: <root>/data/runs/baselines):
    episodes.parquet, eval.parquet, metrics.json and policy.pt (the agent's state, or DAgger's
    fine-tuned VLA), all at the end: a baseline has no checkpoint, so a rerun starts over."""
    from rlt.baselines.runner import METHODS, BaselinesConfig
    from rlt.baselines.runner import run_baseline as run_method
    from rlt.envs.registry import TASKS
    from rlt.rl.online import summarize_run
    from rlt.utils import atomic_torch_save

    root = Path(root)
    out_dir = root / "data/runs/baselines" if out_dir is None else Path(out_dir)
    if method not in METHODS:
        raise RunError(f"unknown baseline {method!r}; known: {list(METHODS)}")
    if task not in TASKS:
        raise RunError(f"unknown task {task!r}; known: {sorted(TASKS)}")
    cfg = _load_params(params_path, "baselines", BaselinesConfig)
    vla_path, tok_path = root / "data/vla" / f"{task}.pt", root / "data/vla" / f"{task}_rl_token.pt"
    demo_root, resnet_path = root / "data/demos" / task, root / "data/vision/resnet10.pt"
    _require_files(*baseline_inputs(method, task, root))
    out = out_dir / method / task / str(seed)
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = run_method(method, cfg, task, seed, vla_path, tok_path, demo_root, resnet_path, log=log)
    except FloatingPointError as e:
        raise RunError(f"baseline {method} {task}/{seed} diverged: {e}") from None
    write_run_outputs(out, result)
    if method == "dagger":
        from rlt.vla.checkpoint import save_vla

        save_vla(result["vla"], out / "policy.pt", meta={"method": "dagger", "task": task, "seed": seed})
    else:
        atomic_torch_save({"method": method, "task": task, "seed": seed, "agent": result["agent"]}, out / "policy.pt")
    s = summarize_run(result)
    log(f"baseline {method} {task}/{seed}: {s.get('final_eval')}")
    return s
