"""Scripted non-skilled policies that probe how hard a critical phase is (tests, benchmarks).

Each maps the env's current (privileged) state to a 14-D action. A task is only as hard as the
best of these does badly on it (`tests/test_envs.py`, `benchmarks/task_difficulty.py`).
"""

from __future__ import annotations

import numpy as np

from rlt.envs.base import ACTION_DIM, BimanualEnv


def push_only(env: BimanualEnv) -> np.ndarray:
    """Close both grippers and push the right hand straight down at full speed: a blind plunge."""
    a = np.zeros(ACTION_DIM)
    a[6] = a[13] = 1.0
    a[9] = -1.0
    return a


def opening_offset(env: BimanualEnv) -> np.ndarray:
    """(2,) the part's tip (centre) offset from the opening's axis, world frame (m): Ethernet and
    charger, the tasks whose opening has a yaw."""
    if env.task_name == "ethernet":
        p, yaw = env.plug_tip_in_port(), env.port_yaw
    elif env.task_name == "charger":
        p, yaw = env.prong_tips().mean(axis=0), env.socket_yaw
    else:
        raise ValueError(f"opening_offset knows ethernet and charger, not {env.task_name!r}")
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]])


def lateral_servo(env: BimanualEnv) -> np.ndarray:
    """Centre the part over the opening from privileged state, then plunge at full speed; no yaw
    control (Ethernet and charger: the tasks whose opening has a yaw)."""
    w = opening_offset(env)
    a = np.zeros(ACTION_DIM)
    a[6] = a[13] = 1.0
    a[7:9] = np.clip(-w / env.config.max_dpos, -1, 1)
    a[9] = -1.0 if np.hypot(*w) < 0.001 else 0.0
    return a
