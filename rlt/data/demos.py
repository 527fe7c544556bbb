"""Demonstration datasets on disk, in a LeRobot-like layout.

    data/demos/<task>/
        meta/info.json          fps, image size, cameras, features (dtype, shape), counts, provenance
        meta/episodes.jsonl     one line per episode: length, success, setting, seeds, teleop stats
        data/episode_000000.parquet   one row per control step (frame)

A frame row holds the observation at step t and the action taken from it:
episode, frame, timestamp, task, instruction, setting, proprio (28 float32), action (14 float32),
phase ("pre_critical" / "critical", the latched critical-phase flag of the observation),
episode_success, next.reward, next.done, one PNG-encoded binary column per camera and, optionally,
goal (12 float32: where the operator wants each hand, `Teleoperator.goal_offsets`).
PNG keeps 64x64 renders exact (lossless) and ~5x smaller than raw pixels. A dataset may keep
images on a subset of frames only (the pretraining corpus renders every `image_stride`-th frame:
rendering is most of an episode's cost): the other frames' image cells are empty bytes, frame 0
always has one, and `image_frames(df)` lists the frames that do.

Every file is written to a temporary name and moved into place with `os.replace`, so a reader
never sees a half-written file. Readers validate the schema and raise `DemoFormatError`
naming the offending file.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from rlt.envs.base import ACTION_DIM, CAMERAS, PROPRIO_DIM

CODEBASE_VERSION = "rlt-demos/1.0"
PHASES = ("pre_critical", "critical")
EPISODE_FILE = "data/episode_{episode:06d}.parquet"
# PNG zlib level: 1 is ~3x faster to write than the default 6 and only ~10% larger here.
PNG_COMPRESS_LEVEL = 1

SCHEMA = pa.schema(
    [
        ("episode", pa.int64()),
        ("frame", pa.int64()),
        ("timestamp", pa.float32()),
        ("task", pa.string()),
        ("instruction", pa.string()),
        ("setting", pa.string()),
        ("proprio", pa.list_(pa.float32())),
        ("action", pa.list_(pa.float32())),
        ("phase", pa.string()),
        ("episode_success", pa.bool_()),
        ("next.reward", pa.float32()),
        ("next.done", pa.bool_()),
        *[(cam, pa.binary()) for cam in CAMERAS],
    ]
)
VECTOR_DIMS = {"proprio": PROPRIO_DIM, "action": ACTION_DIM}
GOAL_DIM = 12  # optional "goal" column: per arm, the operator's commanded pose offset (3 + 3)


class DemoFormatError(ValueError):
    """A demo file or dataset does not match the expected layout; the message names the file."""


@dataclass
class EpisodeData:
    """One episode's frames in memory (what the collector produces and the writer stores)."""

    task: str
    instruction: str
    setting: str
    proprio: np.ndarray  # (T, 28) float32
    action: np.ndarray  # (T, 14) float32
    critical: np.ndarray  # (T,) bool: the observation's latched critical-phase flag
    images: dict[str, np.ndarray]  # camera -> (K, H, W, 3) uint8: the frames in `image_frames`
    success: bool
    image_frames: np.ndarray | None = None  # (K,) increasing frame indices with images, from 0; None = all T
    goal: np.ndarray | None = None  # (T, 12) float32: the operator's goal offsets (Teleoperator.goal_offsets)

    def __len__(self) -> int:
        return len(self.action)

    def frames_with_images(self) -> np.ndarray:
        return np.arange(len(self)) if self.image_frames is None else np.asarray(self.image_frames, np.int64)


# --- images ----------------------------------------------------------------------------------


def encode_png(image: np.ndarray) -> bytes:
    """uint8 HxWx3 -> PNG bytes (lossless)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes -> uint8 HxWx3."""
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def image_frames(df: pd.DataFrame) -> np.ndarray:
    """Row positions of an episode DataFrame whose frames carry images (all rows in a demo set)."""
    return np.flatnonzero(df[CAMERAS[0]].map(len).to_numpy() > 0)


def decode_images(df: pd.DataFrame, camera: str) -> np.ndarray:
    """Decode one camera column of an episode DataFrame to a uint8 array (K, H, W, 3): the K rows
    that carry images (every row, except in a dataset recorded with an image stride)."""
    if camera not in df.columns:
        raise KeyError(f"no camera column {camera!r}; columns: {list(df.columns)}")
    return np.stack([decode_png(b) for b in df[camera] if len(b)])


def stack_vectors(df: pd.DataFrame, column: str) -> np.ndarray:
    """A list<float32> column (proprio, action) as a float32 array (T, D)."""
    return np.stack(df[column].to_numpy()).astype(np.float32)


# --- writing ---------------------------------------------------------------------------------


def _atomic_write_bytes(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: Path | str, obj: Any) -> None:
    """Write JSON atomically (temp file + os.replace)."""

    def w(tmp):
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=False)
            f.write("\n")

    _atomic_write_bytes(Path(path), w)


def write_jsonl(path: Path | str, rows: Iterable[dict]) -> None:
    def w(tmp):
        with open(tmp, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")

    _atomic_write_bytes(Path(path), w)


def episode_table(ep: EpisodeData, episode: int, fps: float) -> pa.Table:
    """The Parquet table of one episode (one row per frame)."""
    T = len(ep)
    if ep.proprio.shape != (T, PROPRIO_DIM) or ep.action.shape != (T, ACTION_DIM):
        raise ValueError(f"episode {episode}: proprio {ep.proprio.shape} / action {ep.action.shape} do not match T={T}")
    missing = [c for c in CAMERAS if c not in ep.images]
    if missing:
        raise ValueError(f"episode {episode}: no images for cameras {missing}")
    keep = ep.frames_with_images()
    if T and (len(keep) == 0 or keep[0] != 0 or np.any(np.diff(keep) <= 0) or keep[-1] >= T):
        raise ValueError(f"episode {episode}: image_frames must increase from 0 and stay below T={T}")
    bad = [c for c in CAMERAS if len(ep.images[c]) != len(keep)]
    if bad:
        raise ValueError(f"episode {episode}: cameras {bad} do not have {len(keep)} images (one per image frame)")
    reward = np.zeros(T, np.float32)
    done = np.zeros(T, bool)
    if T:
        done[-1] = True
        reward[-1] = 1.0 if ep.success else 0.0
    cols = {
        "episode": pa.array(np.full(T, episode, np.int64)),
        "frame": pa.array(np.arange(T, dtype=np.int64)),
        "timestamp": pa.array((np.arange(T) / fps).astype(np.float32)),
        "task": pa.array([ep.task] * T, pa.string()),
        "instruction": pa.array([ep.instruction] * T, pa.string()),
        "setting": pa.array([ep.setting] * T, pa.string()),
        "proprio": pa.array(list(ep.proprio.astype(np.float32)), pa.list_(pa.float32())),
        "action": pa.array(list(ep.action.astype(np.float32)), pa.list_(pa.float32())),
        "phase": pa.array([PHASES[int(c)] for c in ep.critical], pa.string()),
        "episode_success": pa.array(np.full(T, bool(ep.success))),
        "next.reward": pa.array(reward),
        "next.done": pa.array(done),
    }
    for cam in CAMERAS:
        cells = [b""] * T
        for t, im in zip(keep, ep.images[cam]):
            cells[t] = encode_png(im)
        cols[cam] = pa.array(cells, pa.binary())
    schema = SCHEMA
    if ep.goal is not None:  # optional column: datasets recorded before it have none
        if np.shape(ep.goal) != (T, GOAL_DIM):
            raise ValueError(f"episode {episode}: goal must be (T={T}, {GOAL_DIM}), got {np.shape(ep.goal)}")
        cols["goal"] = pa.array(list(np.asarray(ep.goal, np.float32)), pa.list_(pa.float32()))
        schema = SCHEMA.append(pa.field("goal", pa.list_(pa.float32())))
    return pa.table(cols, schema=schema)


def write_episode(path: Path | str, ep: EpisodeData, episode: int, fps: float) -> None:
    """Write one episode as Parquet, atomically."""
    table = episode_table(ep, episode, fps)
    _atomic_write_bytes(Path(path), lambda tmp: pq.write_table(table, tmp))


class DatasetWriter:
    """Accumulates episodes into a dataset directory and writes its metadata at `close`.

    The dataset is built in a temporary sibling directory and moved into place at the end,
    so `root` either holds the previous complete dataset or the new complete one.
    """

    def __init__(self, root: Path | str, task: str, instruction: str, fps: float, image_size: int):
        self.root = Path(root)
        self.task, self.instruction, self.fps, self.image_size = task, instruction, fps, image_size
        self.root.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(dir=self.root.parent, prefix=f".{self.root.name}.", suffix=".tmp"))
        self.episodes: list[dict] = []
        self.total_frames = 0
        self.image_frames = 0

    def add(self, ep: EpisodeData, **summary) -> int:
        """Store an episode; `summary` (seeds, teleop stats...) goes into meta/episodes.jsonl."""
        shape = next(iter(ep.images.values())).shape[1:] if ep.images else None
        if shape is not None and shape != (self.image_size, self.image_size, 3):
            raise ValueError(f"images {shape} do not match image_size {self.image_size}")
        index = len(self.episodes)
        write_episode(self.tmp / EPISODE_FILE.format(episode=index), ep, index, self.fps)
        self.episodes.append({"episode": index, "length": len(ep), "success": bool(ep.success),
                              "setting": ep.setting, **summary})
        self.total_frames += len(ep)
        self.image_frames += len(ep.frames_with_images())
        return index

    def close(self, **extra_info) -> Path:
        """Write meta/ and move the dataset into place; returns `root`."""
        import shutil

        counts: dict[str, int] = {}
        for e in self.episodes:
            counts[e["setting"]] = counts.get(e["setting"], 0) + 1
        info = {
            "codebase_version": CODEBASE_VERSION,
            "task": self.task,
            "instruction": self.instruction,
            "fps": self.fps,
            "image_size": self.image_size,
            "cameras": list(CAMERAS),
            "total_episodes": len(self.episodes),
            "total_frames": self.total_frames,
            "image_frames": self.image_frames,
            "episodes_per_setting": counts,
            "data_path": EPISODE_FILE,
            "features": features(self.image_size),
            **extra_info,
        }
        write_jsonl(self.tmp / "meta" / "episodes.jsonl", self.episodes)
        write_json(self.tmp / "meta" / "info.json", info)
        os.chmod(self.tmp, 0o755)  # mkdtemp makes 0700 directories
        if self.root.exists():
            shutil.rmtree(self.root)
        os.replace(self.tmp, self.root)
        return self.root

    def abort(self) -> None:
        import shutil

        shutil.rmtree(self.tmp, ignore_errors=True)


def features(image_size: int) -> dict[str, dict]:
    """Feature name -> dtype and shape, as recorded in meta/info.json."""
    out = {
        "episode": {"dtype": "int64", "shape": []},
        "frame": {"dtype": "int64", "shape": []},
        "timestamp": {"dtype": "float32", "shape": []},
        "task": {"dtype": "string", "shape": []},
        "instruction": {"dtype": "string", "shape": []},
        "setting": {"dtype": "string", "shape": []},
        "proprio": {"dtype": "float32", "shape": [PROPRIO_DIM]},
        "action": {"dtype": "float32", "shape": [ACTION_DIM]},
        "phase": {"dtype": "string", "shape": [], "values": list(PHASES)},
        "episode_success": {"dtype": "bool", "shape": []},
        "next.reward": {"dtype": "float32", "shape": []},
        "next.done": {"dtype": "bool", "shape": []},
    }
    for cam in CAMERAS:
        out[cam] = {"dtype": "image", "encoding": "png", "shape": [image_size, image_size, 3]}
    return out


# --- reading ---------------------------------------------------------------------------------


def load_episode(path: Path | str) -> pd.DataFrame:
    """Read one episode file as a DataFrame (one row per frame), validating its schema.

    Images stay PNG bytes; decode them with `decode_images(df, camera)`.
    """
    path = Path(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise DemoFormatError(f"{path}: file not found") from None
    except (pa.ArrowException, OSError) as e:
        raise DemoFormatError(f"{path}: not a readable Parquet file (corrupted or truncated?): {e}") from None
    missing = [f.name for f in SCHEMA if f.name not in table.column_names]
    if missing:
        raise DemoFormatError(f"{path}: missing columns {missing}")
    for f in SCHEMA:
        actual = table.schema.field(f.name).type
        if actual != f.type:
            raise DemoFormatError(f"{path}: column {f.name!r} has type {actual}, expected {f.type}")
    df = table.to_pandas()
    for col, dim in VECTOR_DIMS.items():
        lengths = df[col].map(lambda v: -1 if v is None else len(v))
        bad = np.flatnonzero(lengths.to_numpy() != dim)
        if len(bad):
            raise DemoFormatError(
                f"{path}: column {col!r} row {bad[0]} has length {lengths.iloc[bad[0]]}, expected {dim}")
    if len(df) and not np.array_equal(df["frame"].to_numpy(), np.arange(len(df))):
        raise DemoFormatError(f"{path}: frames are not 0..{len(df) - 1} in order")
    bad_phase = set(df["phase"]) - set(PHASES)
    if bad_phase:
        raise DemoFormatError(f"{path}: unknown phase values {sorted(bad_phase)}")
    return df


@dataclass
class DemoDataset:
    """A loaded dataset directory: metadata plus lazy access to episodes."""

    root: Path
    info: dict
    episodes: pd.DataFrame  # meta/episodes.jsonl

    def __len__(self) -> int:
        return len(self.episodes)

    def episode_path(self, episode: int) -> Path:
        return self.root / self.info["data_path"].format(episode=episode)

    def load_episode(self, episode: int) -> pd.DataFrame:
        df = load_episode(self.episode_path(episode))
        expected = int(self.episodes.loc[self.episodes["episode"] == episode, "length"].iloc[0])
        if len(df) != expected:
            raise DemoFormatError(
                f"{self.episode_path(episode)}: {len(df)} frames, meta/episodes.jsonl says {expected}")
        shape = tuple(self.info["features"][CAMERAS[0]]["shape"])
        if len(df) and decode_png(df[CAMERAS[0]].iloc[0]).shape != shape:
            raise DemoFormatError(f"{self.episode_path(episode)}: images are not {shape} as meta/info.json says")
        return df

    def frames(self, images: bool = False) -> pd.DataFrame:
        """All episodes' frames concatenated (image columns dropped unless `images`)."""
        dfs = [self.load_episode(int(e)) for e in self.episodes["episode"]]
        df = pd.concat(dfs, ignore_index=True) if dfs else pd.DataFrame(columns=SCHEMA.names)
        return df if images else df.drop(columns=list(CAMERAS))


def load_dataset(root: Path | str, check_files: bool = True) -> DemoDataset:
    """Open a dataset directory, validating meta/ against the episode files on disk."""
    root = Path(root)
    info_path, episodes_path = root / "meta" / "info.json", root / "meta" / "episodes.jsonl"
    try:
        info = json.loads(info_path.read_text())
    except FileNotFoundError:
        raise DemoFormatError(f"{info_path}: file not found (not a demo dataset?)") from None
    except json.JSONDecodeError as e:
        raise DemoFormatError(f"{info_path}: invalid JSON: {e}") from None
    for key in ("codebase_version", "fps", "image_size", "cameras", "total_episodes", "total_frames", "features",
                "data_path"):
        if key not in info:
            raise DemoFormatError(f"{info_path}: missing key {key!r}")
    if info["codebase_version"] != CODEBASE_VERSION:
        raise DemoFormatError(
            f"{info_path}: codebase_version {info['codebase_version']!r}, expected {CODEBASE_VERSION!r}")
    try:
        rows = [json.loads(line) for line in episodes_path.read_text().splitlines() if line.strip()]
    except FileNotFoundError:
        raise DemoFormatError(f"{episodes_path}: file not found") from None
    except json.JSONDecodeError as e:
        raise DemoFormatError(f"{episodes_path}: invalid JSON line: {e}") from None
    episodes = pd.DataFrame(rows, columns=None if rows else ["episode", "length", "success", "setting"])
    if len(episodes) != info["total_episodes"] or int(episodes["length"].sum()) != info["total_frames"]:
        raise DemoFormatError(f"{episodes_path}: {len(episodes)} episodes / {int(episodes['length'].sum())} frames, "
                              f"meta/info.json says {info['total_episodes']} / {info['total_frames']}")
    ds = DemoDataset(root, info, episodes)
    if check_files:
        for e in episodes["episode"]:
            if not ds.episode_path(int(e)).exists():
                raise DemoFormatError(f"{ds.episode_path(int(e))}: file not found (listed in {episodes_path})")
    return ds
