"""The sign side pipelined over threads: decode -> landmarks -> (features, model, buffer).

MediaPipe is ~90 % of the sign side's time per frame (landmarks ~19 ms, then features 0.4 ms,
model 1.6 ms, buffer 0.1 ms on this project's 2-core machine). MediaPipe's graph, OpenCV's
decoder and PyTorch all release the GIL in their native code, so the stages can run on
different cores at once: while frame t goes through features / model / buffer on the caller's
thread, frame t+1 is already in MediaPipe on the landmark thread, and frame t+2 is being
decoded on the decode thread (file sources). The throughput becomes MediaPipe's own.

::

    source --[decode thread]--> queue --[landmark thread]--> queue --[caller]--> StepOutput
              read + decode      (n)      extractor.process    (n)    features, model,
                                                                      buffer, session

Guarantees (tested in ``tests/test_pipelining.py`` with the real MediaPipe):

* **Order and timestamps** are the source's; each frame's landmarks are computed by the same
  extractor in the same order as on one thread, so a lossless run gives exactly the sequential
  run's landmarks, probabilities, commits and events.
* **Backpressure**: lossless by default (a full queue makes the producer wait: files, offline
  runs, the demo); with ``drop_oldest`` (live cameras) the oldest waiting frame is dropped
  instead, counted per queue and reported in :meth:`SignRun.stats` (and the pipeline summary).
  The newest frame is never dropped.
* **Failures**: an exception on the decode or landmark thread is raised in the caller, in its
  place in the order (after every frame before it), with a note naming the thread; no hang.
* **Shutdown**: leaving the ``with`` block, breaking out, the stream ending or an error stops
  and joins every thread; the source can be closed right after.

``PipelineConfig(pipelined=False)`` runs every stage on the caller's thread, one frame after
another (the reference the tests compare against, and a switch for debugging).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from signvla.sources import ArraySource, BackgroundIterator, Frame


@dataclass(frozen=True)
class PipelineConfig:
    """How the sign side's stages share threads."""

    # True: landmarks on their own thread, overlapping the previous frame's features / model /
    # buffer; False: every stage on the caller's thread, one frame after another.
    pipelined: bool = True
    # Frames that may wait between two threads (each queue). Small: a waiting frame is latency.
    queue_size: int = 2
    # When the caller falls behind: True drops the oldest waiting frame (live cameras: a stale
    # frame is worthless), False makes the producer wait (lossless: files, offline runs).
    drop_oldest: bool = False
    # Read and decode the source on a thread of its own as well. None: yes, unless the frames
    # are already decoded in memory (a list or tuple of frames, an ArraySource).
    decode_thread: bool | None = None
    # While a pipelined run is iterated, the interpreter's thread switch interval (ms; Python's
    # default is 5). The landmark thread needs the GIL for a moment between two MediaPipe calls;
    # with 5 ms it can wait that long behind the caller's Python work while MediaPipe idles.
    # None (default): leave the interpreter's setting alone; 0.5 measured no clear gain on the
    # 2-core machine (benchmarks/bench_stream.py, rounds within +-15 % of each other).
    gil_switch_ms: float | None = None

    def __post_init__(self) -> None:
        q = self.queue_size
        if not isinstance(q, int) or isinstance(q, bool) or q < 1:
            raise ValueError(f"PipelineConfig.queue_size must be an integer >= 1, got {q!r}")
        for name in ("pipelined", "drop_oldest"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"PipelineConfig.{name} must be True or False, "
                                 f"got {getattr(self, name)!r}")
        g = self.gil_switch_ms
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, float))
                              or not 0.01 <= g <= 100):
            raise ValueError(f"PipelineConfig.gil_switch_ms must be None or in 0.01..100, got {g!r}")
        if self.decode_thread not in (None, True, False):
            raise ValueError(f"PipelineConfig.decode_thread must be None, True or False, "
                             f"got {self.decode_thread!r}")

    @classmethod
    def for_source(cls, source: Any, pipelined: bool = True) -> PipelineConfig:
        """The standard choice for ``source``: a live camera drops the oldest frame when the
        sign side falls behind; a file, a folder or frames in memory are read losslessly."""
        return cls(pipelined=pipelined, drop_oldest=is_live(source))


SEQUENTIAL = PipelineConfig(pipelined=False)  # every stage on the caller's thread
LOSSLESS = PipelineConfig(pipelined=True, drop_oldest=False)  # pipelined, never drops a frame


class _SwitchInterval:
    """The interpreter's thread switch interval while at least one pipelined run asks for a
    shorter one (runs may overlap: the web app's sessions); restored when the last one ends."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._held: list[float] = []
        self._saved: float | None = None

    def enter(self, ms: float) -> None:
        with self._lock:
            if not self._held:
                self._saved = sys.getswitchinterval()
            self._held.append(ms / 1000.0)
            sys.setswitchinterval(min(self._held))

    def exit(self, ms: float) -> None:
        with self._lock:
            self._held.remove(ms / 1000.0)
            if self._held:
                sys.setswitchinterval(min(self._held))
            elif self._saved is not None:
                sys.setswitchinterval(self._saved)
                self._saved = None


_SWITCH = _SwitchInterval()


def is_live(source: Any) -> bool:
    """Whether ``source`` is a live camera (frames keep coming whether or not we keep up)."""
    return str(getattr(source, "name", "")).startswith("webcam:")


def _in_memory(frames: Any) -> bool:
    return isinstance(frames, (list, tuple, ArraySource))


class SignRun:
    """One pass of the sign side over a stream of frames: iterate it for ``(frame, output)``
    pairs in frame order; use it as a context manager so its threads always stop.

    ``extract(rgb, t)`` gives a frame's landmarks (the landmark stage, on the landmark thread
    when pipelined); ``consume(hands, t)`` runs the rest of the sign side on the caller's thread
    and returns what the caller gets beside the frame. Per-frame latency (the frame leaving the
    source -> its commit decision made) goes into ``timer`` as ``frame_to_decision``, the read
    time per frame as ``decode``."""

    def __init__(self, frames: Iterable[Frame], extract: Callable, consume: Callable,
                 config: PipelineConfig | None = None, timer=None) -> None:
        self.config = config or PipelineConfig()
        self._frames = frames
        self._extract = extract
        self._consume = consume
        self._timer = timer
        self._stages: list[BackgroundIterator] = []  # [decode?, landmarks] when pipelined
        self._started = False
        self._switch_ms: float | None = None  # the switch interval this run holds, if any
        self.frames_read = 0  # frames taken from the source
        self.frames_done = 0  # frames that reached the caller (read minus dropped)
        self.latency_ms: list[float] = []  # frame_to_decision per frame done
        c = self.config
        self.decode_thread = bool(c.pipelined and (c.decode_thread if c.decode_thread is not None
                                                   else not _in_memory(frames)))

    def _add(self, name: str, ms: float) -> None:
        if self._timer is not None:
            self._timer.add(name, ms)

    def _read(self) -> Iterator[tuple[Frame, float]]:
        """The source's frames, each stamped with the moment it left the source."""
        it = iter(self._frames)
        while True:
            t0 = time.perf_counter()
            try:
                frame = next(it)
            except StopIteration:
                return
            t1 = time.perf_counter()
            self._add("decode", (t1 - t0) * 1000.0)
            self.frames_read += 1
            yield frame, t1

    def _landmarks(self, item: tuple[Frame, float]) -> tuple[Frame, float, Any]:
        frame, read_at = item
        return frame, read_at, self._extract(frame.image, frame.t)

    def __iter__(self) -> Iterator[tuple[Frame, Any]]:
        if self._started:
            raise RuntimeError("a SignRun is iterated once; start another with run()")
        self._started = True
        c = self.config
        if c.pipelined:
            if c.gil_switch_ms is not None:
                self._switch_ms = float(c.gil_switch_ms)
                _SWITCH.enter(self._switch_ms)
            src: Iterable = self._read()
            if self.decode_thread:
                src = BackgroundIterator(src, c.queue_size, drop_oldest=c.drop_oldest,
                                         name="sign-decode")
                self._stages.append(src)
            lm = BackgroundIterator(src, c.queue_size, fn=self._landmarks,
                                    drop_oldest=c.drop_oldest, name="sign-landmarks")
            self._stages.append(lm)
            items: Iterable = lm
        else:
            items = map(self._landmarks, self._read())
        try:
            for frame, read_at, hands in items:
                out = self._consume(hands, frame.t)
                ms = (time.perf_counter() - read_at) * 1000.0
                self.latency_ms.append(ms)
                self._add("frame_to_decision", ms)
                self.frames_done += 1
                yield frame, out
        finally:
            self.close()

    def close(self) -> None:
        """Stop and join every thread of this run (idempotent)."""
        for stage in reversed(self._stages):
            stage.close()
        if self._switch_ms is not None:
            _SWITCH.exit(self._switch_ms)
            self._switch_ms = None

    def __enter__(self) -> SignRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stats(self) -> dict[str, Any]:
        """What the run did, for reports: its mode, frames in and out, frames dropped per queue
        because the caller fell behind, and frame -> commit decision latency p50/p95."""
        names = (["decoded"] if self.decode_thread else []) + (["landmarks"]
                                                                if self.config.pipelined else [])
        dropped = {n: s.dropped for n, s in zip(names, self._stages, strict=False)}
        lat = np.asarray(self.latency_ms, float)
        return {
            "pipelined": self.config.pipelined, "decode_thread": self.decode_thread,
            "queue_size": self.config.queue_size, "drop_oldest": self.config.drop_oldest,
            "frames_read": self.frames_read, "frames_done": self.frames_done,
            "dropped": dropped, "dropped_total": int(sum(dropped.values())),
            "frame_to_decision_ms": ({"p50": float(np.percentile(lat, 50)),
                                      "p95": float(np.percentile(lat, 95))} if lat.size else {}),
        }


__all__ = ["LOSSLESS", "SEQUENTIAL", "PipelineConfig", "SignRun", "is_live"]
