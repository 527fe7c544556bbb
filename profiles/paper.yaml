# Closer to the paper's scale (days on 2 CPU cores; hours on a cluster, see docs/grid.md):
#   dvc exp run --queue $(python -m rlt.profiles paper) && dvc queue start -j 1
generate_demos: {episodes_critical: 200, episodes_full: 50}
# 2.5x the default corpus's 119,751 image frames: ~11 GB as uint8 in pretraining's memory
generate_corpus: {episodes_critical: 500, episodes_full: 125}
# Perception pretraining first (rlt.vla.perception): on single-task Ethernet it took the base from 20-23
# to 47-56 of 100 critical episodes, with goal conditioning (docs/findings.md, 2026-12-20, late night);
# on the charger it did not help (11 -> 4 of 100); not yet measured for the four-task generalist.
# Its full-task views: single-task Ethernet with 2000 of them and 200 full-task corpus episodes at 5000
# steps still never grasped (0/20 handed over; docs/findings.md, 2026-12-21); kept for the longer run.
# Grasp views (the hand moved off the part before the grasp), kept in the goal loss through the VLA's
# training (keep_batch): single-task Ethernet from scratch 23/100 critical and 22/100 full-task
# handoffs against 3/50 and 11/50 without keeping (docs/findings.md, 2026-12-21, afternoon).
pretrain_vla:
  train: {steps: 30000, goal_weight: 1.0}
  model: {goal_conditioning: true}
  perception: {steps: 10000, resets_critical: 6000, resets_full: 1000, grasp_views: 3000, keep_batch: 16}
finetune_vla: {train: {steps: 5000, alpha: 1.0}}  # the paper fine-tunes the VLA with its RL token
eval_base: {episodes_full: 50}
train_online:
  seeds: [0, 1, 2, 3, 4]
  task_rlt: {screw: {hidden_dims: [512, 512, 512]}}  # the paper's screw networks
  episodes_critical: 60
  episodes_full: {screw: 20, zip_tie: 20}
  eval_episodes: 50  # the paper's 50 evaluation episodes per task
ablations: {seeds: [0, 1, 2, 3, 4]}
baselines:
  tasks: [ethernet, charger, screw, zip_tie]
  seeds: [0, 1, 2, 3, 4]
  hil_serl: {episodes_critical: 60, eval_episodes: 50}
  pld: {episodes_critical: 60, eval_episodes: 50}
  dsrl: {episodes_critical: 60, eval_episodes: 50}
  dagger: {episodes_critical: 60, eval_episodes: 50}
