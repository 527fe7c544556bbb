# The issue-18 recipe so far: a pretraining corpus per task of operator episodes (200 critical + 50
# full-task, cameras every 2nd frame; the operator's intended actions, the default label) and the
# optimizer that fits it (lr 1e-3, 4 flow samples per frame, 5000 steps). On Ethernet a single-task
# VLA on the 50 demos + 200 critical corpus episodes, trained this way, succeeded in 11 of eval_base's
# 50 critical episodes (the default pipeline's base: 0/50; docs/findings.md, 2026-12-18). DART
# bursts and the goal head are off: neither helped (the BC ceiling with DART: 4/20 vs 8/20). Not yet
# run as this profile (multi-task, then the fine-tune), nor timed.
#   dvc exp run $(python -m rlt.profiles corpus)
generate_corpus: {episodes_critical: 200, episodes_full: 50, dart: {noise_std: 0.0}}
pretrain_vla: {use_corpus: true, train: {steps: 5000, lr: 0.001, flow_samples: 4}}
