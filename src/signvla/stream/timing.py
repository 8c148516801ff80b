"""Per-stage latency bookkeeping (p50/p95), shared by the streaming and robot runtimes."""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np


class StageTimer:
    """Collects durations per named stage; :meth:`summary` gives count, p50, p95, mean (ms)."""

    def __init__(self, max_samples: int = 100_000) -> None:
        self._ms: dict[str, list[float]] = defaultdict(list)
        self._max = max_samples
        self._lock = threading.Lock()  # stages of a pipelined run add from several threads

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, (time.perf_counter() - t0) * 1000.0)

    def add(self, name: str, ms: float) -> None:
        with self._lock:
            xs = self._ms[name]
            if len(xs) < self._max:
                xs.append(float(ms))

    def values(self, name: str) -> list[float]:
        return list(self._ms.get(name, ()))

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        with self._lock:
            items = [(name, list(xs)) for name, xs in self._ms.items()]
        for name, xs in items:
            if xs:
                a = np.asarray(xs)
                out[name] = {"count": int(a.size), "p50_ms": float(np.percentile(a, 50)),
                             "p95_ms": float(np.percentile(a, 95)), "mean_ms": float(a.mean())}
        return out
