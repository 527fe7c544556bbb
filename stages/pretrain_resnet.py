"""Stage pretrain_resnet: the ResNet-10 image encoder of HIL-SERL and the "w/o RL token" /
"w/o chunk" ablations, pretrained once on a generic, task-agnostic objective (SimCLR over scene
frames of all tasks' demos plus fresh randomized-scene renders; rlt/vision/pretrain.py).

    python stages/pretrain_resnet.py [--params params.yaml]

The paper uses an ImageNet-pretrained ResNet-10 (SERL); nothing can be downloaded here, so this
stands in for it. No actions, task labels or success labels enter the objective. Writes
data/vision/resnet10.pt (frozen encoder + content hash), reports/vision/resnet10.json
(retrieval diagnostics, timings) and reports/vision/loss.csv.
"""

from __future__ import annotations

from pathlib import Path

import click

from _common import LogProgress, load_params, logged_step_of, require_files, write_history_csv, write_json
from rlt.vision.pretrain import ResNetPretrainConfig, pretrain_resnet10
from rlt.vision.resnet10 import save_resnet10


@click.command()
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its pretrain_resnet (and generate_demos.tasks) section.")
@click.option("--demos-dir", default="data/demos", show_default=True, type=click.Path(file_okay=False),
              help="Reads the scene frames of DEMOS_DIR/<task>/.")
@click.option("--out", "out_path", default="data/vision/resnet10.pt", show_default=True,
              type=click.Path(dir_okay=False), help="The frozen encoder (+ content hash).")
@click.option("--report-dir", default="reports/vision", show_default=True, type=click.Path(file_okay=False),
              help="Writes REPORT_DIR/resnet10.json and loss.csv.")
def main(params_path: str, demos_dir: str, out_path: str, report_dir: str) -> None:
    """Pretrain the ResNet-10 encoder on scene frames of every task."""
    import yaml

    cfg = load_params(params_path, "pretrain_resnet", ResNetPretrainConfig)
    tasks = yaml.safe_load(Path(params_path).read_text())["generate_demos"]["tasks"]
    roots = [Path(demos_dir) / t for t in tasks]
    require_files(*roots)
    with LogProgress("pretrain_resnet", cfg.steps, logged_step_of, unit="step") as log:
        encoder, hist = pretrain_resnet10(cfg, roots, log=log)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    h = save_resnet10(encoder, out_path, meta={"objective": "SimCLR (NT-Xent) on scene frames", "tasks": tasks})
    curves = {k: v for k, v in hist.items() if isinstance(v, list) and v and not isinstance(v[0], (list, dict))}
    steps = curves.get("step")
    if steps:
        write_history_csv(Path(report_dir) / "loss.csv", {k: v for k, v in curves.items() if len(v) == len(steps)})
    scalars = {k: v for k, v in hist.items() if not isinstance(v, list)}
    write_json(Path(report_dir) / "resnet10.json", {"hash": h, **scalars,
                                                     **{k: v for k, v in hist.items() if isinstance(v, list) and k not in curves}})
    click.echo(f"pretrain_resnet: {out_path} ({h[:12]}), {hist.get('wall_seconds')} s", err=True)


if __name__ == "__main__":
    main()
