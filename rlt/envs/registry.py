"""Task registry: name -> environment and teleoperator classes, plus Gymnasium ids.

Modules are imported lazily so that importing the registry stays cheap.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from rlt.envs.base import BimanualEnv, EnvConfig
from rlt.envs.teleop import TeleopConfig, Teleoperator

# task name -> (module, env class, teleoperator class)
TASKS: dict[str, tuple[str, str, str]] = {
    "ethernet": ("rlt.envs.tasks.ethernet", "EthernetEnv", "EthernetTeleop"),
    "charger": ("rlt.envs.tasks.charger", "ChargerEnv", "ChargerTeleop"),
    "screw": ("rlt.envs.tasks.screw", "ScrewEnv", "ScrewTeleop"),
    "zip_tie": ("rlt.envs.tasks.zip_tie", "ZipTieEnv", "ZipTieTeleop"),
}


def _check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")


def env_class(task: str) -> type[BimanualEnv]:
    _check_task(task)
    module, cls, _ = TASKS[task]
    return getattr(importlib.import_module(module), cls)


def make_env(task: str, setting: str = "critical", config: EnvConfig | None = None, **overrides) -> BimanualEnv:
    """Build a task environment (`setting` is "critical" or "full")."""
    return env_class(task)(setting=setting, config=config, **overrides)


def make_teleop(env: BimanualEnv, config: TeleopConfig | None = None, seed: int = 0) -> Teleoperator:
    """The scripted operator for `env`'s task."""
    module, _, cls = TASKS[env.task_name]
    return getattr(importlib.import_module(module), cls)(env, config, seed)


def gym_id(task: str) -> str:
    return "rlt/" + "".join(p.capitalize() for p in task.split("_")) + "-v0"


def register_all() -> None:
    """Register every task with Gymnasium as rlt/<Task>-v0 (e.g. rlt/Ethernet-v0)."""
    for task, (module, cls, _) in TASKS.items():
        if gym_id(task) not in gym.registry:
            gym.register(id=gym_id(task), entry_point=f"{module}:{cls}")
