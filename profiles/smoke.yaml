# Every stage for real on tiny settings (a few minutes on 2 cores):
#   dvc exp run --temp $(python -m rlt.profiles smoke)
generate_demos: {image_size: 32, episodes_critical: 2, episodes_full: 1, stats_episodes: 2}
generate_corpus: {image_size: 32, episodes_critical: 1, episodes_full: 1}
pretrain_vla:
  model: {image_size: 32, d_model: 32, n_layers: 1, n_heads: 2, expert_d_model: 32, expert_layers: 1,
          expert_heads: 2, stem_channels: 8, num_flow_steps: 2}
  train: {steps: 6, batch_size: 4, log_every: 2, progress: false}
  threads: 1
pretrain_resnet: {steps: 4, batch_size: 8, render_episodes: 0, eval_images: 16, eval_every: 2, log_every: 2,
                  model: {width: 8, image_size: 32}}
finetune_vla:
  rl_token: {width: 32, token_dim: 16, n_heads: 2, enc_layers: 1, dec_layers: 1}
  train: {steps: 4, batch_size: 4, log_every: 2, progress: false}
  heldout_frac: 0.5
  diagnostics_samples: 8
eval_base: {episodes_critical: 2, episodes_full: 1, workers: 1}
warmup: {steps: 60}
train_online:
  seeds: [0]
  rlt: {hidden_dims: [32, 32], batch_size: 32, utd_ratio: 1, warmup_steps: 60, replay_capacity: 5000}
  episodes_critical: 2
  episodes_full: {screw: 1, zip_tie: 1}
  initial_updates: 20
  eval_every: 2
  eval_episodes: 1
  final_eval_episodes: 1
  final_eval_episodes_full: 1
  env: {critical_time_limit: 1.0, full_time_limit: 3.0}
ablations: {seeds: [0]}
autonomy: {train_full: 1, train_critical: 1, heldout_full: 1, heldout_critical: 0, near_miss_train: 1,
           near_miss_heldout: 1, hold_steps: 20, classifier: {hidden: 16, steps: 20}}
baselines:
  seeds: [0]
  hil_serl: {demo_episodes: 1, episodes_critical: 1, initial_updates: 10, eval_every: 1, eval_episodes: 1, final_eval_episodes: 1,
             image_size: 32, sac: {hidden_dims: [32, 32], batch_size: 16}, env: {critical_time_limit: 1.0}}
  pld: {pretrain_episodes: 1, pretrain_updates: 10, episodes_critical: 1, eval_every: 1, eval_episodes: 1, final_eval_episodes: 1,
        sac: {hidden_dims: [32, 32], batch_size: 16}, env: {critical_time_limit: 1.0}}
  dsrl: {episodes_critical: 1, warmup_steps: 60, initial_updates: 10, eval_every: 1, eval_episodes: 1, final_eval_episodes: 1,
         hidden_dims: [32, 32], batch_size: 16, utd_ratio: 1, env: {critical_time_limit: 1.0}}
  dagger: {episodes_critical: 1, finetune_steps: 2, finetune_batch_size: 4, eval_episodes: 1, final_eval_episodes: 1,
           env: {critical_time_limit: 1.0}}
