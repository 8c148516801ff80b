"""Behaviour around any Policy, by wrapping: execute a chunk step by step, record, fail safe.

``SafePolicy(client)`` turns any failure into a hold (no motion, the gripper as the last chunk
left it: a held object is not dropped) plus a report, and keeps retrying at a bounded rate; ``ChunkBroker(policy, n)`` executes n of each
(H, 7) chunk and then re-queries (also at once when the instruction changes, so a new sign
command takes effect without finishing an old chunk); ``Recorder`` logs every call.
Typical stack: ``ChunkBroker(SafePolicy(Recorder(make_policy(name), path)))``.
"""

from __future__ import annotations

import collections
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.policy.base import (
    NOOP_ACTION,
    Observation,
    Policy,
    PolicyError,
    PolicyMetadata,
    check_chunk,
    hold_action,
)


def default_replan_steps(meta: PolicyMetadata) -> int:
    """How many actions of a chunk to execute: the policy's own advice, else the whole chunk."""
    n = meta.extra.get("replan_steps") if isinstance(meta.extra, dict) else None
    return int(n) if n else max(1, int(meta.action_horizon))


class ChunkBroker:
    """Executes ``n`` actions of each chunk, then asks the policy again."""

    def __init__(self, policy: Policy, n: int | None = None):
        if n is not None and n < 1:
            raise InputError(f"ChunkBroker n must be >= 1, got {n!r}")
        self.policy = policy
        self.n = n
        self._queue: collections.deque[np.ndarray] = collections.deque()
        self._instruction: str | None = None
        self.queries = 0  # how many times the inner policy was asked (for reports/tests)

    @property
    def metadata(self) -> PolicyMetadata:
        return self.policy.metadata

    def reset(self) -> None:
        self._queue.clear()
        self._instruction = None
        self.policy.reset()

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        """A broker is still a Policy: one step's action as a (1, 7) chunk."""
        return self.act(obs, instruction)[None]

    def act(self, obs: Observation, instruction: str) -> np.ndarray:
        """The (7,) action for this step."""
        if instruction != self._instruction:
            self._queue.clear()
            self._instruction = instruction
        if not self._queue:
            chunk = check_chunk(self.policy.infer(obs, instruction), self.metadata.name)
            self.queries += 1
            n = self.n or default_replan_steps(self.metadata)
            self._queue.extend(chunk[: max(1, n)])
        return self._queue.popleft().copy()


@dataclass(frozen=True)
class SafetyConfig:
    """What SafePolicy does when the wrapped policy fails."""

    retry_interval_s: float = 0.5  # after a failure, hold (no call) this long before retrying
    max_consecutive_failures: int | None = None  # give up (raise) after this many; None = never
    hold_on_any_error: bool = True  # also hold on unexpected exceptions, not only PolicyError
    call_timeout_s: float | None = None  # hold if one call takes longer (runs in a worker thread)

    def __post_init__(self) -> None:
        if self.call_timeout_s is not None and not self.call_timeout_s > 0:
            raise InputError(f"call_timeout_s must be > 0 or None, got {self.call_timeout_s!r}")
        if self.retry_interval_s < 0:
            raise InputError(f"retry_interval_s must be >= 0, got {self.retry_interval_s!r}")
        if self.max_consecutive_failures is not None and self.max_consecutive_failures < 1:
            raise InputError("max_consecutive_failures must be >= 1 or None, got "
                             f"{self.max_consecutive_failures!r}")


class _StillRunning(Exception):
    """An overrunning call has not returned yet (hold, don't count another failure)."""


@dataclass(frozen=True)
class PolicyFault:
    """One failure SafePolicy absorbed."""

    time: float  # time.time() of the failure
    error: str  # "ExceptionType: message"
    consecutive: int  # failures in a row, including this one


class SafePolicy:
    """Never lets a policy failure move the robot: on error it returns the no-op and reports.

    With ``call_timeout_s`` the wrapped call runs in one worker thread: a call that overruns
    is a failure (hold + report); until it finishes, later steps hold without starting another
    call (calls never pile up), and its late result is dropped, since it answers an old
    observation. Remote clients have their own receive timeouts; this guards local policies
    and control loops that must never block.
    """

    def __init__(self, policy: Policy, config: SafetyConfig | None = None,
                 on_error: Callable[[PolicyFault], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.policy = policy
        self.config = config or SafetyConfig()
        self.on_error = on_error if on_error is not None else self._warn
        self.faults: list[PolicyFault] = []
        self.consecutive_failures = 0
        self.holds = 0  # no-op chunks returned instead of the policy's
        self._clock = clock
        self._last_failure: float | None = None
        self._worker = None  # concurrent.futures executor, made on first timed call
        self._pending = None  # the overrunning call's future, while it runs
        self._gripper = float(NOOP_ACTION[6])  # the last chunk's gripper: a hold keeps it

    @staticmethod
    def _warn(fault: PolicyFault) -> None:
        from signvla.console import warn

        warn(f"policy failed ({fault.error}); holding the robot still "
             f"[{fault.consecutive} failure(s) in a row]")

    @property
    def metadata(self) -> PolicyMetadata:
        return self.policy.metadata

    @property
    def healthy(self) -> bool:
        return self.consecutive_failures == 0

    @property
    def last_error(self) -> str | None:
        return self.faults[-1].error if self.faults else None

    def reset(self) -> None:
        try:
            self.policy.reset()
        except Exception as exc:  # a reset failure must not stop the episode from starting
            if not self.config.hold_on_any_error and not isinstance(exc, PolicyError):
                raise
            self._fail(exc)

    def _hold(self) -> np.ndarray:
        self.holds += 1
        return hold_action(self._gripper)[None]

    def _fail(self, exc: BaseException) -> None:
        self.consecutive_failures += 1
        self._last_failure = self._clock()
        fault = PolicyFault(time.time(), f"{type(exc).__name__}: {exc}", self.consecutive_failures)
        self.faults.append(fault)
        self.on_error(fault)
        limit = self.config.max_consecutive_failures
        if limit is not None and self.consecutive_failures >= limit:
            raise PolicyError(f"{self.metadata.name}: giving up after {limit} consecutive "
                              f"failures; last: {fault.error}") from exc

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        if (self._last_failure is not None and self.consecutive_failures
                and self._clock() - self._last_failure < self.config.retry_interval_s):
            return self._hold()
        try:
            chunk = check_chunk(self._call(obs, instruction), self.metadata.name)
        except _StillRunning:
            return self._hold()
        except KeyboardInterrupt:
            raise
        except Exception as exc:
            if not self.config.hold_on_any_error and not isinstance(exc, PolicyError):
                raise
            self._fail(exc)
            return self._hold()
        self.consecutive_failures = 0
        self._gripper = float(chunk[-1, 6])
        return chunk

    def _call(self, obs: Observation, instruction: str) -> np.ndarray:
        timeout = self.config.call_timeout_s
        if timeout is None:
            return self.policy.infer(obs, instruction)
        import concurrent.futures as cf

        if self._pending is not None:
            if not self._pending.done():
                raise _StillRunning
            self._pending = None  # finished late: its answer is stale, drop it
        if self._worker is None:
            self._worker = cf.ThreadPoolExecutor(1, thread_name_prefix="safe-policy")
        fut = self._worker.submit(self.policy.infer, obs, instruction)
        try:
            return fut.result(timeout)
        except cf.TimeoutError:
            self._pending = fut
            raise PolicyError(f"{self.metadata.name}: no action within {timeout:g}s "
                              "(call_timeout_s); holding until it returns") from None

    def close(self) -> None:
        if self._worker is not None:
            self._worker.shutdown(wait=False, cancel_futures=True)
            self._worker = None
        close = getattr(self.policy, "close", None)
        if callable(close):
            close()


def _jsonable(v: Any, with_images: bool) -> Any:
    a = np.asarray(v) if isinstance(v, (np.ndarray, np.generic, list, tuple)) else v
    if isinstance(a, np.ndarray):
        if a.ndim >= 2 and a.dtype == np.uint8 and not with_images:
            return {"image_shape": list(a.shape)}
        if a.dtype.kind in "biuf":
            return a.tolist()
        return str(a.tolist())
    if isinstance(a, (str, int, float, bool)) or a is None:
        return a
    if isinstance(a, dict):
        return {str(k): _jsonable(x, with_images) for k, x in a.items()}
    return str(a)


class Recorder:
    """Records every call (observation without images unless asked, instruction, chunk,
    latency, error) to a list and, if given a path, to a JSON-lines file, one line per call,
    flushed at once so a crash loses at most the call in flight."""

    def __init__(self, policy: Policy, path: str | os.PathLike | None = None, *,
                 with_images: bool = False, records: list[dict[str, Any]] | None = None):
        self.policy = policy
        self.with_images = with_images
        self.records: list[dict[str, Any]] = records if records is not None else []
        self.path = Path(path) if path is not None else None
        self._fh = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())
        self._episode = 0
        self._step = 0

    @property
    def metadata(self) -> PolicyMetadata:
        return self.policy.metadata

    def reset(self) -> None:
        self.policy.reset()
        self._episode += 1
        self._step = 0

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        t0 = time.perf_counter()
        rec: dict[str, Any] = {"episode": self._episode, "step": self._step, "time": time.time(),
                               "instruction": instruction,
                               "obs": {k: _jsonable(v, self.with_images) for k, v in obs.items()}}
        try:
            chunk = self.policy.infer(obs, instruction)
        except Exception as exc:
            rec.update(latency_ms=(time.perf_counter() - t0) * 1e3, chunk=None,
                       error=f"{type(exc).__name__}: {exc}")
            self._write(rec)
            raise
        rec.update(latency_ms=(time.perf_counter() - t0) * 1e3,
                   chunk=np.asarray(chunk, dtype=np.float64).tolist(), error=None)
        self._write(rec)
        return chunk

    def _write(self, rec: dict[str, Any]) -> None:
        self._step += 1
        self.records.append(rec)
        if self._fh is not None:
            self._fh.write(json.dumps(rec) + "\n")
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
