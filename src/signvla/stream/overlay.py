"""Drawing the sign side on a frame: landmarks, top-k probabilities, commits, the instruction.

High contrast and large type on purpose: the signer reads this from a signing distance.
"""

from __future__ import annotations

import numpy as np

from signvla._optional import require
from signvla.landmarks.sequence import HAND_BONES

HAND_COLOURS = ((255, 140, 0), (0, 200, 255))  # left hand orange, right hand cyan (RGB)


def draw_hands(img: np.ndarray, landmarks: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Skeletons of the present hands on an RGB image (in place; returns it)."""
    cv2 = require("cv2", purpose="drawing overlays")
    h, w = img.shape[:2]
    for slot in range(2):
        if not present[slot]:
            continue
        pts = np.stack([landmarks[slot, :, 0] * w, landmarks[slot, :, 1] * h], axis=1)
        pts = np.rint(pts).astype(int)
        col = HAND_COLOURS[slot]
        for a, b in HAND_BONES:
            cv2.line(img, tuple(pts[a]), tuple(pts[b]), col, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, tuple(p), 3, (255, 255, 255), -1, cv2.LINE_AA)
    return img


def put_text(img, s, org, scale=0.6, col=(255, 255, 255), thick=1):
    """Text with a black outline, readable on any background (the demo and the live run's
    robot panels use it too)."""
    cv2 = require("cv2")
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 3, cv2.LINE_AA)
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, col, thick, cv2.LINE_AA)


def draw_panel(img: np.ndarray, top: list[tuple[str, float]], glosses: list[str],
               status: str = "", instruction: str = "") -> np.ndarray:
    """Top-k bars (top left), committed glosses and the current instruction (bottom)."""
    cv2 = require("cv2")
    h, w = img.shape[:2]
    scale = max(0.45, w / 1100)
    for i, (g, p) in enumerate(top):
        y = int(24 * scale / 0.6) * (i + 1)
        bar = int(min(1.0, max(0.0, p)) * w * 0.25)
        cv2.rectangle(img, (8, y - int(14 * scale / 0.6)), (8 + bar, y + 4), (40, 160, 40), -1)
        put_text(img, f"{g} {p:.2f}", (12, y), scale)
    line = " ".join(glosses[-8:])
    if line:
        put_text(img, line, (10, h - int(40 * scale / 0.6)), scale * 1.2, (255, 255, 0), 2)
    if instruction or status:
        put_text(img, instruction or status, (10, h - 10), scale, (120, 255, 120), 1)
    return img
