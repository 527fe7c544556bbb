# One section per stage; each is loaded into a typed dataclass (rlt/config.py) and checked
# before the stage does any work: unknown keys and wrong types are errors.

generate_demos:  # rlt.data.collect.DemosConfig
  tasks: [ethernet, charger, screw, zip_tie]  # dvc.yaml foreach runs one stage per task
  seed: 0  # base seed; stats and demo episodes draw disjoint seed streams from it
  image_size: 64  # square RGB per camera (base, left_wrist, right_wrist)
  episodes_critical: 40  # successful demos saved from the critical-phase reset
  episodes_full: 10  # successful demos saved from the full-task (home) reset
  stats_episodes: 50  # unrendered teleop episodes per setting for the teleop statistics
  max_attempts_factor: 3.0  # stop after this many x the requested demos (failed takes are discarded)
  workers: 2  # episode processes; outputs are identical for any value
  # Overrides of rlt.envs.teleop.TeleopConfig (the operator's own defaults apply otherwise),
  # e.g. noise_std, contact_speed, probe_prob, max_probes, pause_prob.
  teleop: {}

pretrain_vla:  # rlt.vla.recipes.PretrainConfig
  tasks: [ethernet, charger, screw, zip_tie]  # multi-task, language-conditioned generalist
  model: {}  # rlt.vla.model.VLAConfig overrides (defaults: d=128, 4 layers, 64x64, H=50, 10 flow steps)
  train:  # rlt.vla.train.TrainConfig
    steps: 1500
    batch_size: 32
    lr: 0.0003
    seed: 0
    log_every: 50
    progress: true
  threads: 2

finetune_vla:  # rlt.vla.recipes.FinetuneConfig (per task; Alg. 1 lines 1-3)
  rl_token: {}  # rlt.rl_token.model.RLTokenConfig overrides (defaults: 2+2 layers, width 128, context dropout 0.9)
  train:
    steps: 600  # paper: 2000-10000 on real robot data; sized for 2 CPU cores here
    batch_size: 32
    lr: 0.0001
    rl_token_lr: 0.0003
    alpha: 1.0  # weight of L_vla (0 = VLA frozen, only the RL token trains)
    seed: 0
    log_every: 50
    progress: true
  heldout_frac: 0.1  # demo episodes held out for the RL-token diagnostics
  diagnostics_samples: 512
  threads: 2

eval_base:  # rlt.eval.vla_eval.EvalBaseConfig
  episodes_critical: 50  # paper: 50 evaluation episodes per task
  episodes_full: 20
  execute_steps: 20  # chunk prefix executed open loop before re-planning
  workers: 2
