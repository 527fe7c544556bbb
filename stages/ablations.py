"""Stage ablations: one RLT ablation run (variant x seed of the DVC matrix), resumable.

    python stages/ablations.py --variant rlt_no_bc --seed 0 [--params params.yaml]

The variant's overrides (params.yaml `ablations.variants`, rlt/ablations.py) go on top of the
`train_online` section, and the same online loop runs under the variant's name. Writes
data/runs/ablations/<variant>/<task>/<seed>/ like train_online (checkpoint.pt keyed by the
run's params hash, episodes.parquet, eval.parquet, metrics.json). The run itself is
rlt.runs.run_ablation, which `rlt grid` calls too.
"""

from __future__ import annotations

import click

from _common import LogProgress, load_params, training_episodes
from rlt.ablations import AblationsConfig
from rlt.rl.online import TrainOnlineConfig
from rlt.runs import RunError, run_ablation


@click.command()
@click.option("--variant", required=True, help="A name in params.yaml ablations.variants, e.g. rlt_no_bc.")
@click.option("--seed", required=True, type=int, help="Run seed (actor-critic init, batches, exploration).")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(dir_okay=False),
              help="Params file; reads its train_online and ablations section.")
@click.option("--resnet", "resnet_path", default="data/vision/resnet10.pt", show_default=True,
              type=click.Path(dir_okay=False), help="The pretrained ResNet-10 (variants with state: resnet10).")
@click.option("--out-dir", default="data/runs/ablations", show_default=True, type=click.Path(file_okay=False),
              help="Writes OUT_DIR/<variant>/<task>/<seed>/.")
def main(variant: str, seed: int, params_path: str, resnet_path: str, out_dir: str) -> None:
    """Train one RLT ablation online on the ablation task with one seed."""
    task = load_params(params_path, "ablations", AblationsConfig).task
    episodes = len(load_params(params_path, "train_online", TrainOnlineConfig).schedule(task))
    try:
        with LogProgress(f"ablation {variant} {task}/{seed}", episodes, training_episodes) as log:
            run_ablation(variant, seed, params_path, resnet_path=resnet_path, out_dir=out_dir, log=log)
    except RunError as e:
        raise click.ClickException(str(e)) from None


if __name__ == "__main__":
    main()
