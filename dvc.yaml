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
