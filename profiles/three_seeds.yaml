# Three seeds for every online run (RLT on all four tasks, baselines and ablations on Ethernet):
# the Student-t intervals over seeds in reports/. About 3x the online part of the default
# (~2.5-3 h on 2 cores with `python -m rlt.repro -j 2`; hours less on a cluster, see
# docs/grid.md). Upstream stages are shared with the default, so only the extra seeds run.
#   dvc exp run $(python -m rlt.profiles three_seeds)
train_online: {seeds: [0, 1, 2]}
ablations: {seeds: [0, 1, 2]}
baselines: {seeds: [0, 1, 2]}
