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
  # the recorded action: "intended", the operator's motion before its hand's white noise and drift,
  # or "executed", what its hand did (the env executes the noisy one either way). The executed one
  # carries the hand's drifting bias, which the state partly reveals, so a clone of it corrects less:
  # with perfect state, re-planning every 10 steps, 15/20 vs 11/20 Ethernet and 12/20 vs 9/20 charger
  # critical successes (benchmarks/bc_ceiling.py, docs/findings.md, 2026-12-18).
  label: intended

# The pretraining corpus (issue 18): many operator episodes per task, beside the demos, for the
# generalist's pretraining (pi0.6's broad robot data in miniature; the paper's per-task demos are
# 1-10 hours, these 200 + 50 episodes per task are ~10-20 min of robot time). On Ethernet, 200
# critical corpus episodes beside the 50 demos took a single-task VLA from 3/20 to 7/20 critical
# successes on eval_base's first 20 seeds, 11/50 on all 50 (docs/findings.md, 2026-12-18). The
# four-task generalist below, pretrained on all of it, did not: 0/50, 0/50, 0/50, 1/50 (night).
generate_corpus:  # rlt.data.corpus.CorpusConfig: the pretraining corpus (stands in for pi0.6's broad robot data)
  tasks: [ethernet, charger, screw, zip_tie]  # dvc.yaml foreach runs one stage per task
  seed: 0  # its own seed stream ("corpus"): never the demos' or the statistics' episodes
  image_size: 64
  episodes_critical: 200  # per task; every episode is kept (the operator labels each state)
  episodes_full: 50  # full-task episodes: the approach and grasp the base must learn to hand over
  image_stride: 2  # cameras on every 2nd frame (rendering is most of an episode's cost)
  # rlt.data.collect.DartConfig: bursts of drift on the executed action; the operator's is recorded.
  # Off (noise_std 0): with perfect state the clone of a DART corpus did worse (4/20 vs 8/20 at C = 10)
  dart:
    noise_std: 0.0
    tau: 0.1
    burst_rate: 0.5
    burst_seconds: 0.3
    contact_scale: 0.5
  teleop: {}
  label: intended  # as generate_demos.label
  workers: 2

pretrain_vla:  # rlt.vla.recipes.PretrainConfig
  tasks: [ethernet, charger, screw, zip_tie]  # multi-task, language-conditioned generalist
  # The base VLAs (dvc.yaml runs one pretrain_vla stage each; finetune_vla starts a task from its own
  # base when listed, else from the generalist): "generalist", pi0's recipe, and/or task names, one
  # base per task on its own demos and corpus. Single-task bases seated more plugs than the four-task
  # generalist on Ethernet (7/20 vs 0/20 critical at 5000 vs 6000 steps, docs/findings.md, 2026-12-18,
  # night) but cost about a training run per task; the paper profile makes them.
  bases: [generalist]
  use_corpus: true  # also train on data/corpus/<task>: pi0's recipe, a long generalist pretraining
  model: {}  # rlt.vla.model.VLAConfig overrides (defaults: d=128, 4 layers, 64x64, H=50, 10 flow steps)
  train:  # rlt.vla.train.TrainConfig
    # The VLA under-fits (docs/findings.md, issue 18): lr 1e-3 and 4 flow samples per frame took the
    # fit of the operator's translation on unseen resets from ~0.5 to ~0.8-1 (3e-4 and 1 sample).
    steps: 6000
    batch_size: 32
    lr: 0.001
    flow_samples: 4  # (noise, t) draws per frame per backbone pass (the expert is ~1/5 of the cost)
    seed: 0
    log_every: 50
    progress: true
    goal_weight: 0.0  # auxiliary goal-offset loss (VLA.goal_loss): did not help (docs/findings.md)
  # Two threads: in the default pipeline little runs beside it (the downstream stages need its output),
  # and the stage sets OMP_WAIT_POLICY=PASSIVE, so a busy process beside it costs ~20 % rather than
  # OpenMP's spin-waits' 2x (one step: 222 ms alone and 381 ms beside a busy process, against 320 and
  # 312 ms on one thread; docs/speed.md, 2026-12-18).
  threads: 2

finetune_vla:  # rlt.rl_token.finetune.FinetuneConfig (per task; Alg. 1 lines 1-3)
  rl_token: {}  # rlt.rl_token.model.RLTokenConfig overrides (defaults: 2+2 layers, width 128, context dropout 0.9)
  train:
    # alpha 0: the VLA stays the pretrained generalist and only the RL token trains (the paper's
    # fine-tuning of the VLA is optional, Alg. 1 line 2), to put the 2-core budget into pretraining:
    # a fine-tune step with alpha 1 costs ~0.43 s, an RL-token-only step on cached embeddings ~0.15 s.
    # On Ethernet (20 episodes each) the generalist seated 0/20, fine-tuned with alpha 1 on the demos
    # 0-1/20 (1500 steps, lr 1e-4 / 3e-4), on demos + corpus 3/20 (2000 steps, lr 3e-4): within
    # chance of each other (docs/findings.md, 2026-12-18, night).
    alpha: 0.0
    steps: 1500  # paper: 2000-10000 on real robot data
    flow_samples: 4  # used only with alpha > 0
    batch_size: 32
    lr: 0.0001  # the VLA's (alpha > 0)
    rl_token_lr: 0.0003
    # Not set here (TrainConfig defaults): finetune_backbone (true) and rl_token_batch_size (0 = all).
    # With alpha 1, finetune_backbone: false (the expert alone on cached backbone embeddings) and
    # rl_token_batch_size: 8 ran 257 s per task instead of ~670 s, but on a base pretrained on the
    # demos alone the fine-tuned base fell to ethernet 0.16 and charger 0.02 critical success.
    seed: 0
    log_every: 50
    progress: true
  heldout_frac: 0.1  # demo episodes held out for the RL-token diagnostics
  diagnostics_samples: 512
  threads: 1  # one thread: with a second busy process, 2 OpenMP threads ran 30x slower (spin-waits)

eval_base:  # rlt.eval.vla_eval.EvalBaseConfig
  # Seeds: the first 50 (20) of rlt.rl.online.evaluation_seeds, the same episodes RLT's final round uses
  episodes_critical: 50  # paper: 50 evaluation episodes per task
  episodes_full: 20
  # chunk prefix executed open loop before re-planning: 10 = RLT's C (RLT's reference re-plans every
  # 10 steps); at 20 the base was handicapped (zip tie 0.08 vs 0.18 at 10 over 50 seeds, issue 19)
  execute_steps: 10
  # the cadence before the critical-phase detector fires (full task: reach, grasp, carry), where the
  # base drives in RLT's episodes too (train_online.approach_execute_steps): a clone of the operator
  # from the exact state reached the critical phase in 42 of 50 full-task episodes re-planning every
  # 5 steps, 17 of 50 every 10 (benchmarks/bc_ceiling.py --setting full); the best full-task VLA
  # handed over in 67 of 100 every 2 steps, 51 of 100 every 5 (docs/findings.md, 2026-12-21, night)
  approach_execute_steps: 2
  # the base at its best too: the critical phase again re-planning every 2 steps (same seeds; in
  # metrics.json's critical_by_cadence, not in the episode rows RLT is compared with): single-task
  # Ethernet VLAs seated 173/350 tuning episodes at 2 against 125/350 at 10 (docs/findings.md, 2026-12-21, night)
  also_execute_steps: [2]
  workers: 2

warmup:  # rlt.rl.online.WarmupConfig (per task; Alg. 1 "t < N_warm"); buffer geometry from train_online.rlt
  steps: 5000  # N_warm control steps of frozen-VLA reference chunks (100 s of robot data)
  setting: critical
  seed: 0
  env: {}  # rlt.envs.base.EnvConfig overrides
  threads: 1

train_online:  # rlt.rl.online.TrainOnlineConfig (DVC matrix: task x seed); sized for ~5-10 min per run on one core
  tasks: [ethernet, charger, screw, zip_tie]
  # One seed per online run keeps the default `dvc repro` within ~90 min on 2 cores; 3 seeds
  # (the reported intervals): dvc exp run $(python -m rlt.profiles three_seeds)
  seeds: [0]
  rlt:  # rlt.rl.config.RLTConfig overrides (state_dim and seed are set by the run)
    chunk: 10  # C: RL action chunk (paper)
    stride: 2  # chunk subsampling stride (paper)
    gamma: 0.99  # per control step; a chunk backs up gamma^n
    warmup_steps: 5000  # = warmup.steps: the warmup stage's buffer already holds them (topped up if short)
    utd_ratio: 5
    batch_size: 256
    # beta: BC weight on ||a - ref||^2 (summed over the 14 dims, mean over the C steps). Ethernet,
    # seed 0, 20 episodes, final eval on 10 seeds: beta 0.1 collapsed (0/10, the actor drifted
    # ~0.3 per dim from the reference and failed), beta 1.0 0/10 after 10 episodes, beta 5.0 7/10
    # (base 4/10 on the same seeds). One seed: a first measurement, not a tuned value.
    beta: 5.0
    # fp32, so results do not depend on the CPU that made them. bf16 autocast (true) is ~1.5x faster
    # only on a CPU with native bf16 (AVX512_BF16/AMX) and ~12x *slower* on AVX2-only CPUs (2.8 vs 35
    # updates/s, 2026-12-18); there the agent warns and runs fp32 anyway (rlt/rl/precision.py).
    bf16_autocast: false
    # x normalization: per-feature standardization with statistics from the warmup data, frozen for
    # the run (layer_norm = the old per-sample LayerNorm over x, which erased the proprio's scale)
    state_norm: standardize
  # task -> rlt overrides. The paper uses 3x512 networks for screw ({screw: {hidden_dims: [512, 512, 512]}});
  # that is ~4x the learner cost per update, i.e. a ~30 min screw run here, so it is left off by default.
  task_rlt: {}
  episodes_critical: 20  # training episodes from the critical-phase reset
  episodes_full: {screw: 5, zip_tie: 5}  # then full-task episodes with the critical-phase handoff (paper App.)
  initial_updates: 500  # learner updates on the warmup data before the actor first acts
  execute_steps: 10  # base-VLA chunk prefix before re-planning (= eval_base's, RLT's C)
  approach_execute_steps: 2  # the base's cadence in the full task before the handoff (= eval_base's)
  eval_every: 5  # training episodes between evaluation rounds (plus one at the end)
  eval_episodes: 10  # deterministic-actor episodes per intermediate round: the first 10 of eval_base's seeds
  # The final round: every setting of the schedule on eval_base's seeds and counts, so RLT and the
  # base (base_paired) are compared on the same 50 critical / 20 full-task episodes.
  final_eval_episodes: 50
  final_eval_episodes_full: 20
  # Hyperparameter tuning (beta, network sizes, 3x512 for screw) is done with eval_seed_set: tuning:
  # evaluation episodes from rlt.rl.online.TUNING_SEED_BASE (5,000,000 + setting base + i) and run
  # seeds 100-199, a range no reported number uses (reported: run seeds 0-2, env seeds
  # EVAL_SEED_OFFSET + 0..49 critical / 100,000 + 0..19 full). The beta above was chosen before this
  # rule, on the reported seeds: to be re-chosen on the tuning range (issue 19).
  eval_seed_set: report
  checkpoint_every: 5
  interventions:  # rlt.rl.interventions.InterventionConfig
    enabled: true
    patience_chunks: 6  # 1.2 s without 1 mm of progress -> the operator takes over
    min_progress: 0.001
    max_regress: 0.01  # progress 1 cm below the best so far = going wrong -> take over
    takeover_chunks: 3
    max_steps_per_episode: 120  # operator budget per episode (2.4 s)
  env: {}
  teleop: {}
  threads: 1
  # Where the full task's handoff and the sparse +1 come from (issue 21): "detector", the env's
  # privileged critical-phase and success detectors, or "learned", the train_autonomy stage's
  # models (data/autonomy/<task>/), refused when they failed their checks; evaluation always scores
  # with the success detector. For a task in autonomy.tasks, e.g. (docs/autonomy.md):
  #   dvc exp run -S train_online.handoff=learned -S train_online.reward=learned -S 'train_online.tasks=[ethernet]'
  handoff: detector
  reward: detector

autonomy:  # rlt.autonomy.pipeline.AutonomyConfig: the learned handoff and reward per task (stage train_autonomy)
  tasks: [ethernet]  # dvc.yaml foreach; a learned train_online run needs its task here
  seed: 0  # operator episodes on the teleop-statistics seeds (the demos, so the VLA, never saw them)
  # operator episodes to train on / hold out, and near misses (scripted policies pressing on the rim):
  # ~2 min per task on one core (docs/autonomy.md)
  train_full: 20
  train_critical: 10
  heldout_full: 10
  heldout_critical: 5
  near_miss_train: 10
  near_miss_heldout: 5
  # control steps between frames: the handoff is checked at the re-plan cadence it runs at
  # (train_online.approach_execute_steps; a learned run refuses another), the reward at RL's rlt.stride.
  # Every 5 steps instead, the reward's held-out precision was 0.86 (< 0.9: refused) against 0.93 here.
  stride: 2
  hold_steps: 25  # the hands hold still this long after a success: its positive frames
  classifier: {}  # rlt.autonomy.classifiers.ClassifierConfig overrides (MLP head on the frozen VLA's features)
  handoff: {}  # rlt.autonomy.handoff.HandoffConfig: threshold 0.5, 3 consecutive re-plans, check limits
  reward: {}  # rlt.autonomy.reward.RewardConfig: threshold 0.5, check floors precision 0.9, recall 0.5
  threads: 1

report:  # the videos and report stages
  video_tasks: [ethernet]  # base VLA vs RLT GIFs (one evaluation episode each)
  video_seed: 0  # the RLT run whose actor is filmed

ablations:  # rlt/ablations.py: variants of train_online (same loop, a few keys each), on one task
  task: ethernet
  run: [rlt_no_rl_token, rlt_no_chunk, rlt_no_bc, rlt_no_pass_through, rlt_no_interventions]  # DVC matrix
  seeds: [0]  # DVC matrix (three_seeds profile: [0, 1, 2])
  variants:
    rlt_no_rl_token: {state: resnet10}  # x = frozen ResNet-10 features + proprio (own warmup data)
    # C=1: utd 2 per control step ~ RLT's 2.5 (5 per stride-2 transition); the VLA reference is
    # sampled every 10 steps (querying it at 50 Hz is what the paper calls infeasible)
    rlt_no_chunk: {state: resnet10, rlt: {chunk: 1, stride: 1, utd_ratio: 2}}
    rlt_no_bc: {rlt: {beta: 0.0}}
    rlt_no_pass_through: {rlt: {use_reference_in_actor: false}}
    # not in the paper (issue 19): the operator never takes over, so RL's own share of the gain is known
    rlt_no_interventions: {interventions: {enabled: false}}

pretrain_resnet:  # rlt.vision.pretrain.ResNetPretrainConfig: stands in for ImageNet pretraining (no downloads)
  steps: 400  # SimCLR steps at batch 64 x 2 views, ~2.3 min on a free core
  seed: 0
  threads: 1

baselines:  # rlt/baselines/runner.py: DVC matrix method x task x seed, RLT's env, interventions and budget
  # Issue 19's protocol, the code defaults of every method (rlt/baselines/common.py): evaluation on
  # rlt.rl.online.evaluation_seeds (eval_base's episodes), intermediate rounds of eval_episodes: 10,
  # a final round of final_eval_episodes: 50 (RLT's final round; baselines train and evaluate from the
  # critical-phase reset only, so no full-task round); PLD's and DAgger's VLA re-plan every
  # execute_steps: 10 (= train_online.execute_steps and eval_base's); x standardized per feature
  # (DSRL, and sac.state_norm: standardize for HIL-SERL / PLD) with statistics from the data before
  # learning starts (warmup, demos, Cal-QL base rollouts), frozen and saved with the agent.
  run: [hil_serl, pld, dsrl, dagger]
  tasks: [ethernet]  # the paper compares baselines on Ethernet
  seeds: [0]  # three_seeds profile: [0, 1, 2]
  hil_serl: {}  # rlt.baselines.hil_serl.HILSERLConfig overrides
  # PLD: 20 base-policy rollouts for the Cal-QL critic (paper: 50), for compute: 50 add ~5 min per run here
  pld: {pretrain_episodes: 20}
  dsrl: {}  # rlt.baselines.dsrl.DSRLConfig overrides (noise_scale 0.5: measured, see rlt/baselines/dsrl.py)
  dagger: {}  # rlt.baselines.dagger.DAggerConfig overrides
