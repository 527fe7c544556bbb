# Closer to the paper's scale (days on 2 CPU cores; hours on a cluster, see docs/grid.md):
#   dvc exp run --queue $(python -m rlt.profiles paper) && dvc queue start -j 1
generate_demos: {episodes_critical: 200, episodes_full: 50}
# 2.5x the default corpus's 119,751 image frames: ~11 GB as uint8 in pretraining's memory
generate_corpus: {episodes_critical: 500, episodes_full: 125}
# One base VLA per task (pretrain_vla.bases; its own demos and corpus), the recipe that measured best here:
# single-task Ethernet bases with goal conditioning, perception pretraining on reset and mouth views and those
# views kept in the goal loss seated 96/200 critical episodes against 91/300 with reset views alone (5000
# steps, 50 demos + 200 corpus episodes; docs/findings.md, 2026-12-21, night), where the four-task generalist
# of the default seats 0-1/50. Grasp views (the hand moved off the part before the grasp), kept the same way,
# took a single-task Ethernet base's full-task hand-overs from 11/50 to 22/100 (2026-12-21, afternoon).
# Mouth views exist for Ethernet and the charger (the tasks with an opening); screw and zip tie get the rest.
pretrain_vla:
  bases: [ethernet, charger, screw, zip_tie]
  train: {steps: 10000, goal_weight: 1.0}
  model: {goal_conditioning: true}
  perception: {steps: 3000, resets_critical: 6000, grasp_views: 3000, mouth_views: 3000, keep_batch: 16}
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
