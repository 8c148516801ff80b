"""The landmark sequence: one clip's hand landmarks, the data contract between stages.

Stored as one ``.npz`` per clip (no pickle). Features are always *derived* from this file, so a
new feature spec never needs re-extraction. Hand slot 0 is the signer's anatomical LEFT hand and
slot 1 the RIGHT hand, whatever the camera mirroring was (extractors resolve that; see
docs/landmarks.md).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.files import atomic_path

LEFT, RIGHT = 0, 1
NUM_HAND_LANDMARKS = 21

# MediaPipe Hands topology (index = landmark id).
HAND_LANDMARK_NAMES: tuple[str, ...] = (
    "WRIST",
    "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP",
    "INDEX_FINGER_MCP", "INDEX_FINGER_PIP", "INDEX_FINGER_DIP", "INDEX_FINGER_TIP",
    "MIDDLE_FINGER_MCP", "MIDDLE_FINGER_PIP", "MIDDLE_FINGER_DIP", "MIDDLE_FINGER_TIP",
    "RING_FINGER_MCP", "RING_FINGER_PIP", "RING_FINGER_DIP", "RING_FINGER_TIP",
    "PINKY_MCP", "PINKY_PIP", "PINKY_DIP", "PINKY_TIP",
)  # fmt: skip

# (parent, child) for the 20 bones, ordered by child id 1..20.
HAND_BONES: tuple[tuple[int, int], ...] = tuple(
    (0 if c % 4 == 1 else c - 1, c) for c in range(1, NUM_HAND_LANDMARKS)
)

FORMAT_VERSION = 1

# MediaPipe Pose / Holistic body topology, used by the optional ``pose`` array.
POSE_LANDMARK_NAMES: tuple[str, ...] = (
    "NOSE", "LEFT_EYE_INNER", "LEFT_EYE", "LEFT_EYE_OUTER", "RIGHT_EYE_INNER", "RIGHT_EYE",
    "RIGHT_EYE_OUTER", "LEFT_EAR", "RIGHT_EAR", "MOUTH_LEFT", "MOUTH_RIGHT", "LEFT_SHOULDER",
    "RIGHT_SHOULDER", "LEFT_ELBOW", "RIGHT_ELBOW", "LEFT_WRIST", "RIGHT_WRIST", "LEFT_PINKY",
    "RIGHT_PINKY", "LEFT_INDEX", "RIGHT_INDEX", "LEFT_THUMB", "RIGHT_THUMB", "LEFT_HIP",
    "RIGHT_HIP", "LEFT_KNEE", "RIGHT_KNEE", "LEFT_ANKLE", "RIGHT_ANKLE", "LEFT_HEEL",
    "RIGHT_HEEL", "LEFT_FOOT_INDEX", "RIGHT_FOOT_INDEX",
)  # fmt: skip
NUM_POSE_LANDMARKS = len(POSE_LANDMARK_NAMES)


def _swap_lr(name: str) -> str:
    return name.replace("LEFT", "\0").replace("RIGHT", "LEFT").replace("\0", "RIGHT")


# index of the mirror-image landmark (LEFT_EYE <-> RIGHT_EYE, ...)
POSE_MIRROR: tuple[int, ...] = tuple(POSE_LANDMARK_NAMES.index(_swap_lr(n)) for n in POSE_LANDMARK_NAMES)


def _check_rate(fps: Any) -> None:
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 1000:
        raise InputError(f"fps must be a number in (0, 1000], got {fps!r}")


@dataclass
class LandmarkSequence:
    """Hand landmarks of one clip.

    ``landmarks`` are image coordinates as MediaPipe gives them: x in [0, 1] across the width,
    y in [0, 1] down the height, z relative depth (wrist-origin, roughly the scale of x).
    ``world`` are metric coordinates (metres, hand-centred) where the extractor provides them,
    else zeros. Entries of an absent hand are zeros.
    """

    landmarks: np.ndarray  # (T, 2, 21, 3) float32 image coordinates; slot 0 = left, 1 = right
    present: np.ndarray  # (T, 2) bool: hand detected in that frame
    score: np.ndarray | None = None  # (T, 2) float32 detection/handedness confidence; 0 if absent
    world: np.ndarray | None = None  # (T, 2, 21, 3) float32 world coordinates in metres, or None
    fps: float = 30.0  # frames per second of the source
    source: str = ""  # where the clip came from (path, "webcam:0", "synthetic:...")
    extractor: str = ""  # name and version of what produced the landmarks
    image_size: tuple[int, int] = (0, 0)  # (width, height) in pixels; (0, 0) if unknown
    meta: dict[str, Any] = field(default_factory=dict)  # free-form JSON-able extras (gloss, signer)
    pose: np.ndarray | None = None  # (T, 33, 4) float32 body pose x, y, z, visibility (Holistic), or None

    def __post_init__(self) -> None:
        lm = np.asarray(self.landmarks, dtype=np.float32)
        if lm.ndim != 4 or lm.shape[1:] != (2, NUM_HAND_LANDMARKS, 3):
            raise InputError(f"landmarks must have shape (T, 2, 21, 3), got {lm.shape}")
        t = lm.shape[0]
        present = np.asarray(self.present).astype(bool)
        if present.shape != (t, 2):
            raise InputError(f"present must have shape ({t}, 2), got {present.shape}")
        score = (present.astype(np.float32) if self.score is None
                 else np.asarray(self.score, dtype=np.float32))
        if score.shape != (t, 2):
            raise InputError(f"score must have shape ({t}, 2), got {score.shape}")
        world = None
        if self.world is not None:
            world = np.asarray(self.world, dtype=np.float32)
            if world.shape != lm.shape:
                raise InputError(f"world must have shape {lm.shape}, got {world.shape}")
        for name, arr in (("landmarks", lm), ("world", world), ("score", score)):
            if arr is not None and not np.isfinite(arr[present] if arr.ndim > 2 else arr).all():
                bad = np.argwhere(~np.isfinite(arr.reshape(t, -1)).all(axis=1)).ravel()
                raise InputError(f"{name} contains NaN/inf in frames {bad[:10].tolist()}"
                                 f"{' ...' if len(bad) > 10 else ''} ({self.source or 'unnamed clip'})")
        # An absent hand is zeros, always: downstream code may rely on it.
        lm = np.where(present[:, :, None, None], lm, 0.0).astype(np.float32)
        if world is not None:
            world = np.where(present[:, :, None, None], world, 0.0).astype(np.float32)
        score = np.where(present, score, 0.0).astype(np.float32)
        self.landmarks, self.present, self.score, self.world = lm, present, score, world
        if self.pose is not None:
            pose = np.asarray(self.pose, dtype=np.float32)
            if pose.shape != (t, NUM_POSE_LANDMARKS, 4):
                raise InputError(f"pose must have shape ({t}, {NUM_POSE_LANDMARKS}, 4), got {pose.shape}")
            if not np.isfinite(pose).all():
                raise InputError(f"pose contains NaN/inf ({self.source or 'unnamed clip'})")
            self.pose = pose
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise InputError(f"fps must be positive, got {self.fps}")
        self.fps = float(self.fps)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    def __len__(self) -> int:
        return int(self.landmarks.shape[0])

    @property
    def aspect(self) -> float:
        """Width / height of the source image (1.0 when unknown); features use it to undo the
        anisotropic normalisation of MediaPipe's x and y."""
        w, h = self.image_size
        return float(w) / float(h) if w > 0 and h > 0 else 1.0

    @classmethod
    def empty(cls, num_frames: int, **kw: Any) -> LandmarkSequence:
        return cls(np.zeros((num_frames, 2, NUM_HAND_LANDMARKS, 3), np.float32),
                   np.zeros((num_frames, 2), bool), **kw)

    def slice(self, start: int, stop: int) -> LandmarkSequence:
        return LandmarkSequence(
            self.landmarks[start:stop], self.present[start:stop], self.score[start:stop],
            None if self.world is None else self.world[start:stop], self.fps, self.source,
            self.extractor, self.image_size, dict(self.meta),
            None if self.pose is None else self.pose[start:stop])

    def mirrored(self) -> LandmarkSequence:
        """The same clip seen in a mirror: x -> 1 - x, and the hands swap slots.

        A left-handed signer mirrored looks like a right-handed one, which is how training
        augments handedness."""
        lm = self.landmarks[:, ::-1].copy()
        lm[..., 0] = np.where(self.present[:, ::-1, None], 1.0 - lm[..., 0], 0.0)
        lm[..., 2] = lm[..., 2]
        world = None
        if self.world is not None:
            world = self.world[:, ::-1].copy()
            world[..., 0] = -world[..., 0]
        pose = None
        if self.pose is not None:
            pose = self.pose[:, list(POSE_MIRROR)].copy()
            pose[..., 0] = np.where(pose[..., 3] > 0, 1.0 - pose[..., 0], 0.0)
        return LandmarkSequence(lm, self.present[:, ::-1].copy(), self.score[:, ::-1].copy(),
                                world, self.fps, self.source, self.extractor, self.image_size,
                                dict(self.meta), pose)

    def at_fps(self, fps: float) -> LandmarkSequence:
        """The same recording as a camera at ``fps`` would have sampled it: frames at times
        k / fps over the clip's span, each hand linear between its two neighbouring frames
        where it is seen in both, else taken from the nearer one (as
        :class:`signvla.stream.rate.RateAdapter` does live).

        Why: the live path must read a 15 fps webcam or a 60 fps phone video the way it reads
        the 30 fps it was trained at; this gives the same signing at any rate to measure that
        (``tools/score_frame_rates.py``) and to train on recordings of another rate."""
        _check_rate(fps)
        n = len(self)
        if n == 0 or float(fps) == self.fps:
            return self.slice(0, n)
        out = self._sampled(np.arange(n) / self.fps, float(fps))
        out.meta["resampled_from_fps"] = self.fps
        return out

    def retimed(self, times: Any, fps: float | None = None) -> LandmarkSequence:
        """This clip's frames were taken at ``times`` (seconds, one per frame, increasing): the
        same signing on an even ``fps`` grid (default: the rate of the median interval, the
        one most of the clip was taken at), by the rule of :meth:`at_fps`.

        Why: a phone records at a variable rate (30 fps in daylight, 15 in a dim room) and a
        webcam's recording skips the frames it dropped; a clip stored with one ``fps`` would
        play those parts too fast or too slow to the model (``signvla extract`` retimes such
        videos, docs/landmarks.md)."""
        t = np.asarray(times, np.float64).reshape(-1)
        if len(t) != len(self):
            raise InputError(f"times: {len(t)} for a clip of {len(self)} frames")
        if len(t) and (not np.isfinite(t).all() or (np.diff(t) <= 0).any()):
            bad = np.flatnonzero(~np.isfinite(t) | np.r_[False, np.diff(t) <= 0])
            raise InputError(f"times must be finite and increasing; not at frames "
                             f"{bad[:10].tolist()}")
        if len(t) < 2:
            return self.slice(0, len(self))
        # the median interval's rate, to a thousandth (1/30 s of intervals gives 30, not 30.000000000000007)
        rate = round(1.0 / float(np.median(np.diff(t))), 3) if fps is None else fps
        _check_rate(rate)
        out = self._sampled(t - t[0], float(rate))
        out.meta["retimed"] = {"frames": len(t), "span_s": float(t[-1] - t[0])}
        return out

    def _sampled(self, src_t: np.ndarray, fps: float) -> LandmarkSequence:
        """Frames k / fps over ``src_t``'s span from frames taken at ``src_t`` (from 0)."""
        n = len(src_t)
        dst = np.arange(int(np.floor(src_t[-1] * fps + 1e-9)) + 1) / fps
        i0 = np.clip(np.searchsorted(src_t, dst + 1e-9, side="right") - 1, 0, n - 1)
        i1 = np.clip(i0 + 1, 0, n - 1)
        gap = src_t[i1] - src_t[i0]
        u = np.where(gap > 0, (dst - src_t[i0]) / np.where(gap > 0, gap, 1.0), 0.0)
        u = np.where(np.abs(dst - src_t[i0]) <= 1e-9, 0.0, np.clip(u, 0.0, 1.0))  # on a frame
        near = np.where(u >= 0.5 - 1e-9, i1, i0)  # a tie (halfway) goes to the later frame
        both = self.present[i0] & self.present[i1]  # (K, 2)

        def blend(arr: np.ndarray) -> np.ndarray:
            w = u.reshape((-1,) + (1,) * (arr.ndim - 1))
            mixed = (1 - w) * arr[i0] + w * arr[i1]
            mask = both.reshape(both.shape + (1,) * (arr.ndim - 2))
            return np.where(mask, mixed, arr[near]).astype(np.float32)

        present = np.where(both, True, self.present[near])
        pose = None
        if self.pose is not None:
            w = u[:, None, None]
            pose = ((1 - w) * self.pose[i0] + w * self.pose[i1]).astype(np.float32)
        return LandmarkSequence(blend(self.landmarks), present, blend(self.score),
                                None if self.world is None else blend(self.world), fps,
                                self.source, self.extractor, self.image_size, dict(self.meta),
                                pose)

    def hand_counts(self) -> dict[str, int]:
        """Frames with 0, 1 and 2 hands (the extraction summary's numbers)."""
        n = self.present.sum(axis=1)
        return {"frames": len(self), "hands0": int((n == 0).sum()), "hands1": int((n == 1).sum()),
                "hands2": int((n == 2).sum())}

    # ---- storage ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temp file + rename): a crash never leaves a half-written clip."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "landmarks": self.landmarks, "present": self.present, "score": self.score,
            "fps": np.float64(self.fps), "source": np.str_(self.source),
            "extractor": np.str_(self.extractor),
            "image_size": np.asarray(self.image_size, np.int64),
            "meta": np.str_(json.dumps(self.meta)), "format_version": np.int64(FORMAT_VERSION),
        }
        if self.world is not None:
            arrays["world"] = self.world
        if self.pose is not None:
            arrays["pose"] = self.pose
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)  # a file object: no ".npz" appended to the name
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> LandmarkSequence:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise InputError(f"landmark file not found: {path}") from None
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
            raise InputError(f"cannot read landmark file {path}: {exc}") from None
        missing = {"landmarks", "present"} - d.keys()
        if missing:
            raise InputError(f"{path} is not a SignVLA landmark file (missing {sorted(missing)})")
        try:
            return cls(
                landmarks=d["landmarks"], present=d["present"], score=d.get("score"),
                world=d.get("world"), fps=float(d.get("fps", 30.0)),
                source=str(d.get("source", path.name)), extractor=str(d.get("extractor", "")),
                image_size=tuple(int(v) for v in d.get("image_size", (0, 0))),
                meta=json.loads(str(d["meta"])) if "meta" in d else {},
                pose=d.get("pose"),
            )
        except InputError as exc:  # the file's arrays are wrong: say which file
            raise InputError(f"landmark file {path}: {exc}") from None
        except (TypeError, ValueError) as exc:  # a field of the wrong type (meta, image_size)
            raise InputError(f"landmark file {path} has a malformed field: {exc}") from None
