"""`rlt check`: every section of params.yaml through its stage's typed config, before any work.

    rlt check                      # params.yaml in this folder
    rlt check --params p.yaml --profile smoke

Each stage validates its own section when it starts, but `dvc repro` starts a stage only after
its upstream stages finished: a typo in `train_online` used to surface ~35 minutes in. This
loads every section at once (the same dataclasses the stages load), checks every key that
names a task against the task registry and the per-task deps that dvc.yaml must spell out, and
returns every problem found, each naming its key.
`python -m rlt.repro` runs it before launching anything.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import yaml

# section -> "module:Class" of the typed config its stage loads (imported lazily: cheap to list)
SECTIONS = {
    "generate_demos": "rlt.data.collect:DemosConfig",
    "generate_corpus": "rlt.data.corpus:CorpusConfig",
    "pretrain_vla": "rlt.vla.recipes:PretrainConfig",
    "pretrain_resnet": "rlt.vision.pretrain:ResNetPretrainConfig",
    "finetune_vla": "rlt.rl_token.finetune:FinetuneConfig",
    "eval_base": "rlt.eval.vla_eval:EvalBaseConfig",
    "warmup": "rlt.rl.online:WarmupConfig",
    "train_online": "rlt.rl.online:TrainOnlineConfig",
    "autonomy": "rlt.autonomy.pipeline:AutonomyConfig",
    "ablations": "rlt.ablations:AblationsConfig",
    "baselines": "rlt.baselines.runner:BaselinesConfig",
}
# Sections without a typed config: the keys each may hold (the videos stage reads `report`).
UNTYPED_SECTIONS = {"report": {"video_tasks", "video_seed"}}

# Dotted keys whose value is a task name, a list of them, or a mapping keyed by them.
TASK_KEYS = ("generate_demos.tasks", "generate_corpus.tasks", "pretrain_vla.tasks", "train_online.tasks",
             "train_online.task_rlt", "train_online.episodes_full", "ablations.task", "baselines.tasks",
             "report.video_tasks", "autonomy.tasks")


def config_class(section: str) -> type:
    module, cls = SECTIONS[section].split(":")
    return getattr(importlib.import_module(module), cls)


def _get(params: dict, dotted: str):
    node = params
    for k in dotted.split("."):
        if not isinstance(node, dict) or k not in node:
            return None
        node = node[k]
    return node


def task_problems(params: dict, where: str = "params.yaml", keys=TASK_KEYS) -> list[str]:
    """One message per unknown task name under `keys` (e.g. `baselines.tasks: [ethernt]`)."""
    from rlt.envs.registry import TASKS

    problems = []
    for key in keys:
        value = _get(params, key)
        names = [value] if isinstance(value, str) else list(value) if isinstance(value, (list, tuple, dict)) else []
        for name in names:
            if name not in TASKS:
                problems.append(f"{where}: {key}: unknown task {name!r}; known tasks: {sorted(TASKS)}")
    return problems


def check_params(params: dict, where: str = "params.yaml") -> list[str]:
    """Every problem of a loaded params mapping, one message each naming its key; [] if none."""
    from rlt.config import ConfigError, _suggest, from_dict

    if not isinstance(params, dict):
        return [f"{where}: top level must be a mapping, got {type(params).__name__}"]
    problems = []
    known = {*SECTIONS, *UNTYPED_SECTIONS}
    for section in params:
        if section not in known:
            problems.append(f"{where}: {section}: unknown section{_suggest(str(section), known)}")
    for section in SECTIONS:
        if section not in params:
            problems.append(f"{where}: missing section {section!r} (its stage cannot run)")
            continue
        try:
            from_dict(config_class(section), params[section] or {}, where=f"{where}: {section}")
        except ConfigError as e:
            problems += e.problems
        except (ValueError, TypeError) as e:  # a __post_init__ check outside from_dict's wrapping
            problems.append(f"{where}: {section}: {e}")
    for section, keys in UNTYPED_SECTIONS.items():
        for key in params.get(section) or {}:
            if key not in keys:
                problems.append(f"{where}: {section}.{key}: unknown key{_suggest(str(key), keys)}")
    # A section's own check may already have named a bad task key (DemosConfig checks its
    # tasks): report each key once.
    for key in TASK_KEYS:
        section, leaf = key.split(".", 1)
        if not any(f"{section}: {leaf}:" in q or f"{key}:" in q for q in problems):
            problems += task_problems(params, where, [key])
    online = params.get("train_online") or {}
    learned = [k for k in ("handoff", "reward") if online.get(k) == "learned"]
    if learned and not any(f"{where}: train_online" in q or f"{where}: autonomy" in q for q in problems):
        from rlt.autonomy.pipeline import AutonomyConfig
        from rlt.rl.online import TrainOnlineConfig

        trained = _get(params, "autonomy.tasks")
        trained = AutonomyConfig().tasks if trained is None else trained
        wanted = online.get("tasks")
        missing = [t for t in (TrainOnlineConfig().tasks if wanted is None else wanted) if t not in trained]
        if missing:
            problems.append(f"{where}: train_online.{'/'.join(learned)}: learned needs the learned models of "
                            f"{missing}, which autonomy.tasks does not list (stage train_autonomy); add them there")
        cadence = (online.get("approach_execute_steps") or online.get("execute_steps")
                   or TrainOnlineConfig().execute_steps)
        stride = _get(params, "autonomy.stride") or AutonomyConfig().stride
        if "handoff" in learned and stride != cadence:
            problems.append(f"{where}: autonomy.stride: {stride}, but train_online.handoff: learned re-plans every "
                            f"{cadence} steps (train_online.approach_execute_steps): the handoff must be checked at "
                            f"the cadence it runs at")
    pre = params.get("pretrain_vla") or {}
    if pre.get("use_corpus", False):
        from rlt.vla.recipes import TASK_NAMES

        corpus = set(_get(params, "generate_corpus.tasks") or TASK_NAMES)
        missing = [t for t in pre.get("tasks") or TASK_NAMES if t not in corpus]
        if missing:
            problems.append(f"{where}: pretrain_vla.tasks: {missing} have no corpus (not in generate_corpus.tasks); "
                            f"add them there or set pretrain_vla.use_corpus: false")
    from rlt.vla.recipes import GENERALIST, PretrainConfig

    bases = pre.get("bases", PretrainConfig.bases)
    section_ok = not any(f"{where}: pretrain_vla:" in q for q in problems)
    if section_ok and isinstance(bases, (list, tuple)) and GENERALIST not in bases:  # finetune_vla: every demos task
        orphans = [t for t in _get(params, "generate_demos.tasks") or [] if t not in bases]
        if orphans:
            problems.append(f"{where}: pretrain_vla.bases: {orphans} (generate_demos.tasks, each fine-tuned) have no "
                            f"base; add them or {GENERALIST!r}")
    return problems


# dvc.yaml stages that read every task of a params list but must name each task's files in
# `deps` (DVC cannot expand a params list into deps): stage -> the list they follow.
PER_TASK_DEPS = {"demos_report": "generate_demos.tasks", "pretrain_vla": "pretrain_vla.tasks",
                 "pretrain_resnet": "generate_demos.tasks", "report": "generate_demos.tasks"}


def dvc_deps_problems(params: dict, dvc_yaml: str | Path) -> list[str]:
    """A task in a params list whose files such a stage does not depend on (its change would not
    rerun the stage), or a dep on a task whose demos generate_demos does not make (a fresh clone
    would never have it)."""
    from rlt.envs.registry import TASKS

    stages = (yaml.safe_load(Path(dvc_yaml).read_text()) or {}).get("stages", {})
    problems = []
    for stage, key in PER_TASK_DEPS.items():
        if stage not in stages:
            continue
        spec = stages[stage].get("do", stages[stage])  # a foreach stage's deps are its template's
        wanted = _get(params, key)
        if not isinstance(wanted, (list, tuple)):
            continue
        # Deps grouped by family (data/demos/<task>, data/corpus/<task>, reports/demos/<task>.json):
        # every family that names some task must name each wanted one.
        families: dict[str, set[str]] = {}
        for d in map(Path, spec.get("deps", [])):
            for t in TASKS:
                if t in d.parts or d.name == f"{t}.json":
                    families.setdefault(str(d).replace(t, "<task>"), set()).add(t)
        for family, named in families.items():
            for t in wanted:
                if t in TASKS and t not in named:
                    problems.append(f"{dvc_yaml}: {stage}: deps name no file of task {t!r} (in {key}) among "
                                    f"{family}; add its files as for the other tasks (DVC cannot expand a params "
                                    f"list into deps)")
            # the tasks whose files a fresh clone makes
            maker = "generate_corpus.tasks" if family.startswith("data/corpus") else "generate_demos.tasks"
            made = _get(params, maker) or []
            for t in sorted(named - set(made)):
                problems.append(f"{dvc_yaml}: {stage}: deps name files of task {t!r}, which {maker} "
                                f"does not list; remove them (a fresh clone would not make them)")
    return problems


def check_file(path: str | Path = "params.yaml", profile: str | None = None,
               dvc_yaml: str | Path | None = None) -> list[str]:
    """check_params on a params file, optionally with a profile overlay (profiles/<name>.yaml),
    plus dvc_deps_problems against `dvc_yaml` (default: the dvc.yaml beside the params, if any)."""
    path = Path(path)
    try:
        params = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        return [f"{path}: file not found"]
    except yaml.YAMLError as e:
        return [f"{path}: invalid YAML: {e}"]
    where = str(path)
    if profile:
        from rlt.profiles import load_profile, merged

        params, where = merged(load_profile(profile), params), f"{path} + profile {profile}"
    problems = check_params(params, where)
    dvc_yaml = Path(dvc_yaml) if dvc_yaml else path.parent / "dvc.yaml"
    if dvc_yaml.exists() and not problems:  # task lists are known good by now
        problems += dvc_deps_problems(params, dvc_yaml)
    return problems
