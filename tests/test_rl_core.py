"""Tests of the online RL core (rlt/rl): chunk replay, agent, ablation switches, determinism.

Fast (a few seconds each, one thread), real training steps, asserted outcomes."""

from __future__ import annotations

import copy
import io

import numpy as np
import pytest
import torch

from rlt.rl import ChunkReplayBuffer, RLTAgent, RLTConfig
from rlt.rl.agent import bc_distance, drop_reference

torch.set_num_threads(1)


def tiny_cfg(**kw) -> RLTConfig:
    base = dict(state_dim=6, action_dim=3, chunk=4, stride=2, gamma=0.9, hidden_dims=(32, 32),
                batch_size=64, replay_capacity=1000, warmup_steps=0, seed=0)
    base.update(kw)
    return RLTConfig(**base)


def filled_buffer(cfg: RLTConfig, n_episodes: int = 6, seed: int = 0) -> ChunkReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ChunkReplayBuffer(cfg.replay_capacity, cfg.state_dim, cfg.action_dim, cfg.chunk, cfg.stride, cfg.gamma)
    for ep in range(n_episodes):
        T = int(rng.integers(5, 25))
        for t in range(T):
            buf.add(rng.normal(size=cfg.state_dim), rng.uniform(-1, 1, cfg.action_dim),
                    rng.uniform(-1, 1, (cfg.chunk, cfg.action_dim)), float(t == T - 1 and ep % 2 == 0),
                    intervention=bool(rng.random() < 0.1))
        buf.end_episode(rng.normal(size=cfg.state_dim), terminated=ep % 2 == 0, truncated=ep % 2 == 1,
                        final_reference=rng.uniform(-1, 1, (cfg.chunk, cfg.action_dim)))
    return buf


# --- toy task: chunked TD3 beats a hesitant reference ---------------------------------------

class PushToDepth:
    """1-D 'insertion': depth p += 0.1 * a[0] per step; sparse +1 and termination once p >= 1;
    time limit 60 steps; a[1] does nothing. Full push takes 8-10 steps."""

    max_steps = 60

    def __init__(self, rng):
        self.rng = rng

    def reset(self):
        self.p, self.t = self.rng.uniform(0.0, 0.2), 0
        return self.obs()

    def obs(self):
        return np.array([self.p, 1.0 - self.p, self.t / self.max_steps], np.float32)

    def step(self, a):
        self.p = float(np.clip(self.p + 0.1 * np.clip(a[0], -1, 1), -1, 2))
        self.t += 1
        success = self.p >= 1.0
        return self.obs(), float(success), success, (not success) and self.t >= self.max_steps


def hesitant_reference(C, rng):
    """The 'VLA': a slow mean push (0.3) with heavy probing noise, open loop over the chunk."""
    ref = np.stack([0.3 + 0.3 * rng.normal(size=C), 0.3 * rng.normal(size=C)], axis=1)
    return np.clip(ref, -1, 1).astype(np.float32)


def run_chunked_episode(env, C, rng, policy, buf=None, on_chunk_end=None):
    """Alg. 1's inner loop in miniature: at each chunk boundary get a reference chunk, pick an
    action chunk, execute it step by step, store every step (with the reference chunk aligned to
    it: at an offset inside the chunk a fresh 'VLA' sample, as the online loop does), then do the
    owed updates."""
    x, steps = env.reset(), 0
    while True:
        ref = hesitant_reference(C, rng)
        chunk = policy(x, ref)
        aligned = ref
        for k in range(C):
            x_next, r, terminated, truncated = env.step(chunk[k])
            steps += 1
            if buf is not None:
                buf.add(x, chunk[k], aligned, r)
                aligned = hesitant_reference(C, rng)
            x = x_next
            if terminated or truncated:
                if buf is not None:
                    buf.end_episode(x, terminated=terminated, truncated=truncated,
                                    final_reference=hesitant_reference(C, rng))
                return terminated, steps
        if on_chunk_end is not None:
            on_chunk_end()


def evaluate(env, C, rng, policy, n=20):
    res = [run_chunked_episode(env, C, rng, policy) for _ in range(n)]
    return float(np.mean([r[0] for r in res])), float(np.mean([r[1] for r in res]))


def test_chunked_td3_beats_hesitant_reference():
    C = 5
    cfg = RLTConfig(state_dim=3, action_dim=2, chunk=C, stride=2, gamma=0.95, hidden_dims=(64, 64),
                    batch_size=128, replay_capacity=20_000, warmup_steps=300, seed=0)  # beta 0.1 default
    rng = np.random.default_rng(0)
    env = PushToDepth(rng)
    buf = ChunkReplayBuffer(cfg.replay_capacity, cfg.state_dim, cfg.action_dim, C, cfg.stride, cfg.gamma)
    agent = RLTAgent(cfg)
    use_reference = lambda x, ref: ref  # noqa: E731
    deterministic = lambda x, ref: agent.act(x, ref, deterministic=True)  # noqa: E731

    ref_success, ref_steps = evaluate(env, C, rng, use_reference)
    untrained_success, _ = evaluate(env, C, rng, deterministic)
    while buf.num_steps < cfg.warmup_steps:  # warmup: the reference policy pre-fills the replay
        run_chunked_episode(env, C, rng, use_reference, buf)
    start = buf.num_added

    def learn():
        for _ in range(agent.updates_owed(buf.num_added - start)):
            agent.update(buf.sample(cfg.batch_size, rng))

    for _ in range(10):  # ~10 online episodes, ~500 updates
        run_chunked_episode(env, C, rng, agent.act, buf, on_chunk_end=learn)
        learn()
    rl_success, rl_steps = evaluate(env, C, rng, deterministic)
    print(f"reference: success {ref_success:.2f}, {ref_steps:.1f} steps; untrained actor success "
          f"{untrained_success:.2f}; RL after {agent.num_critic_updates} updates: success {rl_success:.2f}, "
          f"{rl_steps:.1f} steps")
    assert ref_success >= 0.9 and untrained_success <= 0.2
    assert rl_success >= 0.95
    assert rl_steps < 0.6 * ref_steps


# --- replay ----------------------------------------------------------------------------------

def test_stride2_windows_returns_and_end_of_episode():
    C, gamma = 4, 0.5
    T = 11
    x = lambda t: np.array([100.0 + t], np.float32)  # noqa: E731
    a = lambda t: np.array([t / 100.0], np.float32)  # noqa: E731
    # R_t, the reference chunk aligned with step t: entry k = -(t + k/10), so a window shows
    # which step's chunk it came from
    R = lambda t: -(t + np.arange(C)[:, None] / 10.0).astype(np.float32)  # noqa: E731
    rewards = np.zeros(T)
    rewards[3], rewards[10] = 0.5, 1.0
    final_ref = np.array([[7.0], [8.0], [9.0], [10.0]], np.float32)

    for terminated in (True, False):
        buf = ChunkReplayBuffer(100, 1, 1, C, 2, gamma)
        written = [buf.add(x(t), a(t), R(t), rewards[t]) for t in range(T)]
        # a full window at t is written once x_{t+C} and the steps to t+2C-1 exist
        assert written == [0] * 7 + [1, 0, 1, 0]
        assert buf.end_episode(np.array([999.0]), terminated=terminated, truncated=not terminated,
                               final_reference=final_ref) == 4
        assert len(buf) == 6 and buf.num_steps == T and buf.num_episodes == 1
        d = buf.get(slice(0, 6))
        np.testing.assert_array_equal(d["x"][:, 0], [100, 102, 104, 106, 108, 110])
        np.testing.assert_array_equal(d["n_valid"], [4, 4, 4, 4, 3, 1])
        np.testing.assert_array_equal(d["next_x"][:, 0], [104, 106, 108, 110, 999, 999])
        np.testing.assert_allclose(d["discount"], gamma ** np.array([4, 4, 4, 4, 3, 1]))
        # R = sum_k gamma^k r_{t+k}: r_3 = 0.5 is step 3 of window 0 and step 1 of window 2
        np.testing.assert_allclose(d["reward"], [0.5 * 0.125, 0.5 * 0.5, 0, 0, 0.25 * 1.0, 1.0])
        # references: the one chunk aligned with each start, never joined from two
        for i, t in enumerate(range(0, T, 2)):
            np.testing.assert_allclose(d["reference"][i], R(t))
        # next references: R_{t+C}, and the VLA's chunk at x_T where t + n = T
        np.testing.assert_allclose(d["next_reference"][0], R(4))
        np.testing.assert_allclose(d["next_reference"][3], R(10))
        np.testing.assert_allclose(d["next_reference"][4], final_ref)
        # actions: the executed steps, continued past the end by the reference's own plan
        np.testing.assert_allclose(d["action"][0, :, 0], [0, 0.01, 0.02, 0.03])
        np.testing.assert_allclose(d["action"][4, :, 0], [0.08, 0.09, 0.10, R(8)[3, 0]])
        np.testing.assert_allclose(d["action"][5, :, 0], [0.10, *R(10)[1:, 0]])
        # only the transitions that reach x_T of a *terminated* episode stop bootstrapping
        expected_terminal = [0, 0, 0, 0, 1, 1] if terminated else [0] * 6
        np.testing.assert_array_equal(d["terminal"], expected_terminal)
        # Monte-Carlo return to the episode's end, exact only for a terminated episode
        mc = [sum(gamma ** (k - t) * rewards[k] for k in range(t, T)) for t in range(0, T, 2)]
        np.testing.assert_allclose(d["mc_return"], mc, rtol=1e-6)
        np.testing.assert_array_equal(d["mc_complete"], float(terminated))


def test_windows_past_the_end_are_not_zero_padded():
    """Issue 19: zero means "open the gripper". A successful episode's last windows used to end in
    zeros, a spurious success feature; the tail now repeats the reference's plan at those steps."""
    C, D = 10, 14
    closed = np.zeros((C, D), np.float32)
    closed[:, [6, 13]] = 1.0  # both grippers closed, as while holding a plug
    buf = ChunkReplayBuffer(100, 2, D, C, 2, 0.99)
    T = 23
    for t in range(T):
        buf.add(np.full(2, t), closed[0], closed, float(t == T - 1))
    buf.end_episode(None, terminated=True)
    d = buf.get(slice(0, len(buf)))
    short = np.flatnonzero(d["n_valid"] < C)
    assert len(short) == 5  # t = 14, 16, 18, 20, 22
    assert (d["action"][short][..., [6, 13]] == 1.0).all()  # the gripper stays closed in every entry


def test_end_episode_requires_a_reason_and_final_state_for_truncation():
    buf = ChunkReplayBuffer(10, 2, 1, 4, 2, 0.9)
    buf.add([0, 0], [0], np.zeros((4, 1)), 0.0)
    with pytest.raises(ValueError, match="exactly one"):
        buf.end_episode([0, 0])
    with pytest.raises(ValueError, match="final_x"):
        buf.end_episode(None, truncated=True)
    assert buf.end_episode(None, terminated=True) == 1  # no final reference: zeros
    np.testing.assert_array_equal(buf.get(0)["next_reference"], 0)
    with pytest.raises(ValueError, match="reference chunk"):  # a per-step reference action is refused
        buf.add([0, 0], [0], [0.5], 0.0)


def test_capacity_is_fifo():
    buf = ChunkReplayBuffer(5, 1, 1, 2, 2, 0.9)
    for t in range(20):
        buf.add([t], [0], [[0], [0]], 0.0)
    buf.end_episode([20], truncated=True)
    assert len(buf) == 5 and buf.num_added == 10
    assert sorted(buf.get(slice(0, 5))["x"][:, 0]) == [10, 12, 14, 16, 18]


def test_intervention_stores_human_action_as_reference():
    buf = ChunkReplayBuffer(100, 2, 2, 2, 2, 0.9)
    human = np.array([0.7, -0.2])
    ref = np.full((2, 2), 0.5)
    buf.add([0, 0], [0.1, 0.1], ref, 0.0)
    buf.add([1, 1], human, ref, 0.0, intervention=True)
    buf.add([2, 2], [0.1, 0.1], ref, 0.0)
    buf.end_episode([3, 3], truncated=True)
    assert buf.num_intervention_steps == 1
    d = buf.get(0)
    np.testing.assert_allclose(d["reference"], [[0.5, 0.5], human])  # ref <- a_human
    np.testing.assert_allclose(d["action"], [[0.1, 0.1], human])
    assert d["intervention"] == pytest.approx(0.5)
    assert buf.get(1)["intervention"] == 0.0


def test_buffer_state_dict_round_trip_is_exact():
    cfg = tiny_cfg()
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    for t in range(9):  # leave an episode half-finished
        buf.add(rng.normal(size=6), rng.uniform(-1, 1, 3), rng.uniform(-1, 1, (4, 3)), 0.0)
    blob = io.BytesIO()
    torch.save(buf.state_dict(), blob)
    blob.seek(0)
    restored = ChunkReplayBuffer(cfg.replay_capacity, 6, 3, cfg.chunk, cfg.stride, cfg.gamma)
    restored.load_state_dict(torch.load(blob, weights_only=False))
    assert len(restored) == len(buf) and restored.num_added == buf.num_added
    for b in (buf, restored):  # finish the episode identically in both
        b.add(np.ones(6), np.zeros(3), np.zeros((4, 3)), 1.0)
        b.end_episode(np.ones(6), terminated=True)
    full = slice(0, len(buf))
    for k, v in buf.get(full).items():
        np.testing.assert_array_equal(v, restored.get(full)[k], err_msg=k)
    b1 = buf.sample(32, np.random.default_rng(5))
    b2 = restored.sample(32, np.random.default_rng(5))
    for k in b1:
        assert torch.equal(b1[k], b2[k]), k
    wrong = ChunkReplayBuffer(cfg.replay_capacity, 6, 3, cfg.chunk, 1, cfg.gamma)
    with pytest.raises(ValueError, match="stride"):
        wrong.load_state_dict(buf.state_dict())


# --- agent -----------------------------------------------------------------------------------

def test_reference_dropout_hits_half_of_each_actor_batch():
    cfg = tiny_cfg(batch_size=256)
    agent = RLTAgent(cfg)
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    zeroed = []

    def spy(module, inputs):  # what the actor network really receives, in the actor update only
        if torch.is_grad_enabled():
            ref_part = inputs[0][:, cfg.state_dim:]
            zeroed.append((ref_part == 0).all(dim=1).float().mean().item())

    handle = agent.actor.net.register_forward_pre_hook(spy)
    infos = [agent.update(buf.sample(cfg.batch_size, rng)) for _ in range(60)]
    handle.remove()
    assert len(zeroed) == 30  # one actor update per two critic updates
    assert abs(np.mean(zeroed) - 0.5) < 0.05
    reported = [i["actor/ref_dropped_frac"] for i in infos if "actor/ref_dropped_frac" in i]
    np.testing.assert_allclose(reported, zeroed)
    g = torch.Generator().manual_seed(0)
    fr = np.mean([drop_reference(torch.ones(256, 4, 3), 0.5, g)[1].float().mean().item() for _ in range(200)])
    assert abs(fr - 0.5) < 0.01


def test_without_pass_through_actor_ignores_reference():
    cfg = tiny_cfg(use_reference_in_actor=False)
    agent = RLTAgent(cfg)
    assert agent.actor.net[0].in_features == cfg.state_dim
    x = np.random.default_rng(0).normal(size=(8, cfg.state_dim))
    r1 = np.random.default_rng(1).uniform(-1, 1, (8, cfg.chunk, cfg.action_dim))
    r2 = np.random.default_rng(2).uniform(-1, 1, (8, cfg.chunk, cfg.action_dim))
    np.testing.assert_array_equal(agent.act(x, r1, deterministic=True), agent.act(x, r2, deterministic=True))
    with_ref = RLTAgent(tiny_cfg())
    assert not np.allclose(with_ref.act(x, r1, deterministic=True), with_ref.act(x, r2, deterministic=True))
    agent.update(filled_buffer(cfg).sample(cfg.batch_size, np.random.default_rng(0)))  # still trains


def _params(agent):
    return [p.detach().clone() for m in (agent.actor, agent.critic, agent.critic_target) for p in m.parameters()]


def test_same_seed_same_updates():
    cfg = tiny_cfg()
    buf = filled_buffer(cfg)
    runs = []
    for seed in (0, 0, 1):
        agent = RLTAgent(tiny_cfg(seed=seed))
        rng = np.random.default_rng(0)
        infos = [agent.update(buf.sample(cfg.batch_size, rng)) for _ in range(5)]
        runs.append((infos, _params(agent), agent.act(np.zeros(6), np.zeros((4, 3)))))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(p, q) for p, q in zip(runs[0][1], runs[1][1]))
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    assert runs[0][0] != runs[2][0]


def test_agent_kill_and_resume_gives_identical_next_updates():
    cfg = tiny_cfg()
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    agent = RLTAgent(cfg)
    for _ in range(3):  # odd count: the next update is an actor update
        agent.update(buf.sample(cfg.batch_size, rng))
    agent.act(np.zeros(6), np.zeros((4, 3)))
    blob = io.BytesIO()
    torch.save(agent.state_dict(), blob)
    blob.seek(0)
    resumed = RLTAgent(tiny_cfg(seed=123))  # different init; everything must come from the checkpoint
    with pytest.raises(ValueError, match="seed"):
        resumed.load_state_dict(agent.state_dict())
    resumed = RLTAgent(cfg)
    resumed.load_state_dict(torch.load(blob, weights_only=False))
    batches = [buf.sample(cfg.batch_size, rng) for _ in range(3)]
    infos_a = [agent.update(b) for b in batches]
    infos_b = [resumed.update(b) for b in batches]
    assert infos_a == infos_b and "actor/loss" in infos_a[0]
    assert all(torch.equal(p, q) for p, q in zip(_params(agent), _params(resumed)))
    np.testing.assert_array_equal(agent.act(np.ones(6), np.zeros((4, 3))), resumed.act(np.ones(6), np.zeros((4, 3))))


def test_actor_every_second_critic_update_and_targets_move_slowly():
    cfg = tiny_cfg(tau=0.01)
    agent = RLTAgent(cfg)
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    before = [p.clone() for p in agent.critic_target.parameters()]
    infos = [agent.update(buf.sample(cfg.batch_size, rng)) for _ in range(4)]
    assert ["actor/loss" in i for i in infos] == [False, True, False, True]
    assert agent.num_critic_updates == 4 and agent.num_actor_updates == 2
    for p0, tp, p in zip(before, agent.critic_target.parameters(), agent.critic.parameters()):
        assert (tp - p0).abs().max() <= (p - p0).abs().max() + 1e-7  # lags the online critic
    assert agent.updates_owed(10) == cfg.utd_ratio * 10 - 4
    assert RLTConfig().updates_per_chunk_step == 25  # the paper's G at C=10, stride 2, UTD 5


def test_td_target_stays_in_the_sparse_return_range():
    # A target critic that predicts far outside [0, 1] (what a runaway critic does) cannot pull
    # the online critic's regression targets with it; -inf/inf gives the plain target back.
    batch = filled_buffer(tiny_cfg()).sample(64, np.random.default_rng(0))
    targets = {}
    for lo, hi in ((0.0, 1.0), (float("-inf"), float("inf"))):
        agent = RLTAgent(tiny_cfg(target_min=lo, target_max=hi))
        with torch.no_grad():
            agent.critic_target.q1.net[-1].bias.fill_(50.0)
            agent.critic_target.q2.net[-1].bias.fill_(50.0)
        targets[hi] = agent.update(batch)["critic/target"]
    assert 0.0 <= targets[1.0] <= 1.0
    assert targets[float("inf")] > 10.0
    with pytest.raises(ValueError, match="target_min"):
        RLTConfig(target_min=1.0, target_max=0.0)


def test_nan_loss_raises_floating_point_error():
    cfg = tiny_cfg()
    agent = RLTAgent(cfg)
    batch = filled_buffer(cfg).sample(cfg.batch_size, np.random.default_rng(0))
    batch["reward"][3] = float("nan")
    before = _params(agent)
    with pytest.raises(FloatingPointError, match="critic loss"):
        agent.update(batch)
    assert all(torch.equal(p, q) for p, q in zip(before, _params(agent)))  # nothing was stepped


def test_bf16_autocast_losses_close_to_fp32():
    cfg = tiny_cfg(hidden_dims=(64, 64), batch_size=256)
    buf = filled_buffer(cfg)
    out = {}
    for bf16 in (False, True):
        agent = RLTAgent(tiny_cfg(hidden_dims=(64, 64), batch_size=256))
        agent.bf16 = bf16  # the bf16 path itself, on any CPU (resolve_bf16 would refuse it on AVX2)
        rng = np.random.default_rng(0)
        out[bf16] = [agent.update(buf.sample(256, rng)) for _ in range(6)]
    for i32, i16 in zip(out[False], out[True]):
        for k in ("critic/loss", "actor/loss"):
            if k in i32:
                assert i16[k] == pytest.approx(i32[k], rel=0.02, abs=0.005), k


def test_fp32_by_default_and_bf16_only_where_the_cpu_has_it(monkeypatch):
    """Issue 19: bf16 autocast ran 12x slower on an AVX2-only CPU. It is off by default, and a
    request on a CPU without native bf16 warns and runs fp32; with native bf16 it is honoured."""
    from rlt.rl import precision

    assert RLTConfig().bf16_autocast is False and RLTAgent(tiny_cfg()).bf16 is False
    monkeypatch.setattr(precision, "native_bf16", lambda: False)
    with pytest.warns(RuntimeWarning, match="no native bf16.*fp32"):
        agent = RLTAgent(tiny_cfg(bf16_autocast=True))
    assert agent.bf16 is False
    monkeypatch.setattr(precision, "native_bf16", lambda: True)
    assert RLTAgent(tiny_cfg(bf16_autocast=True)).bf16 is True
    assert precision.cpu_capability().split("+")[0] == torch.backends.cpu.get_cpu_capability()


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="chunk"):
        RLTConfig(chunk=0)
    with pytest.raises(ValueError, match="reference_dropout"):
        RLTConfig(reference_dropout=1.5)
    with pytest.raises(ValueError, match="bc_reduction"):
        RLTConfig(bc_reduction="l1")
    with pytest.raises(ValueError, match="state_norm"):
        RLTConfig(state_norm="batch_norm")
    with pytest.raises(ValueError, match="stride"):
        RLTConfig(chunk=1)  # stride 2 > chunk 1: the w/o-chunk ablation must also set stride=1
    with pytest.raises(ValueError, match="unknown key"):
        RLTConfig.from_dict({"betta": 0.1})
    assert RLTConfig.from_dict(RLTConfig(hidden_dims=(512, 512, 512)).to_dict()).hidden_dims == (512, 512, 512)


@pytest.mark.parametrize("overrides", [
    {"beta": 0.0},  # w/o BC
    {"chunk": 1, "stride": 1},  # w/o chunk
    {"use_reference_in_actor": False},  # w/o pass-through
    {"hidden_layer_norm": True, "state_norm": "layer_norm", "bc_reduction": "sum"},
    {"state_norm": "none"},
    {"target_noise_std": 0.0, "reference_dropout": 0.0, "critic_updates_per_actor_update": 1},
], ids=["no_bc", "no_chunk", "no_pass_through", "norms", "no_state_norm", "no_noise"])
def test_ablation_configs_train(overrides):
    cfg = tiny_cfg(**overrides)
    buf = filled_buffer(cfg)
    agent = RLTAgent(cfg)
    rng = np.random.default_rng(0)
    infos = [agent.update(buf.sample(cfg.batch_size, rng)) for _ in range(4)]
    assert all(np.isfinite(v) for i in infos for v in i.values())
    assert agent.act(np.zeros(cfg.state_dim), np.zeros((cfg.chunk, cfg.action_dim))).shape == (cfg.chunk, cfg.action_dim)


@pytest.mark.parametrize("bf16", [False, True])
def test_multi_tensor_optimizer_steps_match_the_per_tensor_loops(bf16, monkeypatch):
    """RLTAgent's foreach Adam, foreach grad clipping and multi-tensor Polyak step give bit-for-bit
    the weights of torch's default per-tensor Adam loop, a per-tensor clip and a per-tensor lerp (so
    the speed-up changed no result). A tiny clip norm makes every update clip."""
    cfg = tiny_cfg(grad_clip=0.01)
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    batches = [buf.sample(cfg.batch_size, rng) for _ in range(20)]
    fast, loop = RLTAgent(cfg), RLTAgent(cfg)
    fast.bf16 = loop.bf16 = bf16  # the bf16 path itself, on any CPU
    for batch in batches:
        fast.update(batch)
    loop.actor_opt = torch.optim.Adam(loop.actor.parameters(), lr=cfg.actor_lr, foreach=False)
    loop.critic_opt = torch.optim.Adam(loop.critic.parameters(), lr=cfg.critic_lr, foreach=False)

    def polyak_loop():
        with torch.no_grad():
            for p, tp in zip(loop.critic.parameters(), loop.critic_target.parameters()):
                tp.lerp_(p, cfg.tau)

    loop._polyak = polyak_loop
    clip = torch.nn.utils.clip_grad_norm_
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", lambda p, m, foreach=None: clip(p, m, foreach=False))
    for batch in batches:
        loop.update(batch)
    for name in ("actor", "critic", "critic_target"):
        for (k, a), b in zip(getattr(fast, name).state_dict().items(), getattr(loop, name).state_dict().values()):
            assert torch.equal(a, b), f"{name}.{k}"


def test_fused_adam_is_the_learner_processes_choice_and_does_not_travel_in_checkpoints():
    """The async learner processes run torch's fused Adam; a checkpoint they write must not switch
    a synchronous agent that loads it off the bit-identical multi-tensor path."""
    cfg = tiny_cfg()
    buf = filled_buffer(cfg)
    rng = np.random.default_rng(0)
    learner = RLTAgent(cfg)
    learner.use_fused_adam()
    for _ in range(4):
        learner.update(buf.sample(cfg.batch_size, rng))
    assert all(g["fused"] for g in learner.critic_opt.param_groups)
    sync = RLTAgent(cfg)  # deep copies: an optimizer loads moment tensors without copying them
    sync.load_state_dict(copy.deepcopy(learner.state_dict()))
    for opt in (sync.actor_opt, sync.critic_opt):
        assert all(g["foreach"] and not g["fused"] for g in opt.param_groups)
    sync.update(buf.sample(cfg.batch_size, rng))  # the loaded moments and step count carry on
    assert all(float(st["step"]) == 5 for st in sync.critic_opt.state.values())


def test_ready_batches_carry_the_td_target_and_give_the_same_critic_update():
    """The split learner's ring: a prepared batch holds the sampled transitions plus the TD target
    from the producer's actor and target critics, and a critic update on it equals one that samples
    the same batch and computes the target itself from the same state. A full ring refuses, an
    empty one returns None."""
    import multiprocessing as mp

    from rlt.rl.learner import ReadyBatches

    cfg = tiny_cfg()
    buf = filled_buffer(cfg)
    ring = ReadyBatches(mp.get_context("spawn"), cfg, slots=2)
    reader = copy.copy(ring)  # the consumer process's copy: same slots and semaphores, own place
    assert reader.take() is None
    producer, direct, consumer = RLTAgent(cfg), RLTAgent(cfg), RLTAgent(cfg)
    batches = [buf.sample(cfg.batch_size, np.random.default_rng(s)) for s in range(3)]
    it = iter(batches)
    assert ring.put(producer, lambda: dict(next(it)))
    views, release = reader.take()
    for k in ("x", "action"):
        assert torch.equal(views[k], batches[0][k].float()), k
    consumer.update_critic(views)  # the producer's target critics = the consumer's, before it steps
    release()
    direct.update_critic(batches[0])  # same start state and noise stream as the producer
    for a, b in zip(consumer.critic.parameters(), direct.critic.parameters()):
        assert torch.equal(a, b)
    assert ring.put(producer, lambda: dict(next(it))) and ring.put(producer, lambda: dict(next(it)))
    assert not ring.put(producer, lambda: dict(batches[0]))  # full: nothing sampled
    reader.take()[1]()
    assert ring.put(producer, lambda: dict(batches[0]))  # a released slot is free again


# --- semantics of the actor loss (issue 19) ---------------------------------------------------

def _constant_critic(agent: RLTAgent, value: float = 0.5) -> None:
    """Q(x, a) = value for every input: no action is better than another."""
    with torch.no_grad():
        for q in (agent.critic.q1, agent.critic.q2):
            q.net[-1].weight.zero_()
            q.net[-1].bias.fill_(value)


@pytest.mark.parametrize("beta", [0.0, 10.0])
def test_with_a_constant_critic_beta_alone_pulls_the_actor_to_the_reference(beta):
    """-Q + beta ||a - ref||^2 with a frozen constant critic: -Q has no gradient, so a large beta
    drives the actor's mean to the reference, and beta = 0 leaves the actor exactly where it was."""
    cfg = tiny_cfg(beta=beta, actor_lr=3e-3, batch_size=256)
    agent = RLTAgent(cfg)
    _constant_critic(agent)
    batch = filled_buffer(cfg, n_episodes=20).sample(256, np.random.default_rng(0))
    agent.fit_state_normalization(batch["x"])

    def dist():
        with torch.no_grad():
            mean = agent.actor(batch["x"], batch["reference"])
            return bc_distance(mean, batch["reference"], "step_mean").mean().item()

    before, params0 = dist(), [p.clone() for p in agent.actor.parameters()]
    critic0 = [p.clone() for p in agent.critic.parameters()]
    for _ in range(300):
        agent.update_actor(batch)  # actor updates only: the critic stays frozen
    assert all(torch.equal(a, b) for a, b in zip(critic0, agent.critic.parameters()))
    if beta == 0.0:
        assert all(torch.equal(a, b) for a, b in zip(params0, agent.actor.parameters()))
        assert dist() == before
    else:
        assert dist() < 0.1 * before


def test_the_target_actor_gets_the_undropped_reference():
    """Reference dropout is a training device of the actor update; the TD target's a' =
    pi(x', ref') sees the stored ref' unchanged, as the actor always does at inference."""
    cfg = tiny_cfg(reference_dropout=0.9)
    agent = RLTAgent(cfg)
    batch = filled_buffer(cfg).sample(cfg.batch_size, np.random.default_rng(0))
    seen = {"target": [], "actor": []}

    def spy(module, inputs):
        seen["actor" if torch.is_grad_enabled() else "target"].append(inputs[1].clone())

    handle = agent.actor.register_forward_pre_hook(spy)
    agent.update(batch)
    agent.update(batch)  # the second update also runs the actor update
    handle.remove()
    assert len(seen["target"]) == 2 and len(seen["actor"]) == 1
    for ref in seen["target"]:
        assert torch.equal(ref, batch["next_reference"])
    dropped = (seen["actor"][0] == 0).flatten(1).all(1).float().mean().item()
    assert dropped > 0.7  # the actor update did drop (p = 0.9)


def test_state_standardization_is_fitted_once_frozen_and_saved():
    cfg = tiny_cfg()
    agent = RLTAgent(cfg)
    xs = np.random.default_rng(0).normal(3.0, 0.01, size=(500, cfg.state_dim))  # millimetre-scale spread
    agent.fit_state_normalization(xs)
    norm = agent.actor.state_norm
    np.testing.assert_allclose(norm(torch.as_tensor(xs[:1], dtype=torch.float32)).numpy(),
                               ((xs[:1] - xs.mean(0)) / xs.std(0, ddof=1)), rtol=1e-3, atol=1e-3)
    with pytest.raises(RuntimeError, match="frozen"):
        agent.fit_state_normalization(xs)
    agent.update(filled_buffer(cfg).sample(cfg.batch_size, np.random.default_rng(0)))
    assert torch.equal(agent.critic_target.q1.state_norm.mean, norm.mean)  # the targets carry the same stats
    resumed = RLTAgent(cfg)
    resumed.load_state_dict(copy.deepcopy(agent.state_dict()))
    assert resumed.state_normalization_fitted and torch.equal(resumed.actor.state_norm.std, norm.std)
    # never fitted (e.g. the DSRL baseline): the first update fits on its batch
    fresh = RLTAgent(cfg)
    fresh.update(filled_buffer(cfg).sample(cfg.batch_size, np.random.default_rng(0)))
    assert fresh.state_normalization_fitted


def test_td_target_clip_counts_are_kept():
    batch = filled_buffer(tiny_cfg()).sample(64, np.random.default_rng(0))
    agent = RLTAgent(tiny_cfg())
    with torch.no_grad():
        agent.critic_target.q1.net[-1].bias.fill_(50.0)
        agent.critic_target.q2.net[-1].bias.fill_(50.0)
    agent.update(batch)
    st = agent.td_stats
    bootstrapped = int((batch["terminal"] == 0).sum())
    assert st["targets"] == 64 and st["clipped_high"] == bootstrapped and st["clipped_low"] == 0
    assert RLTAgent(tiny_cfg()).td_stats["targets"] == 0
