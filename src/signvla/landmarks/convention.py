"""One coordinate convention for every landmark source, enforced where landmarks come in.

The convention (what our MediaPipe extractors write, what every model was trained on):

* **x, y image-normalised**: x in [0, 1] across the width, y in [0, 1] down the height of the
  frame the hand was found in; ``image_size`` records (width, height) where it is known, and
  the features undo the aspect ratio with it (docs/features.md);
* **z relative to the wrist at MediaPipe's scale**: the wrist's z is 0 and z is in units of
  roughly the image width (MediaPipe Hands / Holistic / Tasks hand landmarks);
* slot 0 the signer's LEFT hand, an un-mirrored view (docs/landmarks.md).

Sources that differ, and what :func:`canonicalize` does with them (each step is recorded in
``meta["convention"]``, so a converted file says what was done to it):

* pixel coordinates (``.pose`` files, some tools' ``.npy``): divided by the frame size; z by
  the width (MediaPipe's z scale is the width's);
* z with an offset (a ``.pose`` file written by a tool that stores z in a body or camera
  frame, a hand whose wrist z is not 0): re-centred at the wrist, per hand and frame;
* z in pixels while x/y are not (an extent of z hundreds of times that of x/y): rescaled;
* coordinates in no image frame at all (``pose_format.Pose.normalize()``: shoulder-centred, in
  shoulder widths; wrist-centred "position-invariant" exports): the hands are *placed* in a
  canonical frame (:data:`CANONICAL_CENTER`, :data:`CANONICAL_HAND_SIZE`). Where the hands
  were in the picture is lost in such files; the placement keeps hand shape, relative hand
  positions and movement, and puts the signer where an extracted clip typically has them.

MediaPipe's own output and the synthetic signer's are left bit for bit as they are (their wrist
z is below :data:`Z_TOLERANCE`), so files from our extractors and the checkpoints trained on
them are unaffected.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from signvla.landmarks.sequence import LandmarkSequence

#: the convention's name, stored in meta["convention"]["frame"]
CONVENTION = "image-normalised-xy/wrist-relative-z"
#: a wrist z further from 0 than this (in image widths) is an offset to remove. MediaPipe's
#: wrist z is ~1e-7; the synthetic signer's tracking-noise model moves it up to 0.03 (heavy
#: noise), which the shipped models were trained with and which must stay as it is
Z_TOLERANCE = 0.1
#: where placed hands go: mean wrist position (x, y) in image-normalised units; and the median
#: hand size |middle MCP - wrist| in image heights (a webcam-distance signer; close to the
#: synthetic signer's and the real WLASL clips' median)
CANONICAL_CENTER = (0.5, 0.6)
CANONICAL_HAND_SIZE = 0.09
#: xy extents (image units) a real hand has: beyond these bounds the file is not image-normalised
_MIN_IMAGE_HAND, _MAX_IMAGE_COORD = 0.004, 1.6
#: z extent / xy extent of a hand above which z is taken to be in pixels
_Z_PIXEL_RATIO = 20.0


def _hand_size(lm: np.ndarray, present: np.ndarray, aspect: float = 1.0) -> float:
    """Median |middle MCP - wrist| over present hands, in image heights (NaN when none)."""
    if not present.any():
        return float("nan")
    d = lm[:, :, 9, :2] - lm[:, :, 0, :2]
    d = d * np.array([aspect, 1.0])
    s = np.linalg.norm(d, axis=-1)[present]
    return float(np.median(s))


def classify(seq: LandmarkSequence) -> dict[str, str]:
    """Which space the hands of ``seq`` are in: {"xy": normalised|pixels|unplaced, "z": ...}."""
    pres = seq.present
    if not pres.any():
        return {"xy": "normalised", "z": "wrist-relative"}
    pts = seq.landmarks[pres].astype(np.float64)  # (N, 21, 3)
    xy = pts[..., :2]
    w, h = seq.image_size
    big = float(np.abs(xy).max())
    if big > _MAX_IMAGE_COORD and w > 0 and h > 0:
        space = "pixels"
        norm = pts / np.array([w, h, w])
    else:
        norm = pts
        size = _hand_size(seq.landmarks.astype(np.float64), pres, seq.aspect)
        inside = big <= _MAX_IMAGE_COORD and float(xy.min()) >= -_MAX_IMAGE_COORD + 1.0
        space = "normalised" if inside and size >= _MIN_IMAGE_HAND else "unplaced"
    wz = norm[:, 0, 2]
    xy_ext = np.ptp(norm[..., :2], axis=1).max(axis=1)
    z_ext = np.ptp(norm[..., 2], axis=1)
    ratio = float(np.median(z_ext / np.maximum(xy_ext, 1e-9)))
    if ratio > _Z_PIXEL_RATIO and space != "pixels":
        zc = "pixels"
    elif float(np.max(np.abs(wz))) > Z_TOLERANCE:
        zc = "offset"
    else:
        zc = "wrist-relative"
    return {"xy": space, "z": zc}


def canonicalize(seq: LandmarkSequence, *, xy: str = "auto") -> LandmarkSequence:
    """``seq`` in the convention (a new sequence; ``seq`` itself when nothing changes).

    ``xy`` forces the x/y space ("normalised", "pixels", "unplaced") where a caller knows it;
    "auto" decides from the values (:func:`classify`)."""
    kind = classify(seq)
    if xy != "auto":
        if xy not in ("normalised", "pixels", "unplaced"):
            raise ValueError(f"unknown xy space {xy!r}; choose one of: auto, normalised, "
                             f"pixels, unplaced")
        kind["xy"] = xy
    if kind == {"xy": "normalised", "z": "wrist-relative"}:
        if "convention" not in seq.meta:
            seq.meta["convention"] = {"frame": CONVENTION, "steps": []}
        return seq
    lm = seq.landmarks.astype(np.float64).copy()
    pres = seq.present
    pose = None if seq.pose is None else seq.pose.astype(np.float64).copy()
    steps: list[str] = []
    w, h = seq.image_size
    if kind["xy"] == "pixels":
        if not (w > 0 and h > 0):
            raise ValueError("pixel coordinates need the image size")
        scale = np.array([w, h, w], np.float64)
        lm /= scale
        if pose is not None:
            pose[..., :3] /= scale
        steps.append(f"pixels/{w}x{h}")
    if kind["z"] == "pixels":
        xy_ext = np.ptp(lm[pres][..., :2], axis=1).max(axis=1)
        z_ext = np.ptp(lm[pres][..., 2], axis=1)
        f = float(np.median(xy_ext / np.maximum(z_ext, 1e-12)))
        lm[..., 2] *= f
        steps.append(f"z*{f:.3g}")
    # z relative to the wrist (a no-op on MediaPipe's own output, below the tolerance)
    wz = lm[:, :, 0:1, 2]
    if float(np.max(np.abs(wz[pres]))) > Z_TOLERANCE if pres.any() else False:
        lm[..., 2] -= wz
        steps.append("z-wrist")
    if kind["xy"] == "unplaced":
        s = _hand_size(lm, pres)
        k = CANONICAL_HAND_SIZE / s if s > 1e-12 else 1.0
        c = lm[:, :, 0, :2][pres].mean(axis=0)
        lm[..., :2] = (lm[..., :2] - c) * k + np.array(CANONICAL_CENTER)
        lm[..., 2] *= k
        if pose is not None:
            vis = pose[..., 3:4] > 0
            pose[..., :2] = np.where(vis, (pose[..., :2] - c) * k + np.array(CANONICAL_CENTER),
                                     0.0)
            pose[..., 2] = np.where(vis[..., 0], pose[..., 2] * k, 0.0)
        steps.append(f"placed(hand size {CANONICAL_HAND_SIZE}, centre {CANONICAL_CENTER})")
        # a placed clip has no image: its coordinates are isotropic, aspect 1
        seq = replace(seq, image_size=(0, 0))
    lm = np.where(pres[:, :, None, None], lm, 0.0)
    meta: dict[str, Any] = dict(seq.meta)
    meta["convention"] = {"frame": CONVENTION, "steps": steps, "detected": kind}
    return replace(seq, landmarks=lm.astype(np.float32),
                   pose=None if pose is None else pose.astype(np.float32), meta=meta)


__all__ = ["CANONICAL_CENTER", "CANONICAL_HAND_SIZE", "CONVENTION", "Z_TOLERANCE", "canonicalize",
           "classify"]
