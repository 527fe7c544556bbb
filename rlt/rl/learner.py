"""The learner side of online RLT (Alg. 1 lines 13-17): synchronous, or in other processes.

All keep the same update-to-data accounting: `utd_ratio` critic updates per chunk transition
stored since learning started (`learning = {"added", "updates"}` marks that point), so a run's
total number of updates does not depend on the mode.

    SyncLearner   the deterministic mode (tests, DVC results): after every chunk the rollout
                  process itself runs the updates it owes. Same seed, same result.
    AsyncLearner  the paper's layout: a learner process (the second core) owns a mirror of the
                  replay buffer and trains continuously while the rollout process acts. After
                  every chunk the rollout ships the transitions it wrote, picks up the newest
                  actor weights, and only waits when the learner is more than `max_lag` updates
                  behind (it never runs ahead of the UTD budget). Timing decides which weights act
                  when, so runs are not bit-reproducible; checkpoints and evaluation rounds wait
                  for the learner to catch up first, so they see exactly the budgeted updates.
    SplitLearner  the learner itself on two processes (one core cannot run UTD 5 in real time
                  here): critic updates in one; actor updates, and the TD targets of the critic's
                  batches, in another beside the rollout; weights and batches cross in shared
                  memory. Same budget and checkpoints as AsyncLearner.

The rollout process's `RLTAgent` stays the actor that acts (its own `act_gen` stream); with the
async learner its networks are refreshed from the learner, and at a checkpoint `sync_state()`
copies the learner's whole agent and batch-sampler state into it, so a checkpoint has the same
contents in both modes and either mode can resume it.
"""

from __future__ import annotations

import io
import multiprocessing as mp
import queue
import time
import traceback
import numpy as np
import torch

from rlt.rl.agent import RLTAgent
from rlt.rl.config import RLTConfig
from rlt.rl.replay import ChunkReplayBuffer


def owed_updates(cfg: RLTConfig, learning: dict, num_added: int, num_updates: int) -> int:
    """Critic updates due: utd_ratio per transition stored since learning started, minus those done."""
    return max(0, cfg.utd_ratio * (num_added - learning["added"]) - (num_updates - learning["updates"]))


def initial_burst(agent: RLTAgent, buf: ChunkReplayBuffer, rng: np.random.Generator, batch_size: int,
                  n: int) -> dict:
    """`n` updates on the warmup data before the actor first acts; returns the `learning` mark."""
    for _ in range(n if len(buf) else 0):
        agent.update(buf.sample(batch_size, rng))
    return {"added": buf.num_added, "updates": agent.num_critic_updates}


class SyncLearner:
    """Updates in the rollout process between chunks (deterministic)."""

    def __init__(self, agent: RLTAgent, buf: ChunkReplayBuffer, rng: np.random.Generator, cfg: RLTConfig):
        self.agent, self.buf, self.rng, self.cfg = agent, buf, rng, cfg
        self.learning: dict | None = None

    def start(self, learning: dict | None, initial_updates: int) -> dict:
        if learning is None:
            learning = initial_burst(self.agent, self.buf, self.rng, self.cfg.batch_size, initial_updates)
        self.learning = learning
        return learning

    def after_chunk(self) -> None:
        for _ in range(owed_updates(self.cfg, self.learning, self.buf.num_added, self.agent.num_critic_updates)):
            self.agent.update(self.buf.sample(self.cfg.batch_size, self.rng))  # FloatingPointError on NaN

    def catch_up(self) -> None:
        """Nothing to do: every owed update ran after the last chunk."""

    def sync_state(self) -> None:
        """Nothing to do: the rollout's agent and sampler are the learner's."""

    def close(self) -> None:
        pass


def _learner_error(msg: tuple) -> Exception:
    """The exception a learner process's ("error", type name, text) message stands for: a NaN
    stays a FloatingPointError (the run stops with its last good checkpoint), all else RuntimeError."""
    exc = FloatingPointError if msg[1] == "FloatingPointError" else RuntimeError
    return exc(f"learner process: {msg[2]}")


def _next_message(outbox, procs: dict, close, block: bool, timeout: float):
    """The next message from the learner processes' `outbox`, or None if there is none and not
    `block`. An error message closes the learner (`close`) and raises it; a process in `procs`
    (name -> Process) that died without one raises RuntimeError."""
    while True:
        try:
            msg = outbox.get(timeout=timeout) if block else outbox.get_nowait()
        except queue.Empty:
            for name, proc in procs.items():
                if not proc.is_alive():
                    raise RuntimeError(f"the {name} process died (exit code {proc.exitcode})")
            if not block:
                return None
            continue
        if msg[0] == "error":
            close()
            raise _learner_error(msg)
        return msg


def _to_bytes(obj) -> bytes:
    """Tensors cross the process boundary as torch.save bytes: torch's multiprocessing reductions
    would otherwise pass them through shared memory file descriptors, which run out under load."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _from_bytes(b: bytes):
    return torch.load(io.BytesIO(b), weights_only=False)


def _poll(inbox, block: bool):
    """The next message of a learner process's inbox; None if there is none and not `block`."""
    try:
        return inbox.get() if block else inbox.get_nowait()
    except queue.Empty:
        return None


def _process_setup(cfg_dict: dict, agent_state: bytes, buffer_state: bytes, rng_state: dict, threads: int):
    """A learner process's own copies of the config, agent, replay buffer and batch sampler."""
    torch.set_num_threads(threads)
    cfg = RLTConfig.from_dict(cfg_dict)
    agent = RLTAgent(cfg)
    agent.load_state_dict(_from_bytes(agent_state))
    agent.use_fused_adam()
    buf = ChunkReplayBuffer.from_state_dict(_from_bytes(buffer_state))
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    return cfg, agent, buf, rng


def _learner_main(cfg_dict: dict, agent_state: dict, buffer_state: dict, rng_state: dict, learning: dict | None,
                  initial_updates: int, weights_every: int, threads: int, inbox, outbox) -> None:
    """The learner process: mirror the buffer from `inbox`, train within the UTD budget, publish weights."""
    try:
        cfg, agent, buf, rng = _process_setup(cfg_dict, agent_state, buffer_state, rng_state, threads)
        if learning is None:
            learning = initial_burst(agent, buf, rng, cfg.batch_size, initial_updates)

        def publish(kind: str):
            outbox.put((kind, agent.num_critic_updates, _to_bytes(agent.actor.state_dict())))

        outbox.put(("started", learning))
        publish("weights")
        last_published = agent.num_critic_updates
        stats = {"updates": 0, "update_seconds": 0.0, "update_cpu_seconds": 0.0}  # online updates only
        while True:
            owed = owed_updates(cfg, learning, buf.num_added, agent.num_critic_updates)
            msg = _poll(inbox, block=owed == 0)  # block only when there is nothing to train on
            if msg is not None:
                if msg[0] == "transitions":
                    buf.append_transitions(msg[1])
                elif msg[0] == "state":
                    # serialized now: a snapshot (optimizer states are live tensors)
                    outbox.put(("state", _to_bytes(agent.state_dict()), rng.bit_generator.state))
                elif msg[0] == "stop":
                    outbox.put(("stopped", stats))
                    return
                continue
            wall0, cpu0 = time.perf_counter(), time.thread_time()
            agent.update(buf.sample(cfg.batch_size, rng))
            stats["updates"] += 1
            stats["update_seconds"] += time.perf_counter() - wall0
            stats["update_cpu_seconds"] += time.thread_time() - cpu0
            caught_up = owed_updates(cfg, learning, buf.num_added, agent.num_critic_updates) == 0
            if caught_up or agent.num_critic_updates - last_published >= weights_every:
                publish("weights")
                last_published = agent.num_critic_updates
    except BaseException as e:  # the rollout process raises it (a NaN stops the run there too)
        outbox.put(("error", type(e).__name__, f"{e}\n{traceback.format_exc()}"))


class _OutOfProcessLearner:
    """The rollout process's side of a learner in other processes (AsyncLearner, SplitLearner):
    after every chunk ship the new transitions, take what the learner sent, and wait only if it
    lags more than `max_lag` updates; before evaluations and checkpoints wait until it has done
    every budgeted update. Both waits are timed (`waited`, `caught_up`). Subclasses provide
    `_ship`, `_drain` (read the learner's messages without blocking) and `_wait(max_lag, final)`."""

    def after_chunk(self) -> None:
        self._ship()
        self._drain()
        t0 = time.perf_counter()
        self._wait(self.max_lag)
        self.waited += time.perf_counter() - t0

    def catch_up(self) -> None:
        t0 = time.perf_counter()
        self._ship()
        self._wait(0, final=True)
        self.caught_up += time.perf_counter() - t0


class AsyncLearner(_OutOfProcessLearner):
    """A learner process fed by the rollout process (see the module docstring)."""

    def __init__(self, agent: RLTAgent, buf: ChunkReplayBuffer, rng: np.random.Generator, cfg: RLTConfig,
                 max_lag: int = 250, weights_every: int = 25, threads: int = 1):
        if max_lag < 0 or weights_every < 1:
            raise ValueError(f"max_lag must be >= 0 and weights_every >= 1, got {max_lag}, {weights_every}")
        self.agent, self.buf, self.rng, self.cfg = agent, buf, rng, cfg
        self.max_lag, self.weights_every, self.threads = max_lag, weights_every, threads
        self.learning: dict | None = None
        self.proc = None
        self.updates = agent.num_critic_updates  # the learner's count, as last reported
        self.waited = 0.0  # wall seconds the rollout spent waiting for the learner
        self.caught_up = 0.0  # wall seconds in catch_up (evaluations, checkpoints, the end of the run)
        self.stats: dict = {}  # the learner's own timing of its online updates, after close()

    def start(self, learning: dict | None, initial_updates: int) -> dict:
        ctx = mp.get_context("spawn")
        self.inbox, self.outbox = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_learner_main, daemon=True, name="rlt-learner", args=(
            self.cfg.to_dict(), _to_bytes(self.agent.state_dict()), _to_bytes(self.buf.state_dict()),
            self.rng.bit_generator.state,
            learning, initial_updates, self.weights_every, self.threads, self.inbox, self.outbox))
        self.proc.start()
        self.sent = self.buf.num_added
        self.learning = self._expect("started")[1]
        self._apply(self._expect("weights"))  # the actor acts only after the initial burst
        return self.learning

    # --- messages -------------------------------------------------------------------------

    def _get(self, block: bool):
        return _next_message(self.outbox, {"learner": self.proc}, self.close, block, timeout=1.0)

    def _expect(self, kind: str):
        """Block for the next message of `kind`, applying weight updates that come before it."""
        while True:
            msg = self._get(block=True)
            if msg[0] == kind:
                return msg
            if msg[0] == "weights":
                self._apply(msg)

    def _apply(self, msg) -> None:
        _, n, actor = msg
        self.agent.actor.load_state_dict(_from_bytes(actor))
        self.updates = n
        self.agent.num_critic_updates = n  # rows and logs report the learner's progress

    def _lag(self) -> int:
        return owed_updates(self.cfg, self.learning, self.sent, self.updates)

    # --- the rollout's side of the loop -------------------------------------------------------

    def _ship(self) -> None:
        k = self.buf.num_added - self.sent
        if k > 0:
            self.inbox.put(("transitions", self.buf.recent_transitions(k)))
            self.sent = self.buf.num_added

    def _drain(self) -> None:
        """Take the newest weights the learner has sent."""
        while (msg := self._get(block=False)) is not None:
            if msg[0] == "weights":
                self._apply(msg)

    def _wait(self, max_lag: int, final: bool = False) -> None:
        """Take weight messages until the learner is at most `max_lag` updates behind (`final`
        adds nothing here: one process runs both updates)."""
        while self._lag() > max_lag:
            msg = self._get(block=True)
            if msg[0] == "weights":
                self._apply(msg)

    def sync_state(self) -> None:
        """Copy the learner's agent (networks, optimizers, update stream, counters) and batch
        sampler into the rollout's agent and rng, after it has caught up: a checkpoint then holds
        what a synchronous run's would. The rollout keeps its own `act_gen` stream. After
        `close()` there is nothing left to copy: the last call before it already did."""
        if self.proc is None:
            return
        self.catch_up()
        self.inbox.put(("state",))
        _, state, rng_state = self._expect("state")
        state = _from_bytes(state)
        state["act_gen"] = self.agent.act_gen.get_state()
        self.agent.load_state_dict(state)
        self.rng.bit_generator.state = rng_state

    def close(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.inbox.put(("stop",))
            try:
                self.stats = self._expect("stopped")[1]
            except RuntimeError:  # it died meanwhile: nothing to report
                pass
            self.proc.join(timeout=10)
            if self.proc.is_alive():
                self.proc.kill()
        self.proc = None


# --- the split learner: critic and actor updates in two processes ------------------------------


class SharedWeights:
    """A module's parameters as one float32 block in shared memory: the owning process writes
    it after each of its updates, the others copy it into their own module. The lock makes a
    read see one whole version, never a half-written one."""

    def __init__(self, ctx, module: torch.nn.Module):
        self.block = ctx.RawArray("f", sum(p.numel() for p in module.parameters()))
        self.version = ctx.RawValue("q", 0)
        self.lock = ctx.Lock()

    def write(self, module: torch.nn.Module) -> None:
        flat = torch.frombuffer(self.block, dtype=torch.float32)
        with torch.no_grad(), self.lock:
            torch.cat([p.detach().flatten() for p in module.parameters()], out=flat)
            self.version.value += 1

    def read(self, module: torch.nn.Module, seen: int) -> int:
        """Copy the newest version into `module` if it is newer than `seen`; returns its version."""
        if self.version.value == seen:
            return seen
        flat = torch.frombuffer(self.block, dtype=torch.float32)
        with torch.no_grad(), self.lock:
            i = 0
            for p in module.parameters():
                p.copy_(flat[i:i + p.numel()].view_as(p))
                i += p.numel()
            return self.version.value


class ReadyBatches:
    """A ring of `slots` critic batches in shared memory, filled by the split learner's actor
    process with their TD targets already computed (`RLTAgent.td_target`: a' from its actor and
    the target critics published by the critic process), so that this part of a critic update
    (236 of its 671 MFLOP at the default sizes) moves to the core the rollout leaves idle. One
    producer, one consumer: `free` counts empty slots, `filled` ready ones; each side walks the
    ring in order. The critic takes a ready batch when there is one and computes its own
    otherwise, so neither process ever waits on the other here, and the work balances itself."""

    def __init__(self, ctx, cfg: RLTConfig, slots: int = 4):
        B = cfg.batch_size
        self.shapes = {"x": (B, cfg.state_dim), "action": (B, cfg.chunk, cfg.action_dim), "td_target": (B,)}
        size = sum(int(np.prod(v)) for v in self.shapes.values())
        self.blocks = [ctx.RawArray("f", size) for _ in range(slots)]
        self.free, self.filled = ctx.Semaphore(slots), ctx.Semaphore(0)
        self.pos = 0  # this process's place in the ring (each side has its own copy)

    def _views(self, i: int) -> dict[str, torch.Tensor]:
        flat, out, o = torch.frombuffer(self.blocks[i], dtype=torch.float32), {}, 0
        for k, shape in self.shapes.items():
            n = int(np.prod(shape))
            out[k] = flat[o:o + n].view(shape)
            o += n
        return out

    def put(self, agent: RLTAgent, sample) -> bool:
        """Producer: fill the next slot from `sample()` if one is free; False if none is."""
        if not self.free.acquire(block=False):
            return False
        b = sample()
        b["td_target"] = agent.td_target(b)
        for k, v in self._views(self.pos).items():
            v.copy_(b[k])
        self.pos = (self.pos + 1) % len(self.blocks)
        self.filled.release()
        return True

    def take(self):
        """Consumer: (batch views, release) for the next ready slot, or None. Call release()
        once the update is done with the batch."""
        if not self.filled.acquire(block=False):
            return None
        views = self._views(self.pos)
        self.pos = (self.pos + 1) % len(self.blocks)
        return views, self.free.release


def _split_main(role: str, cfg_dict: dict, agent_state: bytes, buffer_state: bytes, rng_state: dict,
                learning: dict, shared: dict, threads: int, inbox, outbox) -> None:
    """One of the split learner's two processes. role "critic": critic updates within the UTD
    budget, on a ready batch when the actor process has one (else its own sample, with a' from
    the newest actor weights); each time the actor is owed an update it publishes Q_1 and the
    target critics and releases the `actor_due` semaphore. role "actor": one actor update per
    release, against the newest Q_1, and in between ready batches for the critic (TD targets from
    the newest published target critics). Both mirror the replay buffer from their inbox and
    sample their own batches."""
    try:
        cfg, agent, buf, rng = _process_setup(cfg_dict, agent_state, buffer_state, rng_state, threads)
        if role == "actor":  # its own noise stream (the critic process keeps the checkpointed one)
            agent.update_gen.manual_seed(int(rng.integers(2**62)))
        counts, due, ready = shared["counts"], shared["actor_due"], shared["ready"]
        seen = {k: shared[k].version.value for k in ("actor", "q1", "critic_target")}
        stats = {"updates": 0, "update_seconds": 0.0, "update_cpu_seconds": 0.0, "ready_batches": 0}
        sample = lambda: buf.sample(cfg.batch_size, rng)  # noqa: E731
        outbox.put(("started", role))
        while True:
            # the critic blocks on its inbox only when it owes nothing; the actor never blocks
            # there (it waits on the semaphore below)
            idle = role == "critic" and owed_updates(cfg, learning, buf.num_added, agent.num_critic_updates) == 0
            msg = _poll(inbox, block=idle)
            if msg is not None:
                if msg[0] == "transitions":
                    buf.append_transitions(msg[1])
                elif msg[0] == "state":
                    outbox.put(("state", role, _to_bytes(agent.state_dict()), rng.bit_generator.state))
                elif msg[0] == "stop":
                    outbox.put(("stopped", role, stats))
                    return
                continue
            if role == "actor" and not due.acquire(block=False):
                # no actor update owed: prepare a critic batch, or wait briefly for one
                seen["critic_target"] = shared["critic_target"].read(agent.critic_target, seen["critic_target"])
                if ready.put(agent, sample):
                    stats["ready_batches"] += 1
                    continue
                if not due.acquire(timeout=0.005):
                    continue
            wall0, cpu0 = time.perf_counter(), time.thread_time()
            if role == "critic":
                got = ready.take()
                if got is None:  # a' from its own copy of the newest actor
                    seen["actor"] = shared["actor"].read(agent.actor, seen["actor"])
                    agent.update_critic(sample())
                else:
                    agent.update_critic(got[0])
                    got[1]()
                    stats["ready_batches"] += 1
                counts[0] = agent.num_critic_updates
                if agent.actor_update_due():
                    shared["q1"].write(agent.critic.q1)
                    shared["critic_target"].write(agent.critic_target)
                    agent.num_actor_updates += 1  # owed from here on; the actor process runs it
                    due.release()
            else:
                seen["q1"] = shared["q1"].read(agent.critic.q1, seen["q1"])
                agent.update_actor(sample())
                shared["actor"].write(agent.actor)
                counts[1] = agent.num_actor_updates
            stats["updates"] += 1
            stats["update_seconds"] += time.perf_counter() - wall0
            stats["update_cpu_seconds"] += time.thread_time() - cpu0
    except BaseException as e:  # the rollout process raises it (a NaN stops the run there too)
        outbox.put(("error", type(e).__name__, f"{role} process: {e}\n{traceback.format_exc()}"))


class SplitLearner(_OutOfProcessLearner):
    """`learner: async_split`: the learner on two processes, so that it can use more than one
    core. A critic process runs the critic updates (with their Polyak steps) within the UTD
    budget; an actor process runs one actor update per `critic_updates_per_actor_update` of
    them, against the Q_1 weights the critic published at that point, and between them fills
    `ReadyBatches`: critic batches with their TD targets already computed (the rollout leaves
    that core idle much of the time, and the critic is the bottleneck). The rollout process acts
    with the newest actor weights, as with `async`. Each side sees the other's newest weights
    rather than the ones of the same step (a' may come from an actor an update or two old, a
    prepared target from target critics a few Polyak steps old, and a ready batch may predate the
    last few transitions; the actor update uses its own batch), so runs are not bit-reproducible; the budget is exact, and checkpoints gather both processes' state after
    they have caught up. Both learner processes run fused Adam (`set_adam_kernel`)."""

    def __init__(self, agent: RLTAgent, buf: ChunkReplayBuffer, rng: np.random.Generator, cfg: RLTConfig,
                 max_lag: int = 250, threads: int = 1):
        if max_lag < 0:
            raise ValueError(f"max_lag must be >= 0, got {max_lag}")
        self.agent, self.buf, self.rng, self.cfg = agent, buf, rng, cfg
        self.max_lag, self.threads = max_lag, threads
        self.learning: dict | None = None
        self.procs: dict = {}
        self.waited = self.caught_up = 0.0
        self.stats: dict = {}

    def start(self, learning: dict | None, initial_updates: int) -> dict:
        if learning is None:  # the initial burst runs here, before the split
            learning = initial_burst(self.agent, self.buf, self.rng, self.cfg.batch_size, initial_updates)
        self.learning = learning
        ctx = mp.get_context("spawn")
        self.shared = {"actor": SharedWeights(ctx, self.agent.actor), "q1": SharedWeights(ctx, self.agent.critic.q1),
                       "critic_target": SharedWeights(ctx, self.agent.critic_target),
                       "counts": ctx.RawArray("q", [self.agent.num_critic_updates, self.agent.num_actor_updates]),
                       "actor_due": ctx.Semaphore(0), "ready": ReadyBatches(ctx, self.cfg)}
        self.shared["actor"].write(self.agent.actor)
        self.shared["q1"].write(self.agent.critic.q1)
        self.shared["critic_target"].write(self.agent.critic_target)
        self.seen = self.shared["actor"].version.value
        self.outbox = ctx.Queue()
        agent_state, buffer_state = _to_bytes(self.agent.state_dict()), _to_bytes(self.buf.state_dict())
        actor_rng = np.random.default_rng(self.rng.integers(2**63))  # the actor's own batch sampler
        for role, rng in (("critic", self.rng), ("actor", actor_rng)):
            inbox = ctx.Queue()
            proc = ctx.Process(target=_split_main, daemon=True, name=f"rlt-{role}", args=(
                role, self.cfg.to_dict(), agent_state, buffer_state, rng.bit_generator.state, learning,
                self.shared, self.threads, inbox, self.outbox))
            proc.start()
            self.procs[role] = (proc, inbox)
        self.sent = self.buf.num_added
        for _ in self.procs:
            self._expect("started")
        return learning

    def _get(self, block: bool):
        procs = {role: proc for role, (proc, _) in self.procs.items()}
        return _next_message(self.outbox, procs, self.close, block, timeout=0.05)

    def _expect(self, kind: str):
        while True:
            msg = self._get(block=True)
            if msg[0] == kind:
                return msg

    def _lag(self) -> int:
        return owed_updates(self.cfg, self.learning, self.sent, int(self.shared["counts"][0]))

    def _refresh(self) -> None:
        self.seen = self.shared["actor"].read(self.agent.actor, self.seen)
        self.agent.num_critic_updates = int(self.shared["counts"][0])

    def _ship(self) -> None:
        k = self.buf.num_added - self.sent
        if k > 0:
            rows = self.buf.recent_transitions(k)
            for _, inbox in self.procs.values():
                inbox.put(("transitions", rows))
            self.sent = self.buf.num_added

    def _drain(self) -> None:
        self._get(block=False)  # raises a process's error (weights come through shared memory)

    def _wait(self, max_lag: int, final: bool = False) -> None:
        """Until the critic is at most `max_lag` updates behind (and, if final, the actor has run
        every update the critic owed it)."""
        counts = self.shared["counts"]
        while self._lag() > max_lag or (final and counts[1] < counts[0] // self.cfg.critic_updates_per_actor_update):
            self._get(block=False)  # raises a process's error
            time.sleep(0.001)
        self._refresh()

    def sync_state(self) -> None:
        """The critic process's agent (critic, targets, critic optimizer, counters, batch sampler)
        with the actor process's actor and actor optimizer, after both caught up."""
        if not self.procs:
            return
        self.catch_up()
        for _, inbox in self.procs.values():
            inbox.put(("state",))
        got = {m[1]: m for m in (self._expect("state") for _ in range(2))}
        state = _from_bytes(got["critic"][2])
        actor_state = _from_bytes(got["actor"][2])
        for k in ("actor", "actor_opt", "num_actor_updates"):
            state[k] = actor_state[k]
        state["act_gen"] = self.agent.act_gen.get_state()
        self.agent.load_state_dict(state)
        self.rng.bit_generator.state = got["critic"][3]

    def close(self) -> None:
        procs, self.procs = self.procs, {}
        for role, (proc, inbox) in procs.items():
            if proc.is_alive():
                inbox.put(("stop",))
        for role, (proc, inbox) in procs.items():
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
        while True:  # the processes' own timing, for benchmarks/online_speed.py
            try:
                msg = self.outbox.get_nowait()
            except (queue.Empty, AttributeError):
                break
            if msg[0] == "stopped":
                self.stats[msg[1]] = msg[2]
