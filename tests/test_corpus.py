"""The pretraining corpus: images on a frame stride (format and samples), DART bursts, the
generate_corpus stage end to end on a tiny config, and the pretraining recipe reading it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from rlt.check import check_params
from rlt.data.collect import DartConfig, Perturbation, run_teleop_episode
from rlt.data.demos import EpisodeData, decode_images, image_frames, load_dataset, load_episode, write_episode
from rlt.envs.base import CAMERAS
from rlt.envs.registry import make_env
from rlt.vla.dataset import ChunkDataset
from rlt.vla.demos import load_training_episodes

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "stages"))


def strided_episode(T=10, stride=3, size=16, seed=0) -> EpisodeData:
    rng = np.random.default_rng(seed)
    keep = np.arange(0, T, stride)
    return EpisodeData(task="ethernet", instruction="insert the ethernet cable into the port", setting="critical",
                       proprio=rng.standard_normal((T, 28)).astype(np.float32),
                       action=rng.uniform(-1, 1, (T, 14)).astype(np.float32), critical=np.zeros(T, bool),
                       images={c: rng.integers(0, 256, (len(keep), size, size, 3), dtype=np.uint8) for c in CAMERAS},
                       success=True, image_frames=keep)


def test_strided_images_round_trip_and_samples(tmp_path):
    ep = strided_episode()
    write_episode(tmp_path / "e.parquet", ep, episode=0, fps=50.0)
    df = load_episode(tmp_path / "e.parquet")
    assert len(df) == 10 and list(image_frames(df)) == [0, 3, 6, 9]
    for cam in CAMERAS:
        np.testing.assert_array_equal(decode_images(df, cam), ep.images[cam])
    episode = {"images": np.stack([ep.images[c] for c in CAMERAS], 1), "proprio": ep.proprio, "actions": ep.action,
               "instruction": ep.instruction, "image_frames": ep.image_frames}
    ds = ChunkDataset([episode], chunk_size=4)
    assert len(ds) == 4  # one sample per frame with images
    s = ds[2]  # frame 6: its own image, proprio and the chunk a_6..a_9
    np.testing.assert_array_equal(s["images"], episode["images"][2])
    np.testing.assert_array_equal(s["proprio"], ep.proprio[6])
    np.testing.assert_array_equal(s["actions"], ep.action[6:10])
    assert ds[3]["action_mask"].tolist() == [True, False, False, False]


@pytest.mark.parametrize("frames,match", [([1, 4], "increase from 0"), ([0, 0, 3], "increase from 0"),
                                          ([0, 12], "increase from 0")])
def test_bad_image_frames_are_rejected(tmp_path, frames, match):
    ep = strided_episode()
    ep.image_frames = np.array(frames)
    ep.images = {c: v[: len(frames)] for c, v in ep.images.items()}
    with pytest.raises(ValueError, match=match):
        write_episode(tmp_path / "e.parquet", ep, episode=0, fps=50.0)
    assert not (tmp_path / "e.parquet").exists()


def test_dart_perturbation_is_bursty_and_spares_the_grippers():
    p = Perturbation(DartConfig(noise_std=0.3, burst_rate=2.0, burst_seconds=0.2), dt=0.02, seed=0)
    out = np.array([p(critical=False) for _ in range(2000)])
    active = np.abs(out).sum(1) > 0
    assert 0.1 < active.mean() < 0.6, active.mean()  # bursts of ~10 steps, ~2 per second, not always on
    assert np.all(out[:, [6, 13]] == 0)
    assert 0.2 < out[active][:, :6].std() < 0.4
    cfg = DartConfig(noise_std=0.3, burst_rate=5.0, contact_scale=0.5)
    free, contact = Perturbation(cfg, 0.02, seed=1), Perturbation(cfg, 0.02, seed=1)
    for _ in range(200):  # the same draws: the critical phase scales them by contact_scale
        np.testing.assert_allclose(contact(critical=True), 0.5 * free(critical=False))


def test_dart_records_the_operator_and_off_means_identical():
    env = make_env("ethernet", "critical", render=False, image_size=16)
    plain = run_teleop_episode(env, None, 5, 6, record=True, image_stride=4)
    off = run_teleop_episode(env, None, 5, 6, record=True, dart=DartConfig(noise_std=0.0), image_stride=4)
    np.testing.assert_array_equal(plain.frames.action, off.frames.action)
    assert list(plain.frames.image_frames) == list(range(0, plain.steps, 4))
    assert plain.frames.images["base"].shape == (len(plain.frames.image_frames), 16, 16, 3)
    pert = run_teleop_episode(env, None, 5, 6, record=True, dart=DartConfig(noise_std=0.5, burst_rate=5.0))
    n = min(len(pert.frames.proprio), len(plain.frames.proprio))
    assert not np.allclose(pert.frames.proprio[:n], plain.frames.proprio[:n])  # the executed path moved
    # and the operator reacted to it: its recorded actions are not the unperturbed episode's
    assert not np.allclose(pert.frames.action[:n], plain.frames.action[:n])
    env.close()


def test_generate_corpus_stage_and_pretraining_reads_it(tmp_path):
    import generate_corpus as stage

    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["generate_corpus"].update(episodes_critical=2, episodes_full=1, image_stride=5, workers=1, image_size=16)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    r = CliRunner().invoke(stage.main, ["--task", "ethernet", "--params", str(tmp_path / "params.yaml"),
                                        "--out-dir", str(tmp_path / "corpus"), "--report-dir", str(tmp_path / "rep"),
                                        "--no-progress"])
    assert r.exit_code == 0, r.output
    ds = load_dataset(tmp_path / "corpus" / "ethernet")
    assert ds.info["kind"] == "corpus" and ds.info["image_stride"] == 5 and len(ds) == 3
    assert ds.info["image_frames"] == sum(-(-int(n) // 5) for n in ds.episodes["length"])
    assert set(ds.episodes["setting"]) == {"critical", "full"}
    episodes = load_training_episodes(tmp_path / "corpus" / "ethernet")
    assert sum(len(ChunkDataset([e])) for e in episodes) == ds.info["image_frames"]


def test_check_names_pretraining_tasks_without_a_corpus():
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["pretrain_vla"]["use_corpus"] = True
    assert check_params(params) == []
    params["generate_corpus"]["tasks"] = ["ethernet"]
    assert any("pretrain_vla.tasks" in p and "no corpus" in p for p in check_params(params))
    params["pretrain_vla"]["use_corpus"] = False
    assert check_params(params) == []


def test_goal_offsets_are_recorded_and_learned_by_the_goal_head(tmp_path):
    import torch

    from rlt.data.demos import DatasetWriter
    from rlt.vla.dataset import collate_chunks
    from rlt.vla.model import VLA, VLAConfig
    from rlt.vla.train import TrainConfig, pretrain

    env = make_env("ethernet", "critical", render=False, image_size=16)
    r = run_teleop_episode(env, None, 3, 4, record=True, image_stride=7)
    env.close()
    goal = r.frames.goal
    assert goal.shape == (r.steps, 12) and np.isfinite(goal).all()
    assert np.abs(goal[0, 6:9]).max() > 0.005  # at the reset the right hand is centimetres from its goal
    assert np.abs(goal[:, 6:9]).max(1)[-5:].max() < np.abs(goal[0, 6:9]).max()  # and closer at the end
    w = DatasetWriter(tmp_path / "c", "ethernet", "x", fps=50.0, image_size=16)
    w.add(r.frames)
    w.close()
    (ep,) = load_training_episodes(tmp_path / "c")
    np.testing.assert_allclose(ep["goal"], goal[ep["image_frames"]])
    ds = ChunkDataset([ep], chunk_size=8)
    vla = VLA(VLAConfig(image_size=16, chunk_size=8, expert_steps_per_token=4, d_model=32, n_layers=1, n_heads=2,
                        expert_d_model=32, expert_layers=1, expert_heads=2, stem_channels=8))
    batch = collate_chunks([ds[i] for i in range(len(ds))])
    before = vla.goal_loss(batch).item()
    no_goal = {**batch, "goal_mask": torch.zeros_like(batch["goal_mask"])}
    assert vla.goal_loss(no_goal).item() == 0.0  # demos without goals add nothing
    h = pretrain(vla, ds, TrainConfig(steps=40, batch_size=8, lr=3e-3, progress=False, log_every=10, goal_weight=1.0))
    assert vla.goal_loss(batch).item() < 0.8 * before and h["goal_loss"][-1] > 0


def test_a_vla_saved_without_the_goal_head_still_loads(tmp_path):
    import torch

    from rlt.vla.checkpoint import load_vla, save_vla
    from rlt.vla.model import VLA, VLAConfig

    vla = VLA(VLAConfig(image_size=16, d_model=32, n_layers=1, n_heads=2, expert_d_model=32, expert_layers=1,
                        expert_heads=2, stem_channels=8))
    save_vla(vla, tmp_path / "v.pt")
    ckpt = torch.load(tmp_path / "v.pt", weights_only=True)
    from rlt.utils import state_dict_hash

    ckpt["state_dict"] = {k: v for k, v in ckpt["state_dict"].items() if not k.startswith("goal_") and k != "goal_scale"}
    ckpt["hash"] = state_dict_hash(ckpt["state_dict"])
    torch.save(ckpt, tmp_path / "old.pt")
    old = load_vla(tmp_path / "old.pt")  # a checkpoint from before the goal head
    assert torch.equal(old.expert.out.weight, vla.expert.out.weight)
    ckpt["state_dict"] = {k: v for k, v in ckpt["state_dict"].items() if not k.startswith("expert.out")}
    ckpt["hash"] = state_dict_hash(ckpt["state_dict"])
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(RuntimeError, match="expert.out"):
        load_vla(tmp_path / "bad.pt")


def test_intended_labels_change_the_record_not_the_episode():
    env = make_env("ethernet", "critical", render=False, image_size=16)
    executed = run_teleop_episode(env, None, 8, 9, record=True, image_stride=50)
    intended = run_teleop_episode(env, None, 8, 9, record=True, image_stride=50, label="intended")
    env.close()
    np.testing.assert_array_equal(executed.frames.proprio, intended.frames.proprio)  # the same motion
    motion = [i for i in range(14) if i not in (6, 13)]
    diff = executed.frames.action[:, motion] - intended.frames.action[:, motion]
    assert 0.005 < diff.std() < 0.1  # the hand's white noise and drift, which intended leaves out
    np.testing.assert_array_equal(executed.frames.action[:, [6, 13]], intended.frames.action[:, [6, 13]])
    with pytest.raises(ValueError, match="label must be one of"):
        run_teleop_episode(make_env("ethernet", "critical", render=False, image_size=16), None, 8, 9, label="clean")
