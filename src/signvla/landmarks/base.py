"""The landmark-extractor seam: one RGB frame in, both hands' landmarks out.

Every extractor (MediaPipe Hands, Holistic, the Tasks API HandLandmarker, or a future one)
implements :class:`LandmarkExtractor` and returns a :class:`FrameLandmarks` whose hand slots are
already resolved to the signer's anatomy: slot 0 = LEFT hand, slot 1 = RIGHT hand, and whose
coordinates are always those of an *un-mirrored* camera view (see docs/landmarks.md). The rest
of the pipeline never needs to know which extractor ran or whether the camera mirrored.

:func:`extract_clip` runs an extractor over a :class:`~signvla.sources.FrameSource` and returns
the clip as a :class:`~signvla.landmarks.sequence.LandmarkSequence`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from signvla.errors import InputError
from signvla.landmarks.sequence import (
    LEFT,
    NUM_HAND_LANDMARKS,
    NUM_POSE_LANDMARKS,
    POSE_MIRROR,
    RIGHT,
    LandmarkSequence,
)
from signvla.sources import FrameSource


@dataclass
class FrameLandmarks:
    """Both hands in one frame, slots resolved (0 = signer's left, 1 = right)."""

    landmarks: np.ndarray  # (2, 21, 3) float32 image coordinates (x, y in [0, 1]; z relative)
    present: np.ndarray  # (2,) bool
    score: np.ndarray  # (2,) float32 confidence per hand, 0 when absent
    world: np.ndarray | None = None  # (2, 21, 3) float32 metres, None if the extractor has none
    pose: np.ndarray | None = None  # (33, 4) float32 body pose x, y, z, visibility, or None

    @classmethod
    def empty(cls, world: bool = False, pose: bool = False) -> FrameLandmarks:
        z = np.zeros((2, NUM_HAND_LANDMARKS, 3), np.float32)
        return cls(z, np.zeros(2, bool), np.zeros(2, np.float32), z.copy() if world else None,
                   np.zeros((NUM_POSE_LANDMARKS, 4), np.float32) if pose else None)


@runtime_checkable
class LandmarkExtractor(Protocol):
    """Frame -> :class:`FrameLandmarks`. Stateful (tracking): call :meth:`reset` between clips."""

    name: str  # name and version recorded in every landmark file, e.g. "mediapipe-hands-0.10.21"
    has_world: bool  # whether FrameLandmarks.world is filled
    has_pose: bool  # whether FrameLandmarks.pose is filled

    def process(self, rgb: np.ndarray, timestamp_ms: int | None = None) -> FrameLandmarks: ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


def anatomical_slot(label: str, mirrored: bool, label_convention: str = "selfie") -> int:
    """Slot (0 = left, 1 = right) of a hand an extractor called ``label`` ("Left"/"Right").

    ``label_convention`` says what the extractor's label means:

    - ``"selfie"`` (MediaPipe Hands, Tasks HandLandmarker): the label assumes a mirrored image,
      so on an ordinary, un-mirrored camera image a hand labelled "Left" is the signer's RIGHT.
    - ``"anatomical"`` (MediaPipe Holistic, whose hands come from the body pose): the label is
      the signer's hand for an un-mirrored image, and swapped for a mirrored one.
    """
    lab = label.strip().lower()
    if lab not in ("left", "right"):
        raise InputError(f"unknown handedness label {label!r}; expected Left or Right")
    if label_convention not in ("selfie", "anatomical"):
        raise ValueError(f"unknown label convention {label_convention!r}; "
                         f"choose one of: selfie, anatomical")
    is_left = lab == "left"
    # selfie labels are right on mirrored images; anatomical labels are right on plain images
    if (label_convention == "selfie") != mirrored:
        is_left = not is_left
    return LEFT if is_left else RIGHT


def assign_hands(labels: list[str], scores: list[float], hands: list[np.ndarray],
                 worlds: list[np.ndarray] | None, mirrored: bool,
                 label_convention: str = "selfie") -> FrameLandmarks:
    """Put up to two detected hands into anatomical slots, in un-mirrored camera coordinates.

    ``hands`` are (21, 3) image coordinates as the extractor saw the image. When two hands get
    the same slot (a handedness mistake), position decides: seen from an un-mirrored camera, a
    signer facing it has the right hand on the image's left, so the smaller wrist x is RIGHT.
    """
    out = FrameLandmarks.empty(world=worlds is not None)
    if not hands:
        return out
    pts = [np.asarray(h, np.float32).copy() for h in hands]
    wts = None if worlds is None else [np.asarray(w, np.float32).copy() for w in worlds]
    if mirrored:  # store what an un-mirrored camera would have seen
        for p in pts:
            p[:, 0] = 1.0 - p[:, 0]
        for w in wts or []:
            w[:, 0] = -w[:, 0]
    slots = [anatomical_slot(lab, mirrored, label_convention) for lab in labels]
    order = sorted(range(len(pts)), key=lambda i: -scores[i])[:2]
    if len(order) == 2 and slots[order[0]] == slots[order[1]]:
        a, b = order
        right_first = pts[a][0, 0] <= pts[b][0, 0]
        slots[a], slots[b] = (RIGHT, LEFT) if right_first else (LEFT, RIGHT)
    for i in order:
        s = slots[i]
        out.landmarks[s] = pts[i]
        out.present[s] = True
        out.score[s] = float(scores[i])
        if wts is not None and out.world is not None:
            out.world[s] = wts[i]
    return out


def unmirror_pose(pose: np.ndarray) -> np.ndarray:
    """Body pose of a mirrored image as an un-mirrored camera would see it."""
    p = np.asarray(pose, np.float32)[list(POSE_MIRROR)].copy()
    p[:, 0] = np.where(p[:, 3] > 0, 1.0 - p[:, 0], 0.0)
    return p


def extract_clip(source: FrameSource, extractor: LandmarkExtractor,
                 on_frame: Callable[[int], None] | None = None,
                 meta: dict | None = None, prefetch_frames: int = 0,
                 stop_on_interrupt: bool = False) -> LandmarkSequence:
    """Run ``extractor`` over every frame of ``source``; the clip as a LandmarkSequence.

    The extractor is reset first so tracking state from a previous clip never leaks in.
    ``prefetch_frames`` > 0 decodes that many frames ahead on a thread (see
    :func:`signvla.sources.prefetch`). With ``stop_on_interrupt`` (live recordings), Ctrl-C ends
    the clip and keeps what was recorded (``meta["interrupted"]``) instead of losing it.

    Frames whose times are not on one even grid (a phone's variable frame rate, a webcam
    recording that dropped frames) are put on one at the rate most of the clip was taken at
    (:meth:`LandmarkSequence.retimed`; ``meta["retimed"]`` says so), because a clip stores one
    ``fps`` and the recognizer reads frames as evenly spaced."""
    from signvla.sources import prefetch

    extractor.reset()
    meta = dict(meta or {})
    lms, pres, scores, worlds, poses, times = [], [], [], [], [], []
    ts0: int | None = None
    frames = prefetch(source, prefetch_frames) if prefetch_frames > 0 else iter(source)
    try:
        for frame in frames:
            times.append(float(frame.t))
            ts = int(round(frame.t * 1000.0))
            if ts0 is not None and ts <= ts0:  # the Tasks API needs strictly increasing stamps
                ts = ts0 + 1
            ts0 = ts
            r = extractor.process(frame.image, ts)
            lms.append(r.landmarks)
            pres.append(r.present)
            scores.append(r.score)
            if extractor.has_world:
                worlds.append(r.world if r.world is not None else np.zeros_like(r.landmarks))
            if extractor.has_pose:
                poses.append(r.pose if r.pose is not None
                             else np.zeros((NUM_POSE_LANDMARKS, 4), np.float32))
            if on_frame is not None:
                on_frame(frame.index)
    except KeyboardInterrupt:
        if not (stop_on_interrupt and lms):
            raise
        meta["interrupted"] = True
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()
    if not lms:
        raise InputError(f"{source.name}: no frames")
    seq = LandmarkSequence(
        landmarks=np.stack(lms), present=np.stack(pres), score=np.stack(scores),
        world=np.stack(worlds) if worlds else None, fps=source.fps, source=source.name,
        extractor=extractor.name, image_size=source.size, meta=meta,
        pose=np.stack(poses) if poses else None)
    if evenly_spaced(times, source.fps):
        return seq
    try:
        return seq.retimed(times)
    except InputError:  # times no grid can come from (a median interval under 1 ms): as read
        return seq


def evenly_spaced(times, fps: float, tolerance: float = 0.25) -> bool:
    """Are frames taken at ``times`` (s) on one grid of ``fps``, to ``tolerance`` of a frame?
    (Strictly increasing times are needed to retime; others are left as they are.)"""
    t = np.asarray(times, np.float64)
    if len(t) < 2 or not np.isfinite(t).all() or (np.diff(t) <= 0).any():
        return True
    return bool(np.abs(t - t[0] - np.arange(len(t)) / float(fps)).max() <= tolerance / float(fps))


def source_label(path: str | os.PathLike) -> str:
    """A short, stable clip name for an input (file stem, folder name, ``webcam_0``)."""
    s = str(path)
    if s.startswith("webcam:"):
        return s.replace(":", "_")
    p = Path(s)
    return p.stem if p.suffix else p.name


__all__ = ["FrameLandmarks", "LandmarkExtractor", "anatomical_slot", "assign_hands",
           "evenly_spaced", "extract_clip", "source_label", "unmirror_pose"]
