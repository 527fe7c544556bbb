stages:
  generate_demos:
    foreach: ${generate_demos.tasks}
    do:
      cmd: python stages/generate_demos.py --task ${item}
      deps:
        - stages/generate_demos.py
        - rlt/config.py
        - rlt/data
        # rlt/envs, but only this task's module among the tasks: a change to another task's
        # file does not rerun this one (tests/test_demos.py checks the shared list is complete).
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
      params:  # every key that shapes the output; not `workers` (output is identical for any value) or `tasks`
        - generate_demos.seed
        - generate_demos.image_size
        - generate_demos.episodes_critical
        - generate_demos.episodes_full
        - generate_demos.stats_episodes
        - generate_demos.max_attempts_factor
        - generate_demos.teleop
        - generate_demos.label
      outs:
        - data/demos/${item}
        - reports/demos/${item}.json:
            cache: false

  generate_corpus:
    foreach: ${generate_corpus.tasks}
    do:
      cmd: python stages/generate_corpus.py --task ${item}
      deps:
        - stages/generate_corpus.py
        - stages/_common.py
        - rlt/config.py
        - rlt/data
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
      params:  # not `workers` (output is identical for any value) or `tasks`
        - generate_corpus.seed
        - generate_corpus.image_size
        - generate_corpus.episodes_critical
        - generate_corpus.episodes_full
        - generate_corpus.image_stride
        - generate_corpus.dart
        - generate_corpus.teleop
        - generate_corpus.label
      outs:
        - data/corpus/${item}
        - reports/corpus/${item}.json:
            cache: false

  demos_report:
    cmd: python stages/demos_report.py
    deps:
      - stages/demos_report.py
      # one per task in generate_demos.tasks (DVC cannot expand a list into deps)
      - reports/demos/ethernet.json
      - reports/demos/charger.json
      - reports/demos/screw.json
      - reports/demos/zip_tie.json
    params:
      - generate_demos.tasks
    outs:
      - reports/demos/metrics.json:
          cache: false

  pretrain_vla:
    # one stage per base VLA (pretrain_vla.bases): "generalist" on every task, or a task's own
    foreach: ${pretrain_vla.bases}
    do:
      cmd: python stages/pretrain_vla.py --base ${item}
      deps:
        - stages/pretrain_vla.py
        - rlt/utils.py
        - rlt/config.py
        - rlt/vla
        - rlt/data  # the demo dataset reader
        - stages/_common.py
        # one per task in pretrain_vla.tasks (DVC cannot expand a params list into deps); a task's
        # own base reads only its own
        - data/demos/ethernet
        - data/demos/charger
        - data/demos/screw
        - data/demos/zip_tie
        - data/corpus/ethernet
        - data/corpus/charger
        - data/corpus/screw
        - data/corpus/zip_tie
      params:
        - pretrain_vla
      outs:
        - data/vla/base/${item}.pt
        - reports/vla/pretrain/${item}.json:
            cache: false
      plots:
        - reports/vla/pretrain/${item}_loss.csv:
            cache: false
            x: step
            y: loss

  pretrain_resnet:
    cmd: python stages/pretrain_resnet.py
    deps:
      - stages/pretrain_resnet.py
      - stages/_common.py
      - rlt/vision/resnet10.py
      - rlt/vision/pretrain.py
      - rlt/utils.py
      # scene frames of every task in generate_demos.tasks (DVC cannot expand a params list into deps)
      - data/demos/ethernet
      - data/demos/charger
      - data/demos/screw
      - data/demos/zip_tie
    params:
      - pretrain_resnet
      - generate_demos.tasks
    outs:
      - data/vision/resnet10.pt
      - reports/vision/resnet10.json:
          cache: false
    plots:
      - reports/vision/loss.csv:
          cache: false
          x: step
          y: loss

  finetune_vla:
    foreach: ${generate_demos.tasks}
    do:
      cmd: python stages/finetune_vla.py --task ${item}
      deps:
        - stages/finetune_vla.py
        - rlt/utils.py
        - rlt/config.py
        - rlt/data/__init__.py
        - rlt/data/demos.py
        - rlt/vla
        - rlt/rl_token
        - stages/_common.py
        # the task's own base or the generalist (pretrain_vla.base_for): DVC runs this after every pretrain_vla stage
        - data/vla/base
        - data/demos/${item}
      params:
        - finetune_vla
        - pretrain_vla.bases  # which base the task starts from
      outs:
        - data/vla/${item}.pt
        - data/vla/${item}_rl_token.pt
        - reports/vla/${item}/metrics.json:
            cache: false
        # drawn by the top-level plots "fine-tune: L_ro" and "fine-tune: L_vla" (one series per task)
        - reports/vla/${item}/loss.csv:
            cache: false

  eval_base:
    foreach: ${generate_demos.tasks}
    do:
      cmd: python stages/eval_base.py --task ${item}
      deps:
        - stages/eval_base.py
        - rlt/eval/__init__.py
        - rlt/eval/metrics.py
        - rlt/eval/rollout.py
        - rlt/eval/vla_eval.py
        - rlt/utils.py
        - rlt/config.py
        - rlt/vla
        - rlt/rl  # rlt.rl.online: the evaluation seeds and the re-plan rendering helpers
        - rlt/rl_token
        - stages/_common.py
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
        - data/vla/${item}.pt
      params:
        - eval_base
      outs:
        - reports/base/${item}/episodes.parquet:
            cache: false
        - reports/base/${item}/metrics.json:
            cache: false

  warmup:
    foreach: ${train_online.tasks}
    do:
      cmd: python stages/warmup.py --task ${item}
      deps:
        - stages/warmup.py
        - stages/_common.py
        - rlt/__init__.py
        - rlt/config.py
        - rlt/utils.py
        - rlt/data/__init__.py
        - rlt/data/demos.py
        - rlt/eval/__init__.py
        - rlt/eval/rollout.py
        - rlt/rl
        - rlt/vla
        - rlt/rl_token
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
        - data/vla/${item}.pt
        - data/vla/${item}_rl_token.pt
      params:
        - warmup
        # the buffer stores discounted C-step returns of stride-spaced windows: its geometry
        - train_online.rlt.chunk
        - train_online.rlt.stride
        - train_online.rlt.gamma
      outs:
        - data/warmup/${item}/buffer.pt
        - reports/warmup/${item}.json:
            cache: false

  train_autonomy:
    # the learned handoff and reward (issue 21), per task in autonomy.tasks; a failed check is a
    # result in the json and the model files, not a failed stage (a learned RL run refuses the model)
    foreach: ${autonomy.tasks}
    do:
      cmd: python stages/train_autonomy.py --task ${item}
      deps:
        - stages/train_autonomy.py
        - stages/_common.py
        - rlt/autonomy
        - rlt/config.py
        - rlt/utils.py
        - rlt/data/__init__.py
        - rlt/data/demos.py
        - rlt/data/collect.py  # the episodes' seed streams
        - rlt/eval/__init__.py
        - rlt/eval/probes.py  # the near-miss policies
        - rlt/vla
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
        - data/vla/${item}.pt
      params:  # not `tasks` (which stages exist)
        - autonomy.seed
        - autonomy.train_full
        - autonomy.train_critical
        - autonomy.heldout_full
        - autonomy.heldout_critical
        - autonomy.near_miss_train
        - autonomy.near_miss_heldout
        - autonomy.stride
        - autonomy.hold_steps
        - autonomy.classifier
        - autonomy.handoff
        - autonomy.reward
        - autonomy.threads
      outs:
        - data/autonomy/${item}/handoff.pt
        - data/autonomy/${item}/reward.pt
        - reports/autonomy/${item}.json:
            cache: false

  train_online:
    matrix:
      task: ${train_online.tasks}
      seed: ${train_online.seeds}
    cmd: python stages/train_online.py --task ${item.task} --seed ${item.seed}
    deps:
      - stages/train_online.py
      - stages/_common.py
      - rlt/runs.py
      - rlt/__init__.py
      - rlt/config.py
      - rlt/utils.py
      - rlt/data/__init__.py
      - rlt/data/demos.py
      - rlt/eval/__init__.py
      - rlt/eval/rollout.py
      - rlt/eval/metrics.py
      - rlt/rl
      - rlt/vla
      - rlt/rl_token
      - rlt/autonomy  # train_online.handoff / reward: learned
      - rlt/envs/__init__.py
      - rlt/envs/base.py
      - rlt/envs/fixtures.py
      - rlt/envs/geometry.py
      - rlt/envs/registry.py
      - rlt/envs/scene.py
      - rlt/envs/teleop.py
      - rlt/envs/tasks/__init__.py
      - rlt/envs/tasks/${item.task}.py
      - data/vla/${item.task}.pt
      - data/vla/${item.task}_rl_token.pt
      - data/warmup/${item.task}/buffer.pt
      # the learned handoff and reward (read only when train_online.handoff / reward is learned):
      # the folder of every train_autonomy stage's models, so DVC runs those first (DVC cannot
      # name data/autonomy/<task> here: autonomy.tasks need not hold every train_online task)
      - data/autonomy
    params:
      - train_online
    outs:
      # The checkpoint is `persist: true` so that a killed `dvc repro` resumes instead of DVC
      # deleting it before the rerun. DESIGN.md's pitfall: persist alone would also resume a
      # finished run after a param changed. train_online keys the checkpoint by a hash of the
      # full train_online section + task + seed + VLA/RL-token/warmup hashes and starts fresh
      # (logging it) on any mismatch, so a persisted checkpoint is only ever resumed by the run
      # it belongs to. `cache: false`: a replay buffer per run would bloat the DVC cache, and a
      # persist output gets no run-cache anyway (a flipped-back param reruns; results are
      # deterministic, so it reproduces the same rows).
      - data/runs/rlt/${item.task}/${item.seed}/checkpoint.pt:
          persist: true
          cache: false
      - data/runs/rlt/${item.task}/${item.seed}/episodes.parquet:
          cache: false
      - data/runs/rlt/${item.task}/${item.seed}/eval.parquet:
          cache: false
      # an out, not a DVC metric: data/ is git-ignored, so `dvc metrics show` in a clone could not
      # load it; the results are reports/metrics/headline.json (the evaluate stage)
      - data/runs/rlt/${item.task}/${item.seed}/metrics.json:
          cache: false

  evaluate:
    cmd: python stages/evaluate.py
    deps:
      - stages/evaluate.py
      - stages/_common.py
      - rlt/runs.py
      - rlt/eval/aggregate.py
      - rlt/eval/metrics.py
      # folders holding other stages' outputs: DVC links this stage after every eval_base,
      # train_online, baselines and ablations stage that writes into them
      - reports/base
      - data/runs/rlt
      - data/runs/ablations
      - data/runs/baselines
    outs:
      - reports/metrics/episodes.parquet:
          cache: false
      - reports/metrics/per_seed.csv:
          cache: false
      - reports/metrics/summary.csv:
          cache: false
      # every cell of the report's tables (tests/test_report.py checks the README against it)
      - reports/metrics/summary.json:
          cache: false
      # drawn by the top-level plots "learning curves: ..." (one panel per task, a series per method)
      - reports/metrics/curves.csv:
          cache: false
      # where the base VLA's eval_base episodes end, per task (the report's base-VLA table)
      - reports/metrics/base_vla.json:
          cache: false
    metrics:
      # what `dvc metrics show` / `dvc exp show` print: success and throughput per task x setting x method
      - reports/metrics/headline.json:
          cache: false

  videos:
    # every task with an RLT run (each GIF films that task's run); report.video_tasks is unused
    foreach: ${train_online.tasks}
    do:
      cmd: python stages/videos.py --task ${item} --seed ${report.video_seed}
      deps:
        - stages/videos.py
        - stages/_common.py
        - rlt/report/media.py
        - rlt/report/videos.py
        - rlt/eval/__init__.py
        - rlt/eval/rollout.py
        - rlt/eval/vla_eval.py
        - rlt/rl
        - rlt/vla
        - rlt/rl_token
        - rlt/envs/__init__.py
        - rlt/envs/base.py
        - rlt/envs/fixtures.py
        - rlt/envs/geometry.py
        - rlt/envs/registry.py
        - rlt/envs/scene.py
        - rlt/envs/teleop.py
        - rlt/envs/tasks/__init__.py
        - rlt/envs/tasks/${item}.py
        - data/vla/${item}.pt
        - data/vla/${item}_rl_token.pt
        - data/runs/rlt/${item}/${report.video_seed}/checkpoint.pt
      params:
        - report.video_seed
        - eval_base.execute_steps
        - train_online.env
      outs:
        - reports/videos/${item}_base.gif:
            cache: false
        - reports/videos/${item}_rlt.gif:
            cache: false

  task_stills:
    cmd: python stages/task_stills.py
    deps:
      - stages/task_stills.py
      - rlt/report/media.py
      - rlt/report/figures.py
      - rlt/envs
    outs:
      - reports/tasks:
          cache: false

  report:
    cmd: python stages/report.py
    deps:
      - stages/report.py
      - rlt/report
      - reports/metrics/episodes.parquet
      - reports/metrics/summary.json
      - reports/metrics/curves.csv
      - reports/metrics/base_vla.json
      - reports/videos
      - reports/tasks
      - reports/autonomy  # the learned handoff and reward's checks (figure autonomy.png), every train_autonomy task
      # teleop medians (the speed figure's fallback), one per task in generate_demos.tasks
      - reports/demos/ethernet.json
      - reports/demos/charger.json
      - reports/demos/screw.json
      - reports/demos/zip_tie.json
      # teleop critical-phase durations (Fig. speed), one per task in generate_demos.tasks
      - data/demos/ethernet/meta/episodes.jsonl
      - data/demos/charger/meta/episodes.jsonl
      - data/demos/screw/meta/episodes.jsonl
      - data/demos/zip_tie/meta/episodes.jsonl
    outs:
      - reports/figures:
          cache: false
      - reports/README.md:
          cache: false

  ablations:
    matrix:
      variant: ${ablations.run}
      seed: ${ablations.seeds}
    cmd: python stages/ablations.py --variant ${item.variant} --seed ${item.seed}
    deps:
      - stages/ablations.py
      - stages/_common.py
      - rlt/runs.py
      - rlt/ablations.py
      - rlt/vision
      - rlt/__init__.py
      - rlt/config.py
      - rlt/utils.py
      - rlt/data/__init__.py
      - rlt/data/demos.py
      - rlt/eval/__init__.py
      - rlt/eval/rollout.py
      - rlt/eval/metrics.py
      - rlt/rl
      - rlt/vla
      - rlt/rl_token
      - rlt/envs/__init__.py
      - rlt/envs/base.py
      - rlt/envs/fixtures.py
      - rlt/envs/geometry.py
      - rlt/envs/registry.py
      - rlt/envs/scene.py
      - rlt/envs/teleop.py
      - rlt/envs/tasks/__init__.py
      - rlt/envs/tasks/${ablations.task}.py
      - data/vla/${ablations.task}.pt
      - data/vla/${ablations.task}_rl_token.pt
      - data/warmup/${ablations.task}/buffer.pt
      - data/vision/resnet10.pt
    params:
      - train_online
      - ablations
    outs:
      # persist + params-hash-keyed resume, as train_online (see there)
      - data/runs/ablations/${item.variant}/${ablations.task}/${item.seed}/checkpoint.pt:
          persist: true
          cache: false
      - data/runs/ablations/${item.variant}/${ablations.task}/${item.seed}/episodes.parquet:
          cache: false
      - data/runs/ablations/${item.variant}/${ablations.task}/${item.seed}/eval.parquet:
          cache: false
      - data/runs/ablations/${item.variant}/${ablations.task}/${item.seed}/metrics.json:
          cache: false

  baselines:
    matrix:
      method: ${baselines.run}
      task: ${baselines.tasks}
      seed: ${baselines.seeds}
    cmd: python stages/baselines.py --method ${item.method} --task ${item.task} --seed ${item.seed}
    deps:
      - stages/baselines.py
      - stages/_common.py
      - rlt/runs.py
      - rlt/baselines
      - rlt/vision
      - rlt/__init__.py
      - rlt/config.py
      - rlt/utils.py
      - rlt/data/__init__.py
      - rlt/data/demos.py
      - rlt/eval/__init__.py
      - rlt/eval/rollout.py
      - rlt/eval/metrics.py
      - rlt/eval/vla_eval.py
      - rlt/rl
      - rlt/vla
      - rlt/rl_token
      - rlt/envs/__init__.py
      - rlt/envs/base.py
      - rlt/envs/fixtures.py
      - rlt/envs/geometry.py
      - rlt/envs/registry.py
      - rlt/envs/scene.py
      - rlt/envs/teleop.py
      - rlt/envs/tasks/__init__.py
      - rlt/envs/tasks/${item.task}.py
      # every method's inputs (each reads only its own: HIL-SERL no VLA, DAgger no RL token)
      - data/vla/${item.task}.pt
      - data/vla/${item.task}_rl_token.pt
      - data/demos/${item.task}
      - data/vision/resnet10.pt
    params:
      # only this method's section: tuning DSRL does not rerun DAgger
      - baselines.${item.method}
    outs:
      - data/runs/baselines/${item.method}/${item.task}/${item.seed}/episodes.parquet:
          cache: false
      - data/runs/baselines/${item.method}/${item.task}/${item.seed}/eval.parquet:
          cache: false
      - data/runs/baselines/${item.method}/${item.task}/${item.seed}/policy.pt:
          cache: false
      - data/runs/baselines/${item.method}/${item.task}/${item.seed}/metrics.json:
          cache: false

# Views across stages: `dvc plots show` / `dvc plots diff`. The learning curves use a small
# Vega-Lite template (one panel per task and setting, one colour per method, one dash per
# revision); the fine-tune losses one colour per task (L_ro on a log scale), one dash per revision.
plots:
  - "learning curves: success rate":
      template: rlt/report/dvc_templates/by_task.json
      x: data_minutes
      y:
        reports/metrics/curves.csv: success_rate
      x_label: minutes of critical-phase data (warmup included)
      y_label: success rate (mean over seeds)
  - "learning curves: throughput per 10 min":
      template: rlt/report/dvc_templates/by_task.json
      x: data_minutes
      y:
        reports/metrics/curves.csv: throughput_per_10min
      x_label: minutes of critical-phase data (warmup included)
      y_label: successes / 10 min (mean over seeds)
  # one file per task in generate_demos.tasks (DVC cannot expand a params list here)
  - "fine-tune: L_ro (RL-token reconstruction)":
      template: rlt/report/dvc_templates/by_file_log.json
      x: step
      y:
        reports/vla/ethernet/loss.csv: loss_ro
        reports/vla/charger/loss.csv: loss_ro
        reports/vla/screw/loss.csv: loss_ro
        reports/vla/zip_tie/loss.csv: loss_ro
      y_label: L_ro
  - "fine-tune: L_vla (flow matching)":
      template: rlt/report/dvc_templates/by_file.json
      x: step
      y:
        reports/vla/ethernet/loss.csv: loss_vla
        reports/vla/charger/loss.csv: loss_vla
        reports/vla/screw/loss.csv: loss_vla
        reports/vla/zip_tie/loss.csv: loss_vla
      y_label: L_vla
