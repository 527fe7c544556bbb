"""MuJoCo precision tasks (bimanual scene, 14-D delta end-effector actions at 50 Hz)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from rlt.envs.registry import TASKS, make_env, make_teleop, register_all  # noqa: E402

register_all()

__all__ = ["TASKS", "make_env", "make_teleop", "register_all"]
