# The issue-18 levers together: a DART-perturbed pretraining corpus per task (200 critical + 50
# full-task episodes, cameras every 2nd frame), the operator's intended actions as labels and the
# auxiliary goal head in pretraining (docs/findings.md, 2026-12-18):
#   dvc exp run $(python -m rlt.profiles corpus)
generate_demos: {label: intended}
generate_corpus: {episodes_critical: 200, episodes_full: 50, label: intended}
pretrain_vla: {use_corpus: true, train: {steps: 3000, goal_weight: 1.0}}
