"""The RL token (Eq. 1-2): shapes, causality, no VLA gradient, information content, checkpoint pairing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rlt.rl_token.model import RLToken, RLTokenConfig, rl_state_token, rl_token_inputs
from rlt.rl_token.checkpoint import CheckpointMismatchError, load_rl_token, load_vla_and_rl_token, save_rl_token
from rlt.rl_token.train import evaluate_rl_token, finetune_with_rl_token
from rlt.vla.checkpoint import save_vla
from rlt.vla.dataset import ChunkDataset
from rlt.vla.model import VLA, VLAConfig
from rlt.vla.train import TrainConfig

torch.set_num_threads(1)

TINY = dict(image_size=32, d_model=32, n_layers=2, n_heads=2, stem_channels=16, max_lang_tokens=6, vocab_size=64,
            expert_d_model=32, expert_layers=1, expert_heads=2, expert_steps_per_token=2)
TOK = dict(width=32, token_dim=16, n_heads=2, enc_layers=1, dec_layers=1)


def tiny_pair(seed=0):
    torch.manual_seed(seed)
    vla = VLA(VLAConfig(**TINY))
    return vla, RLToken(RLTokenConfig.for_vla(vla.config, **TOK))


def blob_episode(rng, T=64, size=32, blob=8):
    """Every frame shows one colored square at a random position: a per-sample latent in the images."""
    imgs = np.full((T, 3, size, size, 3), 30, np.uint8)
    for t in range(T):
        y, x = rng.integers(0, size - blob, 2)
        imgs[t, :, y : y + blob, x : x + blob] = rng.integers(80, 256, 3)
    return {"images": imgs, "proprio": np.zeros((T, 28), np.float32), "actions": np.zeros((T, 14), np.float32),
            "instruction": "insert the ethernet cable"}


def test_shapes_and_language_dropped():
    vla, tok = tiny_pair()
    assert tok.config.num_tokens == vla.num_tokens - 6
    z = torch.randn(3, tok.config.num_tokens, 32)
    assert tok(z).shape == (3, 16)
    with pytest.raises(ValueError, match="RLToken expects z"):
        tok(torch.randn(3, vla.num_tokens, 32))
    ep = blob_episode(np.random.default_rng(0), T=2)
    batch = {"images": ep["images"], "proprio": ep["proprio"], "instruction": [ep["instruction"]] * 2}
    assert rl_state_token(vla, tok, batch).shape == (2, 16)


def test_decoder_is_causal_and_loss_does_not_reach_vla_tokens():
    _, tok = tiny_pair()
    tok.eval()
    z = torch.randn(2, tok.config.num_tokens, 32)
    z_rl = tok(z)
    z2 = z.clone()
    z2[:, 10:] += 1.0
    p1, p2 = tok.decode(z_rl, z), tok.decode(z_rl, z2)
    # prediction i sees [z_rl, z_1..z_{i-1}]: outputs 0..10 cannot depend on z_11.. (0-based z[:, 10:])
    assert torch.allclose(p1[:, :11], p2[:, :11], atol=1e-6) and not torch.allclose(p1[:, 11:], p2[:, 11:])
    tok.train()
    zg = torch.randn(2, tok.config.num_tokens, 32, requires_grad=True)
    tok.loss(zg).backward()
    assert zg.grad is None


def test_context_dropout_is_applied_in_training_only():
    _, tok = tiny_pair()
    z = torch.randn(4, tok.config.num_tokens, 32)
    tok.eval()
    assert tok.loss(z) == tok.loss(z)
    tok.train()
    torch.manual_seed(0)
    a = tok.loss(z)
    torch.manual_seed(1)
    assert a != tok.loss(z)
    assert tok.loss(z, context_dropout=0.0) == tok.loss(z, context_dropout=0.0)


def test_rl_token_carries_image_information():
    rng = np.random.default_rng(0)
    train = ChunkDataset([blob_episode(rng) for _ in range(8)])
    held_out = ChunkDataset([blob_episode(rng) for _ in range(2)])
    vla, tok = tiny_pair()
    hist = finetune_with_rl_token(vla, tok, train, TrainConfig(steps=250, batch_size=32, rl_token_lr=3e-3, alpha=0.0,
                                                                 log_every=50, progress=False))
    d = evaluate_rl_token(vla, tok, held_out, n=128)
    print({k: round(v, 4) for k, v in d.items()}, "train L_ro", [round(x, 4) for x in hist["loss_ro"]])
    assert hist["loss_ro"][-1] < hist["loss_ro"][0]
    assert d["no_ctx/loss_true"] < 0.8 * d["no_ctx/loss_zero"]
    assert d["no_ctx/loss_true"] < 0.8 * d["no_ctx/loss_shuffled"]
    assert d["train_ctx/loss_true"] < 0.8 * d["train_ctx/loss_shuffled"]


def test_checkpoint_pairing(tmp_path):
    vla, tok = tiny_pair(0)
    other, _ = tiny_pair(1)
    save_vla(vla, tmp_path / "vla.pt")
    save_vla(other, tmp_path / "other.pt")
    save_rl_token(tok, tmp_path / "tok.pt", vla)
    v2, t2 = load_vla_and_rl_token(tmp_path / "vla.pt", tmp_path / "tok.pt", device="cpu")
    assert t2.vla_hash == v2.checkpoint_hash
    sd = tok.state_dict()
    assert all(torch.equal(sd[k], v) for k, v in t2.state_dict().items())
    z = torch.randn(2, tok.config.num_tokens, 32)
    assert torch.equal(tok.eval()(z), t2.eval()(z))
    with pytest.raises(CheckpointMismatchError, match="trained against VLA"):
        load_vla_and_rl_token(tmp_path / "other.pt", tmp_path / "tok.pt", device="cpu")
    with pytest.raises(CheckpointMismatchError):
        load_rl_token(tmp_path / "tok.pt", vla=other)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="context_dropuot"):
        RLTokenConfig.from_dict({"context_dropuot": 0.5})
    with pytest.raises(ValueError, match="RLTokenConfig.context_dropout"):
        RLTokenConfig(context_dropout=1.5)
    with pytest.raises(ValueError, match="RLTokenConfig.n_heads"):
        RLTokenConfig(width=30, n_heads=4)
    vla, _ = tiny_pair()
    bad = RLTokenConfig(input_dim=32, num_tokens=5)
    with pytest.raises(ValueError, match="num_tokens"):
        rl_token_inputs(vla, torch.randn(1, vla.num_tokens, 32), bad)


def test_the_model_package_does_not_export_the_token():
    """Fine-tuning with the RL token and its checkpoints live in rlt.rl_token; rlt.vla, which the
    token is built on, has none of their names (the forwarding shims are gone: every caller moved)."""
    import rlt.vla.checkpoint as vla_ckpt
    import rlt.vla.recipes as vla_recipes

    for mod, name in ((vla_ckpt, "load_vla_and_rl_token"), (vla_ckpt, "save_rl_token"),
                      (vla_recipes, "FinetuneConfig"), (vla_recipes, "run_finetune")):
        assert not hasattr(mod, name), f"{mod.__name__}.{name}"
