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
      params:
        - generate_demos
      outs:
        - data/demos/${item}
      metrics:
        - reports/demos/${item}.json:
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
    metrics:
      - reports/demos/metrics.json:
          cache: false

  pretrain_vla:
    cmd: python stages/pretrain_vla.py
    deps:
      - stages/pretrain_vla.py
      - rlt/utils.py
      - rlt/config.py
      - rlt/vla
      - rlt/rl_token
      - stages/_common.py
      # one per task in pretrain_vla.tasks (DVC cannot expand a params list into deps)
      - data/demos/ethernet
      - data/demos/charger
      - data/demos/screw
      - data/demos/zip_tie
    params:
      - pretrain_vla
    outs:
      - data/vla/base.pt
    metrics:
      - reports/vla/pretrain.json:
          cache: false
    plots:
      - reports/vla/pretrain_loss.csv:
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
        - rlt/vla
        - rlt/rl_token
        - stages/_common.py
        - data/vla/base.pt
        - data/demos/${item}
      params:
        - finetune_vla
      outs:
        - data/vla/${item}.pt
        - data/vla/${item}_rl_token.pt
      metrics:
        - reports/vla/${item}/metrics.json:
            cache: false
      plots:
        - reports/vla/${item}/loss.csv:
            cache: false
            x: step
            y: loss_ro

  eval_base:
    foreach: ${generate_demos.tasks}
    do:
      cmd: python stages/eval_base.py --task ${item}
      deps:
        - stages/eval_base.py
        - rlt/eval
        - rlt/utils.py
        - rlt/config.py
        - rlt/vla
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
      metrics:
        - reports/base/${item}/metrics.json:
            cache: false
