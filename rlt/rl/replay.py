"""`ChunkReplayBuffer`: per-step data in, stride-2 chunk transitions out (Sec. "Subsampling
Action Chunks" of the paper).

The online loop adds every executed control step with `add(...)` and closes each episode
(in practice: each critical-phase segment) with `end_episode(...)`. From the steps of an
episode 0..T-1 (state x_t before action a_t, reward r_t after it) the buffer derives, for
t = 0, stride, 2*stride, ... < T and n = min(C, T - t):

    x        = x_t
    reference= R_t: the reference chunk aligned with step t (C entries), with the entries of
               steps the human operator executed replaced by the executed actions
    action   = a_{t:t+n}; past the episode's end (n < C) continued by R_t's entries there
    reward   = R = sum_{k<n} gamma^k r_{t+k}
    discount = gamma^n
    next_x   = x_{t+n}              (the episode's final state x_T when t + n = T)
    next_reference = R_{t+n} (human steps replaced likewise); at t + n = T the VLA's chunk at
               x_T (`final_reference`) if given, else zeros (the actor's reference-dropout
               input, which it is trained to handle; only terminated episodes omit it, and
               those transitions do not bootstrap)
    terminal = episode terminated and t + n = T   (no bootstrap); a truncated episode's last
               transitions bootstrap from x_T.
    mc_return= the Monte-Carlo discounted return sum_{k>=0} gamma^k r_{t+k} to the episode's
               end, written at `end_episode`; mc_complete = 1 if the episode terminated (then
               it is the true return of the data), 0 if truncated or still open (a lower bound).
               Critic health (rlt/rl/health.py) compares Q(x, a) with it.

Reference chunks, precisely (issue 19). A transition starting at t needs the reference the
actor would get if it chose a_{t:t+C} at x_t, and one starting at t + C needs R_{t+C}. The
online loop gives `add` that chunk at every step whose x a transition reads (`needs_x`): at a
chunk boundary the chunk the actor acts on, at a stride offset inside a chunk a fresh VLA sample
at x_t (rlt/rl/online.py says why it recomputes rather than shifting the boundary's chunk). An
earlier version stored one reference *action* per step and joined them into windows, so that
a window starting at t = 2 was chunk(x_0)[2..9] + chunk(x_10)[0..1]: two VLA samples, one of
them from a later observation, a reference that never occurs at inference.

Padding past the end (issue 19). A window that runs past the episode's end has n < C executed
actions. They used to be zero-padded, and zero means "open the gripper": every successful
episode ended in windows whose tail was an open gripper with Q ~ 1, a feature the critic could
learn and the actor then chase. The true value of such a window does not depend on its tail
(the episode is over), so any tail is a correct label; the buffer continues it with the
reference chunk's own entries there (the VLA's plan from x_t), which is what a chunk near the
reference looks like anyway, and keeps `n_valid` for anyone who wants to mask.

A transition is written as soon as everything it needs exists (after step t + 2C - 1 arrives,
because next_reference's human overrides look C steps past x_{t+C}), the rest at `end_episode`,
so the loop can train between chunks as in Alg. 1. Interventions: when a step was executed by
the human operator, the stored reference for that step *is* the executed action (Alg. 1,
"ref <- a_human if intervention"); the buffer does this itself so the loop cannot forget it.

Storage is preallocated numpy, FIFO over transitions once `capacity` is reached.
"""

from __future__ import annotations

import numpy as np
import torch

# 2: references are the aligned chunks R_t, padding continues with R_t, mc_return fields
BUFFER_FORMAT = 2
_FIELDS = ("x", "action", "reference", "reward", "discount", "next_x", "next_reference",
           "terminal", "n_valid", "intervention", "mc_return", "mc_complete")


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
            "mc_return": np.zeros(capacity, np.float32),  # discounted return to the episode's end
            "mc_complete": np.zeros(capacity, np.float32),  # 1 = episode terminated: mc_return is exact
        }
        self._ptr = 0  # next slot to write; always num_added % capacity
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
        self._ep_first = self.num_added  # index (in num_added) of this episode's first transition

    def add(self, x, action, reference, reward: float, intervention: bool = False) -> int:
        """Add one executed control step: state x_t, executed action a_t, the reference chunk
        R_t (C, action_dim) aligned with this step (for C = 1 an (action_dim,) array is the same
        thing), reward r_t, and whether the human operator executed a_t. Returns the number of
        chunk transitions written by this call.

        x and reference may be None at steps whose state is never read: a transition reads
        them at its start t (a multiple of `stride` within the episode) and at its end t + C, so
        with C a multiple of stride only multiples of stride are needed (`needs_x(step)`). Online
        RL uses this to skip rendering and the VLA at the other steps. A missing x or reference
        that a transition does need raises ValueError when that transition is written."""
        if x is not None:
            x = np.asarray(x, np.float32).reshape(self.state_dim)
        action = np.asarray(action, np.float32).reshape(self.action_dim)
        if reference is not None:
            reference = np.asarray(reference, np.float32)
            if reference.size != self.chunk * self.action_dim:
                raise ValueError(f"ChunkReplayBuffer.add: reference must be the reference chunk aligned with "
                                 f"this step, shape (C={self.chunk}, {self.action_dim}), got {reference.shape}")
            reference = reference.reshape(self.chunk, self.action_dim)
        if not all(v is None or np.isfinite(v).all() for v in (x, action, reference)):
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
        # A full-length transition at t needs x_{t+C}, R_{t+C} and who executed steps up to t+2C-1.
        while self._next_start + 2 * self.chunk <= len(ep["x"]):
            self._write(self._next_start, final_x=None, final_reference=None, terminated=False)
            self._next_start += self.stride
            written += 1
        return written

    def needs_x(self, step: int) -> bool:
        """Whether `add` must get the state x and reference chunk for episode step `step` (see `add`)."""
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
        self._write_mc_returns(terminated)
        if T > 0:
            self.num_episodes += 1
        self._reset_episode()
        return written

    def _write_mc_returns(self, terminated: bool) -> None:
        """Monte-Carlo returns of the closing episode's transitions (those the ring still holds)."""
        rewards = np.asarray(self._ep["reward"], np.float64)
        g, mc = 0.0, np.zeros(len(rewards))
        for k in range(len(rewards) - 1, -1, -1):
            g = rewards[k] + self.gamma * g
            mc[k] = g
        for j in range(max(self._ep_first, self.num_added - self.capacity), self.num_added):
            i = j % self.capacity
            self._data["mc_return"][i] = mc[(j - self._ep_first) * self.stride]
            self._data["mc_complete"][i] = float(terminated)

    def _reference_chunk(self, step: int, final_reference) -> np.ndarray:
        """R_step with the entries of human-executed steps replaced by the executed actions."""
        ep, T = self._ep, len(self._ep["x"])
        if step >= T:
            return np.zeros((self.chunk, self.action_dim), np.float32) if final_reference is None \
                else final_reference.copy()
        ref = ep["reference"][step]
        if ref is None:
            raise ValueError(f"ChunkReplayBuffer: a transition needs the reference chunk at episode step {step}, "
                             f"but add() got reference=None there (see needs_x)")
        ref = ref.copy()
        for k in range(min(self.chunk, T - step)):
            if ep["intervention"][step + k]:
                ref[k] = ep["action"][step + k]
        return ref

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
        reference = self._reference_chunk(t, final_reference)
        d["x"][i] = ep["x"][t]
        d["action"][i, :n] = np.stack(ep["action"][t:end])
        d["action"][i, n:] = reference[n:]  # past the end: the reference's plan, never a zero "open gripper"
        d["reference"][i] = reference
        d["reward"][i] = float(np.sum(rewards * self.gamma ** np.arange(n)))
        d["discount"][i] = self.gamma ** n
        d["next_x"][i] = next_x
        d["next_reference"][i] = self._reference_chunk(end, final_reference)
        d["terminal"][i] = float(terminated and end == T)
        d["n_valid"][i] = n
        d["intervention"][i] = float(np.mean(ep["intervention"][t:end]))
        d["mc_return"][i] = 0.0  # until end_episode knows the rest of the episode
        d["mc_complete"][i] = 0.0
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
        if self._ep["x"]:
            raise ValueError("ChunkReplayBuffer.append_transitions: an episode is open; close it first")
        self._ep_first = self.num_added
        return n

    # --- checkpointing ---------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything needed to resume exactly, including a half-finished episode."""
        return {
            "format": BUFFER_FORMAT,
            "config": {"capacity": self.capacity, "state_dim": self.state_dim, "action_dim": self.action_dim,
                       "chunk": self.chunk, "stride": self.stride, "gamma": self.gamma},
            "data": {k: v[: self._size].copy() for k, v in self._data.items()},
            "ptr": self._ptr, "size": self._size, "num_added": self.num_added, "num_steps": self.num_steps,
            "num_intervention_steps": self.num_intervention_steps, "num_episodes": self.num_episodes,
            "episode": {k: [s if s is None else np.copy(s) for s in v] for k, v in self._ep.items()},
            "next_start": self._next_start, "episode_first": self._ep_first,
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
        if state.get("format") != BUFFER_FORMAT:
            raise ValueError(f"ChunkReplayBuffer.load_state_dict: buffer format {state.get('format')} was written by "
                             f"an older version (references were spliced, windows zero-padded); this version reads "
                             f"format {BUFFER_FORMAT}: rerun the warmup stage and start the run fresh")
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
        self._ep_first = int(state["episode_first"])
