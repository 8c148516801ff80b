"""Streaming recognition: a sliding T-frame window over incoming frames.

Every frame's landmarks become features with :class:`signvla.features.FeatureStream` (equal to
the batch features of training), the last T feature frames are windowed with the *same*
:func:`signvla.recognition.sequence.to_window` training uses (the identity on a full buffer; a
part-filled buffer at the start is a short, padded clip, exactly like a short training clip), and
the recognizer gives class probabilities every ``stride`` frames.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from signvla.errors import InputError
from signvla.features import FeatureStream
from signvla.recognition.sequence import to_window


@dataclass(frozen=True)
class StreamConfig:
    """How the sliding window runs."""

    stride: int = 1  # run the model every `stride` frames (1 = every frame)
    min_frames: int = 8  # frames in the buffer before the first prediction
    no_hands_is_idle: bool = True  # no hand in the last `idle_after` frames -> IDLE, no model call
    idle_after: int = 4  # frames without any hand after which the window counts as idle

    def __post_init__(self) -> None:
        for name in ("stride", "min_frames", "idle_after"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"StreamConfig.{name} must be an integer >= 1, got {v!r}")


class StreamingRecognizer:
    """Frames in, per-step class probabilities out (None on steps the model does not run)."""

    def __init__(self, recognizer, config: StreamConfig | None = None, aspect: float = 1.0) -> None:
        self.recognizer = recognizer
        self.config = config or StreamConfig()
        self.window = int(recognizer.window)
        if self.config.min_frames > self.window:
            raise ValueError(f"StreamConfig.min_frames ({self.config.min_frames}) exceeds the "
                             f"model window ({self.window})")
        self.vocab = recognizer.vocab
        self.idle_index = self.vocab.idle_index
        self._features = FeatureStream(recognizer.spec, aspect)
        from signvla.recognition.ood import OODMonitor

        self.ood = OODMonitor(recognizer)  # warns once when live input is far off (issue 18)
        self.reset()

    def reset(self) -> None:
        self._features.reset()
        self._buf: deque[np.ndarray] = deque(maxlen=self.window)
        self._hands: deque[bool] = deque(maxlen=self.window)
        self.frames = 0

    def set_aspect(self, aspect: float) -> None:
        self._features.aspect = float(aspect)

    def features(self, landmarks: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Push one frame into the feature stream and the window; returns its (D,) features."""
        lm = np.asarray(landmarks, np.float32)
        if lm.shape != (2, 21, 3):
            raise InputError(f"frame landmarks must have shape (2, 21, 3), got {lm.shape}")
        f = self._features.push(lm, present)
        self.ood.observe(f)
        self._buf.append(f)
        self._hands.append(bool(np.any(present)))
        self.frames += 1
        return f

    def due(self) -> bool:
        """Whether the model runs on the frame just pushed."""
        c = self.config
        return len(self._buf) >= c.min_frames and (self.frames - c.min_frames) % c.stride == 0

    def idle_now(self) -> bool:
        c = self.config
        if not (c.no_hands_is_idle and self.idle_index is not None):
            return False
        recent = list(self._hands)[-c.idle_after:]
        return len(recent) >= c.idle_after and not any(recent)

    def predict(self) -> np.ndarray:
        """Probabilities (C,) for the current window."""
        if self.idle_now():
            p = np.zeros(len(self.vocab), np.float32)
            p[self.idle_index] = 1.0
            return p
        window, mask = to_window(np.stack(self._buf), self.window)
        return np.asarray(self.recognizer.predict_proba(window, mask), np.float32)

    def push(self, landmarks: np.ndarray, present: np.ndarray) -> np.ndarray | None:
        """One frame -> probabilities when the model is due, else None."""
        self.features(landmarks, present)
        return self.predict() if self.due() else None
