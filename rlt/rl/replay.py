"""`ChunkReplayBuffer`: per-step data in, stride-2 chunk transitions out (Sec. "Subsampling
Action Chunks" of the paper).

The online loop adds every executed control step with `add(...)` and closes each episode
(in practice: each critical-phase segment) with `end_episode(...)`. From the steps of an
episode 0..T-1 (state x_t before action a_t, reward r_t after it) the buffer derives, for
t = 0, stride, 2*stride, ... < T and n = min(C, T - t):

    x        = x_t
    action   = a_{t:t+n}, zero-padded to C steps      (n_valid = n)
    reference= ref_{t:t+n}, padded like next_reference below
    reward   = R = sum_{k<n} gamma^k r_{t+k}
    discount = gamma^n
    next_x   = x_{t+n}              (the episode's final state x_T when t + n = T)
    next_reference = ref_{t+n:t+n+C}: the reference chunk the actor would see at x_{t+n}; steps
               at or beyond T come from `final_reference` (the VLA's chunk at x_T) if given,
               else zeros (the actor's reference-dropout input, which it is trained to handle)
    terminal = episode terminated and t + n = T   (no bootstrap); a truncated episode's last
               transitions bootstrap from x_T.

A transition is written as soon as everything it needs exists (after step t + 2C - 1 arrives,
because next_reference looks C steps past x_{t+C}), the rest at `end_episode`, so the loop can
train between chunks as in Alg. 1. Interventions: when a step was executed by the human
operator, the stored reference for that step *is* the executed action (Alg. 1, "ref <- a_human
if intervention"); the buffer does this itself so the loop cannot forget it.

Storage is preallocated numpy, FIFO over transitions once `capacity` is reached.
"""

from __future__ import annotations

import numpy as np
import torch

_FIELDS = ("x", "action", "reference", "reward", "discount", "next_x", "next_reference",
           "terminal", "n_valid", "intervention")


class ChunkReplayBuffer:
    def __init__(self, capacity: int, state_dim: int, action_dim: int, chunk: int, stride: int, gamma: float):
        if stride > chunk:
            raise ValueError(f"stride ({stride}) must be <= chunk ({chunk})")
        self.capacity, self.state_dim, self.action_dim = capacity, state_dim, action_dim
        self.chunk, self.stride, self.gamma = chunk, stride, gamma
        C, D, S = chunk, action_dim, state_dim
        self._data = {
            "x": np.zeros((capacity, S), np.float32),
            "action": np.zeros((capacity, C, D), np.float32),
            "reference": np.zeros((capacity, C, D), np.float32),
            "reward": np.zeros(capacity, np.float32),  # discounted in-chunk return R
            "discount": np.zeros(capacity, np.float32),  # gamma ** n_valid
            "next_x": np.zeros((capacity, S), np.float32),
            "next_reference": np.zeros((capacity, C, D), np.float32),
            "terminal": np.zeros(capacity, np.float32),  # 1 = no bootstrap
            "n_valid": np.zeros(capacity, np.int64),
            "intervention": np.zeros(capacity, np.float32),  # fraction of the n steps by the human
        }
        self._ptr = 0  # next slot to write
        self._size = 0
        self.num_added = 0  # transitions ever written (drives the update budget)
        self.num_steps = 0  # control steps ever added
        self.num_intervention_steps = 0
        self.num_episodes = 0
        self._reset_episode()

    def __len__(self) -> int:
        return self._size

    # --- writing ---------------------------------------------------------------------------

    def _reset_episode(self):
        self._ep = {"x": [], "action": [], "reference": [], "reward": [], "intervention": []}
        self._next_start = 0  # start t of the next chunk transition to write

    def add(self, x, action, reference, reward: float, intervention: bool = False) -> int:
        """Add one executed control step: state x_t, executed action a_t, the reference action
        for this step ref_t (entry of the VLA reference chunk), reward r_t, and whether the human
        operator executed it. Returns the number of chunk transitions written by this call.

        x may be None at steps whose state is never read: a transition reads x_t at its start t
        (a multiple of `stride` within the episode) and x_{t+C} at its end, so with C a multiple
        of stride only x at multiples of stride is needed (`needs_x(step)`). Online RL uses this
        to skip rendering and the RL-token forward pass at the other steps. A missing x that a
        transition does need raises ValueError when that transition is written."""
        if x is not None:
            x = np.asarray(x, np.float32).reshape(self.state_dim)
        action = np.asarray(action, np.float32).reshape(self.action_dim)
        reference = action.copy() if intervention else np.asarray(reference, np.float32).reshape(self.action_dim)
        if not ((x is None or np.isfinite(x).all()) and np.isfinite(action).all() and np.isfinite(reference).all()):
            raise ValueError("ChunkReplayBuffer.add: x, action or reference is not finite")
        ep = self._ep
        ep["x"].append(x)
        ep["action"].append(action)
        ep["reference"].append(reference)
        ep["reward"].append(float(reward))
        ep["intervention"].append(bool(intervention))
        self.num_steps += 1
        self.num_intervention_steps += int(bool(intervention))
        written = 0
        # A full-length transition at t needs x_{t+C} and ref_{t+C : t+2C}.
        while self._next_start + 2 * self.chunk <= len(ep["x"]):
            self._write(self._next_start, final_x=None, final_reference=None, terminated=False)
            self._next_start += self.stride
            written += 1
        return written

    def needs_x(self, step: int) -> bool:
        """Whether `add` must get the state x for episode step `step` (see `add`)."""
        return step % self.stride == 0 or self.chunk % self.stride != 0

    @property
    def episode_steps(self) -> int:
        """Steps added to the episode that is still open."""
        return len(self._ep["x"])

    def end_episode(self, final_x=None, terminated: bool = False, truncated: bool = False,
                    final_reference=None) -> int:
        """Close the episode after its last step. final_x = x_T (needed unless terminated);
        final_reference = the VLA reference chunk (C, action_dim) at x_T, optional. Exactly
        what a terminated episode means: success/failure labelled by the operator, no value
        after it; truncated: cut by a time limit, bootstrap from x_T. Returns transitions written."""
        if terminated == truncated:
            raise ValueError(f"end_episode needs exactly one of terminated/truncated, got "
                             f"terminated={terminated}, truncated={truncated}")
        if final_x is None:
            if truncated:
                raise ValueError("end_episode(truncated=True) needs final_x to bootstrap from")
            final_x = np.zeros(self.state_dim, np.float32)
        final_x = np.asarray(final_x, np.float32).reshape(self.state_dim)
        if final_reference is not None:
            final_reference = np.asarray(final_reference, np.float32).reshape(self.chunk, self.action_dim)
        T = len(self._ep["x"])
        written = 0
        while self._next_start < T:
            self._write(self._next_start, final_x, final_reference, terminated)
            self._next_start += self.stride
            written += 1
        if T > 0:
            self.num_episodes += 1
        self._reset_episode()
        return written

    def _window(self, key: str, start: int, final_reference) -> np.ndarray:
        """Per-step array `key` over steps start..start+C-1, padded past the episode's end."""
        steps = self._ep[key]
        T = len(steps)
        out = np.zeros((self.chunk, self.action_dim), np.float32)
        n = max(0, min(self.chunk, T - start))
        if n:
            out[:n] = np.stack(steps[start:start + n])
        if key == "reference" and final_reference is not None and n < self.chunk:
            # steps T, T+1, ... are entries 0, 1, ... of the reference chunk at x_T
            k0 = max(start, T) - T
            out[n:] = final_reference[k0:k0 + self.chunk - n]
        return out

    def _write(self, t: int, final_x, final_reference, terminated: bool):
        ep = self._ep
        T = len(ep["x"])
        n = min(self.chunk, T - t)
        end = t + n
        rewards = np.asarray(ep["reward"][t:end], np.float64)
        i = self._ptr
        d = self._data
        next_x = ep["x"][end] if end < T else final_x
        if ep["x"][t] is None or next_x is None:
            raise ValueError(f"ChunkReplayBuffer: the transition at episode step {t} needs x at steps {t} and "
                             f"{end}, but add() got x=None there (see needs_x)")
        d["x"][i] = ep["x"][t]
        d["action"][i] = self._window("action", t, None)
        d["reference"][i] = self._window("reference", t, final_reference)
        d["reward"][i] = float(np.sum(rewards * self.gamma ** np.arange(n)))
        d["discount"][i] = self.gamma ** n
        d["next_x"][i] = next_x
        d["next_reference"][i] = self._window("reference", end, final_reference)
        d["terminal"][i] = float(terminated and end == T)
        d["n_valid"][i] = n
        d["intervention"][i] = float(np.mean(ep["intervention"][t:end]))
        self._ptr = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self.num_added += 1

    # --- reading ---------------------------------------------------------------------------

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Uniform batch of chunk transitions as torch tensors; all randomness comes from rng."""
        if self._size == 0:
            raise ValueError("ChunkReplayBuffer.sample: the buffer is empty")
        idx = rng.integers(0, self._size, size=batch_size)
        return {k: torch.from_numpy(v[idx]) for k, v in self._data.items()}

    def get(self, index) -> dict[str, np.ndarray]:
        """Stored transitions by slot index (oldest-first order is not implied); for tests/inspection."""
        return {k: v[index] for k, v in self._data.items()}

    def extend(self, other: "ChunkReplayBuffer") -> int:
        """Append all stored transitions of `other` (oldest first) and its step/episode counters,
        e.g. a warmup buffer written by another process. Both must agree on chunk, stride, gamma
        and widths (the stored returns and windows depend on them). Returns transitions copied."""
        keys = ("state_dim", "action_dim", "chunk", "stride", "gamma")
        diff = {k: (getattr(other, k), getattr(self, k)) for k in keys if getattr(other, k) != getattr(self, k)}
        if diff:
            raise ValueError(f"ChunkReplayBuffer.extend: config mismatch (other, this): {diff}")
        n = self.append_transitions(other.recent_transitions(len(other)))
        self.num_steps += other.num_steps
        self.num_intervention_steps += other.num_intervention_steps
        self.num_episodes += other.num_episodes
        return n

    def recent_transitions(self, k: int) -> dict[str, np.ndarray]:
        """Copies of the last k transitions written, oldest first (k <= len(self))."""
        if not 0 <= k <= self._size:
            raise ValueError(f"recent_transitions: k must be in [0, {self._size}], got {k}")
        idx = (self._ptr - k + np.arange(k)) % self.capacity
        return {f: self._data[f][idx].copy() for f in _FIELDS}

    def append_transitions(self, rows: dict[str, np.ndarray]) -> int:
        """Write finished transitions (as from `recent_transitions`) in order, FIFO like `add`;
        e.g. the async learner's mirror of the rollout's buffer. Returns how many."""
        n = len(rows["x"])
        for j in range(n):
            i = self._ptr
            for f in _FIELDS:
                self._data[f][i] = rows[f][j]
            self._ptr = (i + 1) % self.capacity
            self._size = min(self._size + 1, self.capacity)
            self.num_added += 1
        return n

    # --- checkpointing ---------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything needed to resume exactly, including a half-finished episode."""
        return {
            "config": {"capacity": self.capacity, "state_dim": self.state_dim, "action_dim": self.action_dim,
                       "chunk": self.chunk, "stride": self.stride, "gamma": self.gamma},
            "data": {k: v[: self._size].copy() for k, v in self._data.items()},
            "ptr": self._ptr, "size": self._size, "num_added": self.num_added, "num_steps": self.num_steps,
            "num_intervention_steps": self.num_intervention_steps, "num_episodes": self.num_episodes,
            "episode": {k: [s if s is None else np.copy(s) for s in v] for k, v in self._ep.items()},
            "next_start": self._next_start,
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> "ChunkReplayBuffer":
        """A buffer with the saved geometry and contents (e.g. the warmup stage's)."""
        c = state["config"]
        buf = cls(c["capacity"], c["state_dim"], c["action_dim"], c["chunk"], c["stride"], c["gamma"])
        buf.load_state_dict(state)
        return buf

    def load_state_dict(self, state: dict):
        mine = {"capacity": self.capacity, "state_dim": self.state_dim, "action_dim": self.action_dim,
                "chunk": self.chunk, "stride": self.stride, "gamma": self.gamma}
        diff = {k: (state["config"][k], v) for k, v in mine.items() if state["config"][k] != v}
        if diff:
            raise ValueError(f"ChunkReplayBuffer.load_state_dict: config mismatch (saved, this): {diff}")
        size = int(state["size"])
        for k in _FIELDS:
            self._data[k][:size] = state["data"][k]
            self._data[k][size:] = 0
        self._ptr, self._size = int(state["ptr"]), size
        self.num_added, self.num_steps = int(state["num_added"]), int(state["num_steps"])
        self.num_intervention_steps = int(state["num_intervention_steps"])
        self.num_episodes = int(state["num_episodes"])
        self._ep = {k: [np.copy(s) if isinstance(s, np.ndarray) else s for s in v]
                    for k, v in state["episode"].items()}
        self._next_start = int(state["next_start"])
