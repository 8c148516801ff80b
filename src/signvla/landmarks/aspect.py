"""The image aspect ratio of landmark files that do not record their frame size.

MediaPipe writes x as a fraction of the image width and y of the height, so a hand's shape in
those numbers depends on the camera's aspect ratio: read a 16:9 recording as if it were square
and every hand is 0.56 as wide as it was. Most public landmark sets (tutorial ``.npy`` folders,
WLASL-derived arrays, Kaggle parquet) store no frame size, and the models read them at aspect 1
while their synthetic training data is read at its true 4:3 (docs/training.md, "Landmark files
without an image size").

A hand carries its own ruler: the palm's width between the index and pinky knuckles (MCP 5 to
MCP 17) is a near-constant fraction of its length from the wrist to the middle knuckle (0 to
MCP 9). Where the palm is upright the width lies along x and the length along y, so the ratio
read from the file changes with the aspect, and the aspect that gives each frame the reference
ratio is that frame's estimate; the median over many frames and hands is the recording's.

The reference ratio :data:`PALM_RATIO` was measured on real MediaPipe Holistic recordings
whose frame size *is* known (the ``.pose`` test recordings of pose-format: 1:1, 4:3 and 16:9;
docs/landmarks.md gives the numbers): with the ratio taken from the other seven, six of the
eight recordings are estimated within 10 % of their true aspect and one within 15 %; the one
with 14 hand-frames is 51 % off. A whole data set pools the frames of many clips and signs.
The synthetic signer's hand is wider than real hands (ratio 0.90 at its true aspect), so its
files, which carry their size, are never estimated.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from signvla.landmarks.sequence import LandmarkSequence

#: |MCP5 - MCP17| / |MCP9 - wrist| of a real hand in MediaPipe's 3D landmarks at the true aspect
#: (the median over the 807 hand-frames of pose-format's 8 MediaPipe test recordings: 0.725;
#: interquartile 0.66-0.83)
PALM_RATIO = 0.72
#: the aspects searched (portrait 1:3 to panorama 3:1), log-spaced
_GRID = np.exp(np.linspace(np.log(1 / 3), np.log(3.0), 321))
#: fewest usable hand-frames for an estimate; below it the caller keeps aspect 1
MIN_FRAMES = 60
#: hand-frames used at most (evenly spaced): the median settles long before
_MAX_FRAMES = 20000


@dataclass(frozen=True)
class AspectEstimate:
    """What :func:`estimate_aspect` found."""

    aspect: float  # width / height: the median of the per-frame estimates
    frames: int  # hand-frames whose estimate was inside the searched range
    low: float  # 25th percentile of the per-frame estimates
    high: float  # 75th percentile of the per-frame estimates

    def image_size(self, height: int = 1000) -> tuple[int, int]:
        """A nominal (width, height) with this aspect, for files that must carry a size."""
        return int(round(self.aspect * height)), int(height)

    def describe(self) -> str:
        return (f"aspect {self.aspect:.2f} (interquartile {self.low:.2f}-{self.high:.2f}, "
                f"{self.frames} hand-frames)")


def _palm_ratio(hands: np.ndarray, aspect: np.ndarray) -> np.ndarray:
    """(N, 21, 3) hands, (G,) aspects -> (N, G) palm width / length with x and z times aspect
    (MediaPipe's z is in image widths, like x)."""
    def vec(a: int, b: int) -> np.ndarray:
        return (hands[:, b] - hands[:, a])[:, None, :]  # (N, 1, 3)

    scale = np.stack([aspect, np.ones_like(aspect), aspect], axis=-1)[None]  # (1, G, 3)
    width = np.linalg.norm(vec(5, 17) * scale, axis=-1)
    length = np.linalg.norm(vec(0, 9) * scale, axis=-1)
    return width / np.maximum(length, 1e-12)


def palm_ratios(hands: np.ndarray, aspect: float) -> np.ndarray:
    """Per hand-frame palm width / length read at ``aspect`` ((N, 21, 3) -> (N,))."""
    return _palm_ratio(np.asarray(hands, np.float64), np.array([float(aspect)]))[:, 0]


def hand_frames(sequences: Iterable[LandmarkSequence]) -> np.ndarray:
    """Every present hand of every frame, (N, 21, 3), in the files' own x/y/z."""
    out = [s.landmarks[s.present[:, h], h] for s in sequences for h in range(2)]
    out = [o for o in out if len(o)]
    if not out:
        return np.zeros((0, 21, 3))
    return np.concatenate(out).astype(np.float64)


def estimate_aspect(sequences: Iterable[LandmarkSequence] | np.ndarray,
                    min_frames: int = MIN_FRAMES,
                    palm_ratio: float = PALM_RATIO) -> AspectEstimate | None:
    """The aspect (width / height) at which these hands have real palms; None when fewer than
    ``min_frames`` hand-frames give an estimate (a short clip, hands absent). ``palm_ratio``
    is the reference (a calibration on other recordings, tools/check_aspect.py).

    Pool the clips of one recording setup (a data set, a signer): a single clip's estimate
    moves with the hand shapes it holds."""
    hands = sequences if isinstance(sequences, np.ndarray) else hand_frames(sequences)
    if len(hands) > _MAX_FRAMES:
        hands = hands[np.linspace(0, len(hands) - 1, _MAX_FRAMES).astype(int)]
    if len(hands) < min_frames:
        return None
    ratio = _palm_ratio(hands, _GRID)
    idx = np.argmin(np.abs(np.log(np.maximum(ratio, 1e-12) / palm_ratio)), axis=1)
    inside = (idx > 0) & (idx < len(_GRID) - 1)  # an edge: the frame has no crossing
    if int(inside.sum()) < min_frames:
        return None
    est = _GRID[idx[inside]]
    low, mid, high = np.percentile(est, [25, 50, 75])
    return AspectEstimate(float(mid), int(inside.sum()), float(low), float(high))


__all__ = ["MIN_FRAMES", "PALM_RATIO", "AspectEstimate", "estimate_aspect", "hand_frames",
           "palm_ratios"]
