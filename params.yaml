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
  # Overrides of rlt.envs.teleop.TeleopConfig (the operator's own defaults apply otherwise),
  # e.g. noise_std, contact_speed, probe_prob, max_probes, pause_prob.
  teleop: {}
