# The issue-18 levers together: a DART-perturbed pretraining corpus per task (200 critical + 50
# full-task episodes, cameras every 2nd frame), the operator's intended actions as labels, the
# auxiliary goal head, and the optimizer that gave the first successes on Ethernet (lr 1e-3, 4 flow
# samples per frame; docs/findings.md, 2026-12-18). A set of levers, not a validated recipe: 3000
# steps are about one epoch of this corpus, and the Ethernet runs that succeeded trained ~30 epochs.
#   dvc exp run $(python -m rlt.profiles corpus)
generate_demos: {label: intended}
generate_corpus: {episodes_critical: 200, episodes_full: 50, label: intended}
pretrain_vla: {use_corpus: true, train: {steps: 3000, lr: 0.001, flow_samples: 4, goal_weight: 1.0}}
