"""Camera frames in, landmark frames on the recognizer's fixed time grid out.

A live source that is not a steady 30 Hz camera (a browser page on a busy machine, a network
stream) delivers frames at whatever rate it manages; the recognizer's window and the stability
buffer count frames at 30 Hz. :class:`RateAdapter` resamples the landmarks so a sign signed at
normal speed still looks like one to the model when only 12 frames a second get through. It is
part of the sign side (it wraps a :class:`signvla.stream.live.SignPipeline`), so any live
driver can use it, not only the web app.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RateAdapter:
    """Wraps a :class:`signvla.stream.live.SignPipeline`: camera frames at any rate in, landmark
    frames on the recognizer's fixed ``fps`` grid out.

    The recognizer's window, the buffer's run lengths and cooldown all count frames at 30 Hz.
    A browser on a busy machine delivers fewer (or more) frames, so each real frame's landmarks
    are interpolated onto the grid points since the previous frame (linear per hand when it is
    seen in both, else the nearer frame's). A pause longer than ``max_gap_s`` (a hidden tab)
    restarts the grid instead of inventing motion. Everything else is delegated, so the wrapper
    can stand wherever a SignPipeline does (LiveRuntime included)."""

    def __init__(self, pipeline, fps: float = 30.0, max_gap_s: float = 0.5) -> None:
        self.pipeline = pipeline
        self.dt = 1.0 / float(fps)
        self.max_gap_s = float(max_gap_s)
        self.camera_frames = 0
        self._prev = None  # (t, FrameLandmarks) of the last camera frame
        self._next = None  # next grid time
        self.last_time = 0.0  # latest time handed to the pipeline (grid times may lead a frame)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)

    def reset(self) -> None:
        self.pipeline.reset()
        self._prev = None
        self._next = None
        self.camera_frames = 0
        self.last_time = 0.0

    def process(self, rgb: np.ndarray, t: float):
        return self.process_landmarks(self.pipeline.extract(rgb, t), t)

    def run(self, frames, config=None, consume=None):
        """:meth:`SignPipeline.run <signvla.stream.live.SignPipeline.run>` with this adapter's
        resampling on the consuming side (delegating blindly would bypass it)."""
        return self.pipeline.run(frames, config, consume or self.process_landmarks)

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
            start = t if prev is None else max(t, (self._next or t))
            outs.append(self.pipeline.process_landmarks(hands, start))
            self._next = start + self.dt
        else:
            t0, h0 = prev
            while self._next <= t + 1e-6:
                g = self._next
                u = (g - t0) / (t - t0)
                outs.append(self.pipeline.process_landmarks(self.interpolate(h0, hands, u), g))
                self._next = g + self.dt
        self._prev = (t, hands)
        if outs:
            self.last_time = max(self.last_time, max(o.t for o in outs), t)
        if not outs:  # a camera faster than the grid: this frame falls between grid points
            return StepOutput(max(self.pipeline.frames - 1, 0), t, hands, None, None, [])
        probs = next((o.probs for o in reversed(outs) if o.probs is not None), None)
        commit = next((o.commit for o in outs if o.commit is not None), None)
        events = [e for o in outs for e in o.events]
        return StepOutput(outs[-1].index, t, hands, probs, commit, events)


__all__ = ["RateAdapter"]
