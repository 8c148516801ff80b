"""Turning observations and instructions into the network's inputs (text tokens, images).

Shared by training (demo frames) and the policy (live observations), so both see the same
pixels and tokens.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from signvla._optional import require
from signvla.policy.base import Observation, PolicyError
from signvla.policy.local_vla.configuration import PAD, UNK
from signvla.policy.orientation import to_policy


def tokenize(text: str) -> list[str]:
    """Lower-case word tokens; punctuation is dropped (signed instructions have none)."""
    return re.findall(r"[a-z0-9]+", text.lower())


def build_vocab(instructions: Sequence[str]) -> list[str]:
    words = sorted({w for s in instructions for w in tokenize(s)})
    return [PAD, UNK, *words]


def encode_text(text: str, vocab: Sequence[str], max_tokens: int) -> np.ndarray:
    index = {w: i for i, w in enumerate(vocab)}
    ids = [index.get(w, 1) for w in tokenize(text)][:max_tokens]
    out = np.zeros(max_tokens, dtype=np.int64)
    out[: len(ids)] = ids
    return out


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size, size, 3) uint8 (area interpolation when shrinking)."""
    frames = np.asarray(frames)
    if frames.shape[1] == size and frames.shape[2] == size:
        return np.ascontiguousarray(frames, dtype=np.uint8)
    cv2 = require("cv2", purpose="resizing camera frames")
    interp = cv2.INTER_AREA if frames.shape[1] > size else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size, size), interpolation=interp) for f in frames]).astype(np.uint8)


def obs_image(obs: Observation, key: str, size: int) -> np.ndarray:
    """A simulator image (LIBERO orientation) as the model sees it: rotated 180 degrees like
    LIBERO clients and our LeRobot demos, resized to ``size``."""
    try:
        img = np.asarray(obs[key])
    except KeyError:
        raise PolicyError(f"local VLA needs observation key {key!r} (render that camera)") from None
    if img.ndim != 3 or img.shape[2] != 3:
        raise PolicyError(f"observation {key!r} has shape {img.shape}, expected (H, W, 3)")
    return resize_frames(to_policy(img)[None], size)[0]
