"""The stand-in VLA: shapes, flow noise injection, overfitting, checkpoints, config validation, training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rlt.rl_token.model import RLToken, RLTokenConfig
from rlt.rl_token.train import finetune_with_rl_token
from rlt.vla.checkpoint import load_vla, save_vla, vla_hash
from rlt.vla.dataset import ChunkDataset, collate_chunks
from rlt.vla.model import ACTION_DIM, CAMERAS, PROPRIO_DIM, ROTATION_DIMS, VLA, VLAConfig
from rlt.vla.policy import VLAPolicy, obs_to_batch
from rlt.vla.recipes import PretrainConfig
from rlt.vla.train import TrainConfig, lr_factor, pretrain

torch.set_num_threads(1)

TINY = dict(image_size=32, d_model=32, n_layers=2, n_heads=2, stem_channels=16, max_lang_tokens=6, vocab_size=64,
            expert_d_model=32, expert_layers=1, expert_heads=2, expert_steps_per_token=2)


def episode(rng, T=12, instruction="insert the ethernet cable"):
    return {"images": rng.integers(0, 256, (T, 3, 32, 32, 3), dtype=np.uint8),
            "proprio": rng.normal(size=(T, PROPRIO_DIM)).astype(np.float32),
            "actions": np.clip(np.cumsum(rng.normal(size=(T, ACTION_DIM)) * 0.2, 0), -1, 1).astype(np.float32),
            "instruction": instruction}


def tiny_vla(seed=0, **overrides) -> VLA:
    torch.manual_seed(seed)
    return VLA(VLAConfig(**{**TINY, **overrides})).eval()


def quiet(**kw) -> TrainConfig:
    return TrainConfig(progress=False, **kw)


def test_env_conventions_match():
    from rlt.envs import base

    assert CAMERAS == base.CAMERAS and ACTION_DIM == base.ACTION_DIM and PROPRIO_DIM == base.PROPRIO_DIM


def test_dataset_pads_and_masks_chunk_at_episode_end():
    ep = episode(np.random.default_rng(0), T=60)
    ds = ChunkDataset([ep])
    assert len(ds) == 60
    s = ds[55]
    assert s["actions"].shape == (50, ACTION_DIM) and s["action_mask"].sum() == 5
    np.testing.assert_array_equal(s["actions"][:5], ep["actions"][55:])
    np.testing.assert_array_equal(s["actions"][5:], np.repeat(ep["actions"][-1:], 45, 0))
    b = collate_chunks([ds[0], ds[59]])
    assert b["images"].dtype == torch.uint8 and b["images"].shape == (2, 3, 32, 32, 3)
    assert b["action_mask"].dtype == torch.bool and b["instruction"] == [ep["instruction"]] * 2


def test_embed_layout_and_language_conditioning():
    vla = tiny_vla()
    b = collate_chunks([ChunkDataset([episode(np.random.default_rng(0))])[0]] * 2)
    b["instruction"] = ["insert the ethernet cable", "fasten the zip tie"]
    z = vla.embed(b)
    assert z.shape == (2, vla.num_tokens, 32)
    sl = vla.token_slices
    assert sl["proprio"].stop == vla.num_tokens and sl["language"].stop - sl["language"].start == 6
    assert len(vla.token_indices(drop_language=True)) == vla.num_tokens - 6
    assert not torch.allclose(z[0, sl["image"]], z[1, sl["image"]]), "instruction must condition the tokens"


def test_chunk_shape_range_and_noise_injection():
    vla = tiny_vla()
    b = collate_chunks([ChunkDataset([episode(np.random.default_rng(1))])[i] for i in range(3)])
    g = torch.Generator().manual_seed(0)
    n1, n2 = torch.randn(3, 50, ACTION_DIM, generator=g), torch.randn(3, 50, ACTION_DIM, generator=g)
    c1, c1b, c2 = vla.sample_chunk(b, noise=n1), vla.sample_chunk(b, noise=n1), vla.sample_chunk(b, noise=n2)
    assert c1.shape == (3, 50, ACTION_DIM) and c1.abs().max() <= 1.0
    assert torch.equal(c1, c1b)
    assert (c1 - c2).abs().max() > 1e-3
    assert vla.sample_chunk(b, noise=n1, num_steps=3).shape == (3, 50, ACTION_DIM)
    with pytest.raises(ValueError, match="noise must have shape"):
        vla.sample_chunk(b, noise=torch.zeros(3, 10, ACTION_DIM))


def test_overfits_tiny_batch():
    rng = np.random.default_rng(0)
    ds = ChunkDataset([episode(rng, T=8)])
    vla = tiny_vla()
    vla.set_normalization(proprio_mean=np.zeros(28), proprio_std=np.ones(28), action_mean=np.zeros(14),
                          action_std=np.ones(14))
    b = collate_chunks([ds[i] for i in range(8)])
    g = torch.Generator().manual_seed(1)
    noise, t = torch.randn(8, 50, ACTION_DIM, generator=g), torch.rand(8, generator=g)

    def measure():
        with torch.no_grad():
            loss = vla.vla_loss(b, noise=noise, t=t).item()
            mse = ((vla.sample_chunk(b, noise=noise) - b["actions"]) ** 2)[b["action_mask"]].mean().item()
        return loss, mse

    loss0, mse0 = measure()
    hist = pretrain(vla, ds, quiet(steps=300, batch_size=8, lr=3e-3, weight_decay=0.0, log_every=50))
    loss1, mse1 = measure()
    print(f"overfit: flow loss {loss0:.4f} -> {loss1:.4f}; sampled-chunk MSE {mse0:.4f} -> {mse1:.4f}")
    assert hist["step"][-1] == 300
    assert loss1 < loss0 / 2, (loss0, loss1)
    assert mse1 < mse0 / 10, (mse0, mse1)


def test_training_is_deterministic_and_schedule_sized_to_steps():
    rng = np.random.default_rng(0)
    ds = ChunkDataset([episode(rng), episode(rng, instruction="install the screw")])
    cfg = quiet(steps=6, batch_size=4, log_every=2, warmup_frac=0.34, min_lr_ratio=0.1)
    h1, h2 = pretrain(tiny_vla(), ds, cfg), pretrain(tiny_vla(), ds, cfg)
    assert h1 == h2
    assert [lr_factor(s, cfg) for s in (0, 1)] == [0.5, 1.0]
    assert lr_factor(cfg.steps - 1, cfg) == pytest.approx(cfg.min_lr_ratio)
    assert h1["lr"][-1] == pytest.approx(cfg.lr * cfg.min_lr_ratio)


def test_ema_weights_average_the_steps_and_leave_training_unchanged():
    rng = np.random.default_rng(0)
    ds = ChunkDataset([episode(rng), episode(rng, instruction="install the screw")])
    cfg = quiet(steps=4, batch_size=4, log_every=2)
    plain, averaged, raw = tiny_vla(), tiny_vla(), {}
    start = {k: v.clone() for k, v in averaged.state_dict().items()}
    h_plain = pretrain(plain, ds, cfg)
    h_ema = pretrain(averaged, ds, quiet(steps=4, batch_size=4, log_every=2, ema_decay=0.999), raw_weights=raw)
    assert h_plain == h_ema  # the average never feeds back into training
    last = plain.state_dict()
    assert raw.keys() == last.keys() and all(torch.equal(raw[k], last[k]) for k in last)
    name = next(n for n, p in plain.named_parameters() if p.dim() == 2)
    ema = averaged.state_dict()[name]
    # the decay ramps from 0.1 ((1 + step) / (10 + step)): the average is neither the start nor the last step
    assert not torch.equal(ema, last[name]) and not torch.equal(ema, start[name])
    with pytest.raises(ValueError, match="TrainConfig.ema_decay"):
        TrainConfig(ema_decay=1.0)


def test_save_load_round_trip_is_bit_identical(tmp_path):
    vla = tiny_vla()
    vla.set_normalization(np.full(28, 0.5), np.full(28, 2.0), np.full(14, 0.1), np.full(14, 0.3))
    h = save_vla(vla, tmp_path / "vla.pt", meta={"stage": "test"})
    back = load_vla(tmp_path / "vla.pt", device="cpu").eval()
    assert back.checkpoint_hash == h == vla_hash(back) and back.config == vla.config
    sd, sd2 = vla.state_dict(), back.state_dict()
    assert sd.keys() == sd2.keys() and all(torch.equal(sd[k], sd2[k]) for k in sd)
    b = collate_chunks([ChunkDataset([episode(np.random.default_rng(2))])[i] for i in range(2)])
    noise = torch.randn(2, 50, ACTION_DIM)
    assert torch.equal(vla.sample_chunk(b, noise=noise), back.sample_chunk(b, noise=noise))
    assert not list(tmp_path.glob("*.tmp"))


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="d_modle"):
        VLAConfig.from_dict({"d_modle": 64})
    with pytest.raises(ValueError, match="VLAConfig.n_heads"):
        VLAConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="VLAConfig.image_size"):
        VLAConfig(image_size=40)
    with pytest.raises(ValueError, match="VLAConfig.dropout"):
        VLAConfig(dropout=1.5)
    with pytest.raises(ValueError, match="TrainConfig.steps"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="lrr"):
        TrainConfig.from_dict({"lrr": 1e-3})


def test_alpha_zero_leaves_vla_unchanged():
    rng = np.random.default_rng(0)
    ds = ChunkDataset([episode(rng)])
    vla = tiny_vla()
    before = {k: v.clone() for k, v in vla.state_dict().items()}
    tok = RLToken(RLTokenConfig.for_vla(vla.config, width=32, token_dim=16, n_heads=2, enc_layers=1, dec_layers=1))
    tok_before = {k: v.clone() for k, v in tok.state_dict().items()}
    hist = finetune_with_rl_token(vla, tok, ds, quiet(steps=5, batch_size=4, alpha=0.0, log_every=1))
    assert all(torch.equal(before[k], v) for k, v in vla.state_dict().items())
    assert all(p.grad is None for p in vla.parameters()) and all(p.requires_grad for p in vla.parameters())
    assert any(not torch.equal(tok_before[k], v) for k, v in tok.state_dict().items())
    assert hist["loss_vla"] == [0.0] * 5
    # alpha > 0 fine-tunes the VLA too
    finetune_with_rl_token(vla, tok, ds, quiet(steps=2, batch_size=4, alpha=1.0))
    assert any(not torch.equal(before[k], v) for k, v in vla.state_dict().items())


def test_frozen_backbone_finetunes_the_expert_alone_on_cached_embeddings():
    rng = np.random.default_rng(0)
    ds = ChunkDataset([episode(rng), episode(rng, T=9)])
    vla = tiny_vla()
    before = {k: v.clone() for k, v in vla.state_dict().items()}
    tok = RLToken(RLTokenConfig.for_vla(vla.config, width=32, token_dim=16, n_heads=2, enc_layers=1, dec_layers=1))
    from rlt.vla.train import embed_all
    z = embed_all(vla, ds)
    b = collate_chunks([ds[i] for i in (3, 15)])
    assert torch.allclose(z[[3, 15]], vla.embed(b), atol=1e-5)  # the cache is the per-step forward pass
    finetune_with_rl_token(vla, tok, ds, quiet(steps=3, batch_size=4, finetune_backbone=False,
                                               rl_token_batch_size=2))
    after = vla.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before if k.startswith("backbone."))
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("expert."))
    assert all(p.requires_grad for p in vla.parameters())  # restored
    with pytest.raises(ValueError, match="rl_token_batch_size"):
        TrainConfig(batch_size=4, rl_token_batch_size=5)


def test_policy_replans_every_prefix():
    vla = tiny_vla()
    obs = {c: np.zeros((32, 32, 3), np.uint8) for c in CAMERAS}
    obs["proprio"] = np.zeros(28, np.float32)
    pol = VLAPolicy(vla, execute_steps=20, seed=0)
    acts = [pol.act(obs, "insert the ethernet cable") for _ in range(45)]
    assert pol.num_replans == 3 and acts[0].shape == (14,) and acts[0].dtype == np.float32
    assert pol.reference_chunk(obs, "insert the ethernet cable").shape == (50, 14)
    pol.reset(seed=3)
    a = pol.act(obs, "x")
    pol.reset(seed=3)
    np.testing.assert_array_equal(a, pol.act(obs, "x"))


def test_policy_noise_scale_is_a_temperature():
    """Scale 0 integrates from x_1 = 0: one chunk per observation whatever the seed; the chunk of
    scale s is the one sampled from s times the same noise."""
    vla = tiny_vla()
    obs = {c: np.zeros((32, 32, 3), np.uint8) for c in CAMERAS}
    obs["proprio"] = np.zeros(28, np.float32)
    cold = [VLAPolicy(vla, seed=s, noise_scale=0.0).reference_chunk(obs, "x") for s in (0, 1)]
    np.testing.assert_array_equal(cold[0], cold[1])
    warm = VLAPolicy(vla, seed=0).reference_chunk(obs, "x")
    assert not np.allclose(warm, cold[0])
    half = VLAPolicy(vla, seed=0, noise_scale=0.5)
    noise = 0.5 * torch.randn(1, 50, ACTION_DIM, generator=torch.Generator().manual_seed(0))
    np.testing.assert_allclose(half.reference_chunk(obs, "x"), vla.sample_chunk(obs_to_batch(obs, "x"), noise=noise)[0].numpy(),
                               atol=1e-6)
    with pytest.raises(ValueError, match="noise_scale"):
        VLAPolicy(vla, noise_scale=-1.0)


def test_proprio_dropout_hides_proprio_in_training_only_unless_it_is_one():
    """p in (0, 1): some training samples see the learned "no proprio" token, inference always sees
    proprio; p = 1: the embedding never depends on proprio; p = 0 adds no parameter (old checkpoints load)."""
    batch = {"images": torch.zeros(8, 3, 32, 32, 3, dtype=torch.uint8), "proprio": torch.randn(8, 28),
             "instruction": ["x"] * 8}
    other = {**batch, "proprio": torch.randn(8, 28)}
    changed = lambda vla: (vla.embed(batch) - vla.embed(other)).abs().amax(dim=(1, 2)) > 1e-6
    half, never = tiny_vla(proprio_dropout=0.5), tiny_vla(proprio_dropout=1.0)
    with torch.no_grad():
        assert changed(half.eval()).all()
        torch.manual_seed(0)
        seen = changed(half.train())
        assert seen.any() and not seen.all()
        assert not changed(never.eval()).any() and not changed(never.train()).any()
    assert not any("no_proprio" in k for k in tiny_vla().state_dict())
    with pytest.raises(ValueError, match="proprio_dropout"):
        VLAConfig(proprio_dropout=1.5)


def loss_inputs(draws: int):
    """A tiny VLA, a batch of 6 frames of one episode and `draws` seeded (noise, t) pairs."""
    ds = ChunkDataset([episode(np.random.default_rng(0), T=6)])
    g = torch.Generator().manual_seed(0)
    return (tiny_vla(), collate_chunks([ds[i] for i in range(6)]),
            torch.randn(draws, 50, ACTION_DIM, generator=g), torch.rand(draws, generator=g))


def test_dim_weights_weight_each_action_dims_error():
    """Unit weights are the plain loss; weights w give the w-weighted mean over dimensions, so the
    rotation weight of TrainConfig puts that share of L_vla on the rotation dims."""
    vla, b, noise, t = loss_inputs(6)
    w = torch.ones(ACTION_DIM)
    w[list(ROTATION_DIMS)] = 5.0
    with torch.no_grad():
        plain = vla.vla_loss(b, noise=noise, t=t)
        torch.testing.assert_close(vla.vla_loss(b, noise=noise, t=t, dim_weights=torch.ones(ACTION_DIM)), plain)
        per_dim = torch.stack([vla.vla_loss(b, noise=noise, t=t, dim_weights=torch.eye(ACTION_DIM)[d])
                               for d in range(ACTION_DIM)])
        torch.testing.assert_close(vla.vla_loss(b, noise=noise, t=t, dim_weights=w), (per_dim * w).sum() / w.sum())
    with pytest.raises(ValueError, match="rotation_weight"):
        TrainConfig(rotation_weight=0.0)


def test_flow_samples_repeat_each_frame_with_its_own_draws():
    """K flow samples = the K=1 loss on the batch with every frame repeated K times (z computed once)."""
    vla, b, noise, t = loss_inputs(12)
    ds = ChunkDataset([episode(np.random.default_rng(0), T=6)])
    rep = collate_chunks([ds[i] for i in range(6) for _ in range(2)])
    with torch.no_grad():
        k2 = vla.vla_loss(b, noise=noise, t=t, flow_samples=2)
        flat = vla.vla_loss(rep, noise=noise, t=t)
    torch.testing.assert_close(k2, flat)
    with pytest.raises(ValueError, match="flow_samples"):
        TrainConfig(flow_samples=0)


def test_goal_conditioning_feeds_the_heads_prediction_to_the_expert_only_through_the_goal_loss(tmp_path):
    """The expert reads the goal head's prediction (its chunk changes with the head), the flow loss
    never reaches the head (stop-gradient), pretraining refuses an untrained head, and the
    conditioned VLA round-trips through a checkpoint; off, no parameter is added."""
    assert not any(k.startswith("expert.goal_in") for k in tiny_vla().state_dict())
    vla = tiny_vla(goal_conditioning=True)
    ds = ChunkDataset([episode(np.random.default_rng(0), T=6)])
    b = collate_chunks([ds[i] for i in range(6)])
    vla.vla_loss(b, flow_samples=2).backward()
    assert all(p.grad is None for p in vla.goal_head.parameters())
    assert vla.expert.goal_in.weight.grad.abs().sum() > 0
    noise = torch.randn(6, 50, ACTION_DIM, generator=torch.Generator().manual_seed(0))
    before = vla.sample_chunk(b, noise=noise)
    with torch.no_grad():
        vla.goal_head[-1].bias.add_(1.0)
    assert not torch.allclose(vla.sample_chunk(b, noise=noise), before)
    with pytest.raises(ValueError, match="goal_weight"):
        pretrain(vla, ds, quiet(steps=1))
    with pytest.raises(ValueError, match="goal_weight"):  # the stage's config, before any work
        PretrainConfig(model=vla.config, train=quiet())
    PretrainConfig(model=vla.config, train=quiet(goal_weight=1.0))
    tok = RLToken(RLTokenConfig.for_vla(vla.config, width=32, token_dim=16, n_heads=2, enc_layers=1, dec_layers=1))
    with pytest.raises(ValueError, match="goal_weight"):  # the backbone would move under the head
        finetune_with_rl_token(vla, tok, ds, quiet(steps=1, batch_size=4, alpha=1.0))
    finetune_with_rl_token(vla, tok, ds, quiet(steps=1, batch_size=4, alpha=0.0))  # a frozen VLA needs none
    save_vla(vla, tmp_path / "vla.pt")
    torch.testing.assert_close(load_vla(tmp_path / "vla.pt", device="cpu").eval().sample_chunk(b, noise=noise),
                               vla.sample_chunk(b, noise=noise))


def test_vla_package_imports_nothing_above_it():
    """Layering (STYLE.md): rlt.vla sits below the RL token, the RL loop, baselines, eval and report."""
    import subprocess
    import sys

    code = ("import sys, rlt; before = set(sys.modules)\n"
            "import rlt.vla, rlt.vla.model, rlt.vla.dataset, rlt.vla.demos, rlt.vla.policy, rlt.vla.train, "
            "rlt.vla.checkpoint, rlt.vla.recipes\n"
            "print(' '.join(sorted(m for m in set(sys.modules) - before if m.startswith('rlt.'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    above = ("rlt.rl_token", "rlt.rl", "rlt.baselines", "rlt.eval", "rlt.report", "rlt.vision", "rlt.runs", "rlt.grid")
    assert "rlt.vla.train" in loaded
    assert [m for m in loaded if m.split(".")[:2] in [a.split(".") for a in above]] == []
