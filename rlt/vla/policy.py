"""`VLAPolicy`: the VLA as a closed-loop env policy (Sec. III: execute a chunk prefix open loop, re-plan)."""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from rlt.vla.model import CAMERAS, VLA


def obs_to_batch(obs: Mapping[str, np.ndarray], instruction: str) -> dict:
    """One env observation (cameras + proprio) -> a batch of 1 in the VLA batch format."""
    missing = [k for k in (*CAMERAS, "proprio") if k not in obs]
    if missing:
        raise KeyError(f"observation lacks {missing} (was the env built with render=False?)")
    images = np.stack([np.asarray(obs[c], dtype=np.uint8) for c in CAMERAS])[None]
    return {"images": torch.from_numpy(images), "proprio": torch.from_numpy(np.asarray(obs["proprio"], np.float32)[None]),
            "instruction": [instruction]}


class VLAPolicy:
    """Keeps the current chunk, executes its first `execute_steps` actions open loop, then re-plans.

    Flow noise comes from the policy's own generator (seeded by `seed`, re-seeded by `reset(seed)`),
    so a rollout is reproducible. `noise_scale` multiplies the initial flow noise x_1 (a sampling
    temperature: 1 samples the learned chunk distribution, as pi0; 0 integrates from x_1 = 0, one
    fixed chunk per observation).
    """

    def __init__(self, vla: VLA, execute_steps: int = 20, num_flow_steps: int | None = None, seed: int = 0,
                 instruction: str = "", noise_scale: float = 1.0):
        if not 1 <= execute_steps <= vla.config.chunk_size:
            raise ValueError(f"execute_steps must be in [1, {vla.config.chunk_size}], got {execute_steps}")
        if not noise_scale >= 0:
            raise ValueError(f"noise_scale must be >= 0, got {noise_scale}")
        self.vla = vla.eval()
        self.noise_scale = float(noise_scale)
        self.execute_steps = execute_steps
        self.num_flow_steps = num_flow_steps
        self.generator = torch.Generator().manual_seed(seed)
        self.chunk: np.ndarray | None = None
        self.index = 0
        self.num_replans = 0
        self.instruction = instruction  # default for act(obs): the env's task instruction

    def reset(self, seed: int | None = None) -> None:
        """Drop the current chunk (start of an episode); optionally re-seed the flow noise."""
        if seed is not None:
            self.generator.manual_seed(seed)
        self.chunk, self.index = None, 0

    def sample_noise(self) -> torch.Tensor:
        c = self.vla.config
        return self.noise_scale * torch.randn(1, c.chunk_size, c.action_dim, generator=self.generator)

    def reference_chunk(self, obs, instruction: str, noise: torch.Tensor | None = None) -> np.ndarray:
        """The full VLA chunk (H, action_dim) float32 for this observation (RL's reference actions)."""
        noise = self.sample_noise() if noise is None else noise
        chunk = self.vla.sample_chunk(obs_to_batch(obs, instruction), noise=noise, num_steps=self.num_flow_steps)
        return chunk[0].cpu().numpy().astype(np.float32)

    def act(self, obs, instruction: str | None = None) -> np.ndarray:
        """Next action (action_dim,) float32 in [-1, 1]; re-plans every `execute_steps` calls."""
        if self.chunk is None or self.index >= self.execute_steps:
            text = self.instruction if instruction is None else instruction
            self.chunk, self.index = self.reference_chunk(obs, text), 0
            self.num_replans += 1
        a = self.chunk[self.index]
        self.index += 1
        return a.copy()
