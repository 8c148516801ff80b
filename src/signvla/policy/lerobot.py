"""Expert demonstrations in the LeRobot dataset format (v2.1 layout), and a reader for it.

Layout (what LeRobot's LIBERO datasets use, e.g. the ones GR00T, openpi and SmolVLA fine-tune on)::

    meta/info.json            schema, fps, path templates, totals
    meta/tasks.jsonl          {"task_index": i, "task": "<instruction>"}
    meta/episodes.jsonl       {"episode_index": e, "tasks": ["<instruction>"], "length": n, ...}
    meta/episodes_stats.jsonl {"episode_index": e, "stats": {feature: {min,max,mean,std,count}}}
    meta/stats.json           the same statistics over the whole dataset
    data/chunk-000/episode_000000.parquet
    videos/chunk-000/observation.images.image/episode_000000.mp4
    videos/chunk-000/observation.images.wrist_image/episode_000000.mp4

Features follow the LeRobot LIBERO convention: ``observation.images.image`` (agent view) and
``observation.images.wrist_image`` (eye in hand), both rotated 180 degrees from the simulator
array (``img[::-1, ::-1]``, what LIBERO clients send a policy, so training matches
deployment); ``observation.state`` (8,) = eef position (3) + axis-angle of the eef quaternion
(3) + gripper qpos (2); ``action`` (7,). Only successful episodes are kept unless asked.

Each episode's parquet and videos are written to temp names and renamed, and the meta files
are rewritten atomically after every episode, so an interrupted collection resumes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError, SignVLAError
from signvla.files import atomic_path, atomic_write_text
from signvla.policy.mapping import libero_state8

CODEBASE_VERSION = "v2.1"
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
IMAGE_FEATURES = {"observation.images.image": "agentview_image",
                  "observation.images.wrist_image": "robot0_eye_in_hand_image"}
STATE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper", "gripper"]
ACTION_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
# LeRobot's key for privileged simulator state (as in its PushT keypoint datasets). Ours: world
# positions of the task's object and of where it must go, for auxiliary losses at training
# time only - a policy never receives it at run time.
ENV_STATE_KEY = "observation.environment_state"
ENV_STATE_NAMES = ["object_x", "object_y", "object_z", "goal_x", "goal_y", "goal_z"]


def libero_state(obs: dict[str, Any]) -> np.ndarray:
    """The 8-dim LIBERO state vector (as openpi's and GR00T's LIBERO clients build it), float32
    as LeRobot stores it; a missing key is an ``InputError`` naming it."""
    return libero_state8(obs).astype(np.float32)


def _features(size: int, fps: int, env_state: bool = False) -> dict[str, Any]:
    feats: dict[str, Any] = {}
    for key in IMAGE_FEATURES:
        feats[key] = {"dtype": "video", "shape": [size, size, 3], "names": ["height", "width", "channel"],
                      "info": {"video.height": size, "video.width": size, "video.codec": "h264",
                               "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
                               "video.fps": float(fps), "video.channels": 3, "has_audio": False}}
    feats["observation.state"] = {"dtype": "float32", "shape": [8], "names": {"motors": STATE_NAMES}}
    feats["action"] = {"dtype": "float32", "shape": [7], "names": {"motors": ACTION_NAMES}}
    if env_state:
        feats[ENV_STATE_KEY] = {"dtype": "float32", "shape": [len(ENV_STATE_NAMES)],
                                "names": {"values": ENV_STATE_NAMES}}
    for k, dt in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                  ("index", "int64"), ("task_index", "int64")):
        feats[k] = {"dtype": dt, "shape": [1], "names": None}
    return feats


def _stats(x: np.ndarray) -> dict[str, Any]:
    x = np.asarray(x, dtype=np.float64)
    return {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
            "std": x.std(0).tolist(), "count": [int(len(x))]}


def _image_stats(frames: np.ndarray) -> dict[str, Any]:
    """Per-channel statistics in [0, 1], shaped (3, 1, 1) as LeRobot stores them."""
    sub = frames[:: max(1, len(frames) // 50)].astype(np.float64) / 255.0  # sample <= ~50 frames
    flat = sub.reshape(-1, 3)
    per = {"min": flat.min(0), "max": flat.max(0), "mean": flat.mean(0), "std": flat.std(0)}
    out = {k: v.reshape(3, 1, 1).tolist() for k, v in per.items()}
    out["count"] = [int(len(sub))]
    return out


def _read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for i, line in enumerate(path.read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise InputError(f"{path} line {i + 1} is not JSON: {exc}") from None
    return rows


class LeRobotWriter:
    """Appends episodes to a LeRobot v2.1 dataset folder (creating or resuming it)."""

    def __init__(self, root: str | os.PathLike, fps: int = 20, image_size: int = 128,
                 robot_type: str = "panda") -> None:
        self.root = Path(root)
        self.fps = int(fps)
        self.image_size = int(image_size)
        self.robot_type = robot_type
        info_path = self.root / "meta" / "info.json"
        self.tasks: dict[str, int] = {}
        self.episodes: list[dict] = []
        self.episode_stats: list[dict] = []
        self.env_state: bool | None = None  # fixed by the first episode (or the folder's schema)
        if info_path.exists():
            info = json.loads(info_path.read_text())
            if info.get("codebase_version") != CODEBASE_VERSION:
                raise InputError(f"{info_path}: codebase_version {info.get('codebase_version')!r}, "
                                 f"this writer appends only to {CODEBASE_VERSION}")
            shape = info["features"]["observation.images.image"]["shape"]
            if shape[0] != self.image_size or int(info["fps"]) != self.fps:
                raise InputError(f"{self.root} holds {shape[0]} px / {info['fps']} fps episodes; "
                                 f"asked for {self.image_size} px / {self.fps} fps")
            self.tasks = {r["task"]: int(r["task_index"]) for r in _read_jsonl(self.root / "meta" / "tasks.jsonl")}
            self.episodes = _read_jsonl(self.root / "meta" / "episodes.jsonl")
            self.episode_stats = _read_jsonl(self.root / "meta" / "episodes_stats.jsonl")
            self.episode_stats = self.episode_stats[: len(self.episodes)]
            if self.episodes:
                self.env_state = ENV_STATE_KEY in info["features"]

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    @property
    def total_frames(self) -> int:
        return sum(int(e["length"]) for e in self.episodes)

    def recorded(self) -> set[tuple[str, int, int]]:
        """(suite, task_id, init_state) of the episodes already in the folder."""
        out = set()
        for e in self.episodes:
            src = e.get("signvla") or {}
            if "suite" in src:
                out.add((src["suite"], int(src["task_id"]), int(src["init_state"])))
        return out

    def add_episode(self, instruction: str, frames: dict[str, np.ndarray], states: np.ndarray,
                    actions: np.ndarray, extra: dict[str, Any] | None = None,
                    env_state: np.ndarray | None = None) -> int:
        """Write one episode; ``frames`` maps feature key -> (T, H, W, 3) uint8 (already in the
        dataset's orientation); ``env_state`` (T, 6) is the optional privileged
        ``observation.environment_state`` (every episode of a folder has it, or none: a folder
        started without it ignores it, one started with it refuses an episode without it).
        Returns its episode index."""
        pa = require("pyarrow", extra="sim", purpose="LeRobot parquet files")
        pq = require("pyarrow.parquet", extra="sim")
        iio = require("imageio.v3", extra="sim", purpose="LeRobot videos")
        require("av", extra="sim", purpose="LeRobot videos (imageio's pyav plugin)")
        n = len(actions)
        states = np.asarray(states, dtype=np.float32)
        actions = np.asarray(actions, dtype=np.float32)
        if n < 1 or states.shape != (n, 8) or actions.shape != (n, 7):
            raise InputError(f"episode needs (T, 8) states and (T, 7) actions, got {states.shape}, {actions.shape}")
        if self.env_state is False:
            env_state = None  # the folder was started without it: its schema wins
        has_env = env_state is not None
        if self.env_state and not has_env:
            raise InputError(f"{self.root}: its episodes have {ENV_STATE_KEY!r}; this one has none")
        if has_env:
            env_state = np.asarray(env_state, dtype=np.float32)
            if env_state.shape != (n, len(ENV_STATE_NAMES)) or not np.isfinite(env_state).all():
                raise InputError(f"{ENV_STATE_KEY} must be ({n}, {len(ENV_STATE_NAMES)}) finite "
                                 f"floats, got {env_state.shape}")
        for key in IMAGE_FEATURES:
            f = frames.get(key)
            if f is None or f.shape != (n, self.image_size, self.image_size, 3) or f.dtype != np.uint8:
                raise InputError(f"episode frames {key!r} must be ({n}, {self.image_size}, "
                                 f"{self.image_size}, 3) uint8, got {None if f is None else (f.shape, f.dtype)}")
        ep = self.num_episodes
        chunk = ep // CHUNKS_SIZE
        if instruction not in self.tasks:
            self.tasks[instruction] = len(self.tasks)
        task_index = self.tasks[instruction]
        start = self.total_frames
        ts = (np.arange(n, dtype=np.float32) / self.fps).astype(np.float32)
        columns = {
            "observation.state": pa.array(list(states), type=pa.list_(pa.float32(), 8)),
            "action": pa.array(list(actions), type=pa.list_(pa.float32(), 7)),
        }
        if has_env:
            columns[ENV_STATE_KEY] = pa.array(list(env_state), type=pa.list_(pa.float32(), len(ENV_STATE_NAMES)))
        table = pa.table(columns | {
            "timestamp": pa.array(ts, type=pa.float32()),
            "frame_index": pa.array(np.arange(n), type=pa.int64()),
            "episode_index": pa.array(np.full(n, ep), type=pa.int64()),
            "index": pa.array(np.arange(start, start + n), type=pa.int64()),
            "task_index": pa.array(np.full(n, task_index), type=pa.int64()),
        })
        data_path = self.root / DATA_PATH.format(episode_chunk=chunk, episode_index=ep)
        stats: dict[str, Any] = {"observation.state": _stats(states), "action": _stats(actions),
                                 "timestamp": _stats(ts[:, None]),
                                 "frame_index": _stats(np.arange(n)[:, None]),
                                 "episode_index": _stats(np.full((n, 1), ep)),
                                 "index": _stats(np.arange(start, start + n)[:, None]),
                                 "task_index": _stats(np.full((n, 1), task_index))}
        if has_env:
            stats[ENV_STATE_KEY] = _stats(env_state)
        # the parquet lands last: its presence means the episode's videos are complete
        with atomic_path(data_path) as tmp:
            pq.write_table(table, tmp)
            for key in IMAGE_FEATURES:
                vpath = self.root / VIDEO_PATH.format(episode_chunk=chunk, video_key=key, episode_index=ep)
                with atomic_path(vpath) as vtmp:
                    iio.imwrite(vtmp, frames[key], plugin="pyav", fps=self.fps, codec="libx264")
                stats[key] = _image_stats(frames[key])
        entry = {"episode_index": ep, "tasks": [instruction], "length": n}
        if extra:
            entry["signvla"] = extra
        self.episodes.append(entry)
        self.episode_stats.append({"episode_index": ep, "stats": stats})
        self.env_state = has_env
        self._write_meta()
        return ep

    def _write_meta(self) -> None:
        meta = self.root / "meta"
        n_ep = self.num_episodes
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": self.robot_type,
            "total_episodes": n_ep, "total_frames": self.total_frames, "total_tasks": len(self.tasks),
            "total_videos": n_ep * len(IMAGE_FEATURES), "total_chunks": max(1, -(-n_ep // CHUNKS_SIZE)),
            "chunks_size": CHUNKS_SIZE, "fps": self.fps, "splits": {"train": f"0:{n_ep}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": _features(self.image_size, self.fps, bool(self.env_state)),
            "signvla": {"note": "synthetic demonstrations: scripted expert in SignVLA's LIBERO-style "
                                "tabletop simulation (not real LIBERO)"},
        }
        atomic_write_text(meta / "tasks.jsonl", "".join(
            json.dumps({"task_index": i, "task": t}) + "\n" for t, i in sorted(self.tasks.items(), key=lambda x: x[1])))
        atomic_write_text(meta / "episodes.jsonl", "".join(json.dumps(e) + "\n" for e in self.episodes))
        atomic_write_text(meta / "episodes_stats.jsonl", "".join(json.dumps(e) + "\n" for e in self.episode_stats))
        atomic_write_text(meta / "stats.json", json.dumps(_aggregate(self.episode_stats), indent=2))
        atomic_write_text(meta / "info.json", json.dumps(info, indent=2))


def _aggregate(per_episode: list[dict]) -> dict[str, Any]:
    """Dataset statistics from per-episode ones (count-weighted mean and pooled variance)."""
    out: dict[str, Any] = {}
    if not per_episode:
        return out
    for key in per_episode[0]["stats"]:
        ss = [e["stats"][key] for e in per_episode if key in e["stats"]]
        cnt = np.array([s["count"][0] for s in ss], dtype=np.float64)
        means = np.array([s["mean"] for s in ss], dtype=np.float64)
        stds = np.array([s["std"] for s in ss], dtype=np.float64)
        w = (cnt / cnt.sum()).reshape((-1,) + (1,) * (means.ndim - 1))
        mean = (w * means).sum(0)
        var = (w * (stds ** 2 + (means - mean) ** 2)).sum(0)
        out[key] = {"min": np.min([s["min"] for s in ss], axis=0).tolist(),
                    "max": np.max([s["max"] for s in ss], axis=0).tolist(),
                    "mean": mean.tolist(), "std": np.sqrt(var).tolist(), "count": [int(cnt.sum())]}
    return out


@dataclass
class DemoEpisode:
    """One episode read back: arrays aligned frame by frame."""

    index: int
    instruction: str
    states: np.ndarray  # (T, 8) float32
    actions: np.ndarray  # (T, 7) float32
    frames: dict[str, np.ndarray]  # feature key -> (T, H, W, 3) uint8 (decoded from MP4)
    extra: dict[str, Any]  # the "signvla" record (suite, task, init state), if any
    env_state: np.ndarray | None = None  # (T, 6) observation.environment_state, if recorded


class LeRobotReader:
    """Reads a LeRobot v2.x dataset folder (ours, or LeRobot's own LIBERO v2.x downloads)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise InputError(f"{self.root} is not a LeRobot dataset: {info_path} is missing")
        self.info = json.loads(info_path.read_text())
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v2"):
            raise InputError(f"{info_path}: codebase_version {version!r}; this reader handles v2.x "
                             "(convert v3 datasets with LeRobot's own tools)")
        self.tasks = {int(r["task_index"]): r["task"] for r in _read_jsonl(self.root / "meta" / "tasks.jsonl")}
        self.episodes = _read_jsonl(self.root / "meta" / "episodes.jsonl")
        self.video_keys = [k for k, f in self.info["features"].items() if f.get("dtype") == "video"]

    def __len__(self) -> int:
        return len(self.episodes)

    def read(self, index: int, videos: bool = True) -> DemoEpisode:
        pq = require("pyarrow.parquet", extra="sim", purpose="LeRobot parquet files")
        if not 0 <= index < len(self.episodes):
            raise InputError(f"episode {index} not in {self.root} (0..{len(self.episodes) - 1})")
        entry = self.episodes[index]
        ep = int(entry["episode_index"])
        chunk = ep // int(self.info.get("chunks_size", CHUNKS_SIZE))
        path = self.root / self.info["data_path"].format(episode_chunk=chunk, episode_index=ep)
        if not path.exists():
            raise InputError(f"episode {ep}: data file {path} is missing")
        t = pq.read_table(path)
        states = np.asarray(t.column("observation.state").to_pylist(), dtype=np.float32)
        actions = np.asarray(t.column("action").to_pylist(), dtype=np.float32)
        tids = t.column("task_index").to_numpy()
        env_state = (np.asarray(t.column(ENV_STATE_KEY).to_pylist(), dtype=np.float32)
                     if ENV_STATE_KEY in t.column_names else None)
        frames = {}
        if videos:
            iio = require("imageio.v3", extra="sim", purpose="LeRobot videos")
            for key in self.video_keys:
                vp = self.root / self.info["video_path"].format(episode_chunk=chunk, video_key=key,
                                                                episode_index=ep)
                if not vp.exists():
                    raise InputError(f"episode {ep}: video {vp} is missing")
                frames[key] = np.asarray(iio.imread(vp, plugin="pyav"))
                if len(frames[key]) != len(actions):
                    raise SignVLAError(f"{vp} has {len(frames[key])} frames, parquet has {len(actions)}")
        return DemoEpisode(ep, self.tasks.get(int(tids[0]), entry["tasks"][0]), states, actions, frames,
                           entry.get("signvla", {}), env_state)

    def __iter__(self) -> Iterator[DemoEpisode]:
        for i in range(len(self.episodes)):
            yield self.read(i)
