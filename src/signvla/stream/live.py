"""The sign side of SignVLA as one object: frame -> landmarks -> features -> model -> buffer ->
YES/NO/STOP session, with per-stage timing.

:class:`SignPipeline` is what `signvla stream`, the robot runtime and the web app all drive.
:meth:`SignPipeline.process` is one frame, synchronous, on the caller's thread;
:meth:`SignPipeline.run` drives a whole stream of frames with the landmark stage (and decoding)
on threads of their own, overlapping the rest of the previous frame
(:mod:`signvla.stream.pipelining`), in frame order. Either way the probability stream is
recorded, so any run can be replayed through the buffer offline.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.landmarks.base import FrameLandmarks
from signvla.stream.recognizer import StreamConfig, StreamingRecognizer
from signvla.stream.stabilizer import BufferStabilizer, CommitEvent, StabilizerConfig
from signvla.stream.timing import StageTimer


def event_to_dict(ev: Any) -> dict[str, Any]:
    """A language-session event as JSON-able data (kind + fields)."""
    out: dict[str, Any] = {"event": type(ev).__name__}
    for k, v in vars(ev).items():
        if hasattr(v, "to_dict"):
            v = v.to_dict()
        elif isinstance(v, tuple):
            v = list(v)
        out[k] = v
    tr = getattr(ev, "translation", None)
    if tr is not None:
        out["instruction"] = tr.instruction
    return out


@dataclass
class StepOutput:
    """What one frame produced."""

    index: int  # frame number in the stream
    t: float  # frame time (s)
    hands: FrameLandmarks  # the frame's landmarks
    probs: np.ndarray | None  # class probabilities when the model ran on this frame
    commit: CommitEvent | None  # the gloss the buffer committed on this frame, if any
    events: list = field(default_factory=list)  # language-session events caused by this frame


class SignPipeline:
    """Frame-by-frame sign recognition with stabilisation and YES/NO/STOP control."""

    def __init__(self, extractor, recognizer, stabilizer: StabilizerConfig | BufferStabilizer | None = None,
                 session=None, stream: StreamConfig | None = None, aspect: float = 1.0,
                 pipelined: bool = True) -> None:
        self.extractor = extractor
        self.pipelined = bool(pipelined)  # run() default: landmarks on their own thread
        self.streamer = StreamingRecognizer(recognizer, stream, aspect)
        self.vocab = recognizer.vocab
        self.stabilizer = (stabilizer if isinstance(stabilizer, BufferStabilizer)
                           else BufferStabilizer(self.vocab, stabilizer or StabilizerConfig()))
        self.session = session
        self.timer = StageTimer()
        self.commits: list[CommitEvent] = []
        self.events: list = []
        self.probs: list[np.ndarray] = []  # one per model step, for offline replay
        self.prob_times: list[float] = []
        self.frames = 0
        self._last_probs: np.ndarray | None = None
        self._last_ms = -1  # the extractor's last timestamp (ms): MediaPipe wants rising ones
        # the extractor is used from a landmark thread while reset() may come from another one
        # (the web app's STOP): MediaPipe's graph must not be reset in the middle of a frame
        self._extract_lock = threading.Lock()
        self.last_run = None  # the latest :class:`~signvla.stream.pipelining.SignRun`

    @property
    def last_probs(self) -> np.ndarray | None:
        return self._last_probs

    def top(self, k: int = 3) -> list[tuple[str, float]]:
        """The ``k`` most probable glosses of the latest model step (empty before the first)."""
        p = self._last_probs
        if p is None:
            return []
        return [(self.vocab.glosses[i], float(p[i])) for i in np.argsort(p)[::-1][:k]]

    def set_recognizer(self, recognizer) -> None:
        """Read with ``recognizer`` from the next frame on: another reading of the same
        classes and window (the web app's left-handed switch). The streaming window and the
        buffer's votes start afresh, so no window or vote mixes the two readings; commits and
        the session stay."""
        if list(recognizer.vocab.glosses) != list(self.vocab.glosses) or \
                int(recognizer.window) != self.streamer.window:
            raise InputError("set_recognizer needs the same vocabulary and window as the "
                             "pipeline's recognizer")
        old = self.streamer
        self.streamer = StreamingRecognizer(recognizer, old.config, old._features.aspect)
        self.stabilizer.reset()
        self._last_probs = None

    def reset(self) -> None:
        self.streamer.reset()
        self.stabilizer.reset()
        with self._extract_lock:
            if self.extractor is not None:
                self.extractor.reset()
            self._last_ms = -1
        self.commits, self.events, self.probs, self.prob_times = [], [], [], []
        self.frames = 0
        self._last_probs = None

    def extract(self, rgb: np.ndarray, t: float) -> FrameLandmarks:
        """The landmark stage alone (timed as ``landmarks``): what the landmark thread of
        :meth:`run` does. Timestamps handed to MediaPipe always rise (its VIDEO mode needs it)."""
        with self._extract_lock:
            ms = max(int(round(t * 1000)), self._last_ms + 1)
            self._last_ms = ms
            with self.timer.stage("landmarks"):
                return self.extractor.process(rgb, ms)

    def process(self, rgb: np.ndarray, t: float) -> StepOutput:
        """Run the whole sign side on one RGB frame taken at time ``t`` (s)."""
        return self.process_landmarks(self.extract(rgb, t), t)

    def run(self, frames, config=None, consume=None):
        """The sign side over a whole stream of :class:`~signvla.sources.Frame` (a source, a
        list): a :class:`~signvla.stream.pipelining.SignRun` yielding ``(frame, StepOutput)``
        in frame order, with landmarks extracted on their own thread while the previous frame
        goes through features / model / buffer (``config``: a
        :class:`~signvla.stream.pipelining.PipelineConfig`; default
        ``PipelineConfig.for_source(frames, self.pipelined)``: a live camera drops the oldest
        frame when the sign side falls behind, anything else is lossless). Use it as a context
        manager. ``consume(hands, t)`` replaces :meth:`process_landmarks` for
        wrappers that add their own bookkeeping (the robot runtime, the rate adapter)."""
        from signvla.stream.pipelining import PipelineConfig, SignRun

        config = config or PipelineConfig.for_source(frames, self.pipelined)
        self.last_run = SignRun(frames, self.extract, consume or self.process_landmarks,
                                config, self.timer)
        return self.last_run

    def expected(self) -> np.ndarray | None:
        """Which classes the session would act on now (one bool per class), for the buffer's
        grammar prior (``StabilizerConfig.unexpected_weight``), while a complete command waits
        for YES / NO; ``None`` otherwise, without a session, or with the prior off (the
        session caches the answer until its state changes).

        Only the confirmation step: there the signs that can act are few (YES, NO, STOP, a new
        action), and the prior read held-out real signers' YES 205 -> 258 and NO 230 -> 259
        times (of 265 / 264). Everywhere (spelling included) it lifted letters past the
        threshold and lost a validation command (docs/streaming.md, "A grammar prior")."""
        sess = self.session
        if sess is None or self.stabilizer.config.unexpected_weight >= 1.0 \
                or not hasattr(sess, "acting") or sess.waiting is None:
            return None
        return np.array(sess.acting(self.vocab.glosses), bool)

    def process_sequence(self, seq) -> list[StepOutput]:
        """Every frame of a :class:`~signvla.landmarks.sequence.LandmarkSequence` in order, at
        its own frame rate: how landmark streams are replayed offline (tests, evaluation)."""
        return [self.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i],
                                                      seq.score[i]), i / seq.fps)
                for i in range(len(seq))]

    def process_landmarks(self, hands: FrameLandmarks, t: float) -> StepOutput:
        """The sign side from landmarks on (for landmark streams and tests)."""
        t0 = time.perf_counter()
        index = self.frames
        self.frames += 1
        with self.timer.stage("features"):
            self.streamer.features(hands.landmarks, hands.present)
        probs = None
        if self.streamer.due():
            with self.timer.stage("model"):
                probs = self.streamer.predict()
            self._last_probs = probs
            self.probs.append(probs)
            self.prob_times.append(float(t))
        commit, events = None, []
        with self.timer.stage("buffer"):
            if probs is not None:
                commit = self.stabilizer.push(probs, t, self.expected())
            if commit is not None:
                # The buffer counts model steps; report the commit at the stream's frame number.
                commit = replace(commit, frame=index)
                self.commits.append(commit)
            if self.session is not None:
                events = (self.session.feed(commit.gloss, commit.t) if commit is not None
                          else self.session.tick(t))
                self.events.extend(events)
        self.timer.add("sign_side", (time.perf_counter() - t0) * 1000.0)
        return StepOutput(index, float(t), hands, probs, commit, events)

    def probability_stream(self):
        """The recorded model outputs as a replayable :class:`ProbabilityStream`."""
        from signvla.stream.stabilizer import ProbabilityStream

        probs = (np.stack(self.probs) if self.probs
                 else np.zeros((0, len(self.vocab)), np.float32))
        return ProbabilityStream(probs=probs, glosses=tuple(self.vocab.glosses),
                                 t=np.asarray(self.prob_times, np.float64))

    def summary(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "commits": [c.to_dict() for c in self.commits],
            "glosses": [c.gloss for c in self.commits],
            "events": [event_to_dict(e) for e in self.events],
            "timing": self.timer.summary(),
            **({"pipeline": self.last_run.stats()} if self.last_run is not None else {}),
        }
