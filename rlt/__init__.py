"""RL Token (RLT) reproduced in MuJoCo simulation."""

import os

# Headless rendering on CPU (Mesa EGL); must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
