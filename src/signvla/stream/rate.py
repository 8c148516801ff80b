"""Camera frames in, landmark frames on the recognizer's fixed time grid out.

A source that is not a steady 30 Hz camera (a browser page on a busy machine, a laptop webcam
that drops to 15 fps in dim light, a phone video at 60 fps, a webcam whose oldest frames are
dropped when the sign side falls behind) delivers frames at whatever rate it has; the
recognizer's 32-frame window and the stability buffer's run lengths and cooldown count frames
at 30 Hz, the synthetic signer's rate, at which the live model's windows were cut.
:class:`RateAdapter` resamples the landmarks so a sign signed at normal speed still looks like
one to the model. Measured on 42 synthetic commands captured at other rates (docs/streaming.md,
"Any frame rate"): at 12 fps the bare pipeline reads 7 of them and the adapted one 38, at 60
fps 23 and 38; at 30 fps the adapter is the identity, frame for frame. It is part of the sign
side (it wraps a :class:`signvla.stream.live.SignPipeline`), and
:func:`signvla.app.pipeline.build_pipeline` puts it on every live driver (``stream``, ``run``,
``demo``, the web app).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: the frame rate the recognizers and the buffer count in (the synthetic signer's, at which the
#: live model's training windows are cut)
GRID_FPS = 30.0
#: a longer pause between two frames restarts the grid instead of inventing motion across it
MAX_GAP_S = 0.5
#: a frame this close to a grid point (s) *is* that grid point: no interpolation, so a source
#: already at the grid's rate goes through unchanged
SNAP_S = 1e-6


class RateAdapter:
    """Wraps a :class:`signvla.stream.live.SignPipeline`: camera frames at any rate in, landmark
    frames on the recognizer's fixed ``fps`` grid out.

    The recognizer's window, the buffer's run lengths and cooldown all count frames at 30 Hz.
    A browser on a busy machine delivers fewer (or more) frames, so each real frame's landmarks
    are interpolated onto the grid points since the previous frame (linear per hand when it is
    seen in both, else the nearer frame's). A pause longer than ``max_gap_s`` (a hidden tab)
    restarts the grid instead of inventing motion. Everything else is delegated, so the wrapper
    can stand wherever a SignPipeline does (LiveRuntime included)."""

    def __init__(self, pipeline, fps: float = GRID_FPS, max_gap_s: float = MAX_GAP_S) -> None:
        from signvla.errors import InputError

        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 1 <= fps <= 240:
            raise InputError(f"the grid's frame rate must be a number in 1..240, got {fps!r}")
        if isinstance(max_gap_s, bool) or not isinstance(max_gap_s, (int, float)) or not max_gap_s > 0:
            raise InputError(f"max_gap_s must be a number > 0, got {max_gap_s!r}")
        self.pipeline = pipeline
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self.max_gap_s = float(max_gap_s)
        self.camera_frames = 0
        self._prev = None  # (t, FrameLandmarks) of the last camera frame
        self._origin = 0.0  # time of grid point 0 (the grid restarts after a long pause)
        self._k = 0  # index of the next grid point: origin + k * dt, no summed rounding drift
        self.last_time = 0.0  # latest time handed to the pipeline (grid times may lead a frame)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)

    @property
    def _next(self) -> float:
        return self._origin + self._k * self.dt

    def reset(self) -> None:
        self.pipeline.reset()
        self._prev = None
        self._origin, self._k = 0.0, 0
        self.camera_frames = 0
        self.last_time = 0.0

    def summary(self) -> dict[str, Any]:
        """The pipeline's summary (its ``frames`` are grid frames) with the camera's count."""
        return {**self.pipeline.summary(), "camera_frames": self.camera_frames,
                "grid_fps": self.fps}

    def process(self, rgb: np.ndarray, t: float):
        return self.process_landmarks(self.pipeline.extract(rgb, t), t)

    def run(self, frames, config=None, consume=None):
        """:meth:`SignPipeline.run <signvla.stream.live.SignPipeline.run>` with this adapter's
        resampling on the consuming side (delegating blindly would bypass it)."""
        return self.pipeline.run(frames, config, consume or self.process_landmarks)

    def process_sequence(self, seq) -> list:
        """Every frame of a :class:`~signvla.landmarks.sequence.LandmarkSequence` at its own
        frame rate, through the grid (delegating would bypass it)."""
        from signvla.landmarks.base import FrameLandmarks

        return [self.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i],
                                                      seq.score[i]), i / seq.fps)
                for i in range(len(seq))]

    @staticmethod
    def interpolate(a, b, u: float):
        """Landmarks a fraction ``u`` of the way from frame ``a`` to frame ``b``."""
        from signvla.landmarks.base import FrameLandmarks

        both = a.present & b.present
        near = b if u >= 0.5 else a
        lm = near.landmarks.copy()
        present = near.present.copy()
        score = near.score.copy()
        world = None if near.world is None else near.world.copy()
        for s in np.flatnonzero(both):
            lm[s] = (1 - u) * a.landmarks[s] + u * b.landmarks[s]
            score[s] = (1 - u) * a.score[s] + u * b.score[s]
            if world is not None and a.world is not None and b.world is not None:
                world[s] = (1 - u) * a.world[s] + u * b.world[s]
            present[s] = True
        return FrameLandmarks(lm.astype(np.float32), present, score.astype(np.float32), world,
                              near.pose)

    def process_landmarks(self, hands, t: float):
        from signvla.stream.live import StepOutput

        t = float(t)
        self.camera_frames += 1
        prev = self._prev
        outs = []
        if prev is None or t - prev[0] > self.max_gap_s or t <= prev[0]:
            # the first frame, or after a pause / a clock going back: the grid restarts here
            start = t if prev is None else max(t, self._next)
            outs.append(self.pipeline.process_landmarks(hands, start))
            self._origin, self._k = start, 1
        else:
            t0, h0 = prev
            while self._next <= t + SNAP_S:
                g = self._next
                if abs(g - t) <= SNAP_S:  # this frame is the grid point: as it is, at its time
                    outs.append(self.pipeline.process_landmarks(hands, t))
                else:
                    u = (g - t0) / (t - t0)
                    outs.append(self.pipeline.process_landmarks(self.interpolate(h0, hands, u), g))
                self._k += 1
        self._prev = (t, hands)
        if outs:
            self.last_time = max(self.last_time, max(o.t for o in outs), t)
        if not outs:  # a camera faster than the grid: this frame falls between grid points
            return StepOutput(max(self.pipeline.frames - 1, 0), t, hands, None, None, [])
        if len(outs) == 1:
            return outs[0]
        probs = next((o.probs for o in reversed(outs) if o.probs is not None), None)
        commit = next((o.commit for o in outs if o.commit is not None), None)
        events = [e for o in outs for e in o.events]
        return StepOutput(outs[-1].index, t, hands, probs, commit, events)


__all__ = ["GRID_FPS", "MAX_GAP_S", "RateAdapter"]
