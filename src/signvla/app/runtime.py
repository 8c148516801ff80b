"""The sign-to-robot runtime: the sign side and the control side, wired through one slot.

* The **sign side** (:class:`signvla.stream.live.SignPipeline`) turns frames into committed
  glosses and YES/NO/STOP session events.
* The **control side** (:class:`RobotController`) steps the environment at 20 Hz with the policy's
  actions for the *current* instruction, which it reads from an :class:`InstructionSlot` before
  every step. The confirmed instruction holds until a new one is confirmed.
* **STOP** clears the slot; the very next control step holds the arm (zero motion, gripper as
  it was, so a held object is not dropped) and the instruction is discarded.
* A **policy failure** (server dead, timeout, bad reply) holds the arm the same way, reports the
  error, and the controller keeps asking the policy on later steps (it may come back).

Two drivers share these parts: :func:`run_lockstep` (offline video, deterministic: the simulated
control clock advances 20 steps per second of video) and :class:`LiveRuntime` (threads: the
control loop runs at 20 Hz of wall time and is never blocked by perception).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from signvla.policy.base import NOOP_ACTION, check_chunk
from signvla.policy.orientation import to_policy
from signvla.sim.base import CONTROL_HZ, MAX_STEPS, NUM_WAIT_STEPS
from signvla.stream.timing import StageTimer


@dataclass(frozen=True)
class RuntimeConfig:
    """How the control side runs."""

    control_hz: float = CONTROL_HZ  # control steps per second (LIBERO: 20)
    replan_steps: int | None = None  # actions executed per policy chunk (None: policy's advice)
    wait_steps: int = NUM_WAIT_STEPS  # no-op steps at the start while objects settle (LIBERO: 10)
    max_steps: int | None = None  # control steps allowed per instruction (None: suite's LIBERO max)
    view_size: int = 256  # robot camera render size for display and video
    stop_on_success: bool = True  # lockstep: end once the task succeeds and signing is over

    def __post_init__(self) -> None:
        if not self.control_hz > 0:
            raise ValueError(f"RuntimeConfig.control_hz must be > 0, got {self.control_hz!r}")
        if self.replan_steps is not None and self.replan_steps < 1:
            raise ValueError(f"RuntimeConfig.replan_steps must be >= 1, got {self.replan_steps!r}")
        if self.wait_steps < 0:
            raise ValueError(f"RuntimeConfig.wait_steps must be >= 0, got {self.wait_steps!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"RuntimeConfig.max_steps must be >= 1, got {self.max_steps!r}")
        if not 16 <= self.view_size <= 1024:
            raise ValueError(f"RuntimeConfig.view_size must be in 16..1024, got {self.view_size!r}")


@dataclass(frozen=True)
class SlotState:
    """What the control side should do now."""

    instruction: str | None  # the confirmed instruction, or None (hold)
    version: int  # increments on every set/stop, so a replaced instruction is noticed
    stopped: bool  # True after STOP until a new instruction is confirmed
    since: float  # sign-side time (s) of the change


class InstructionSlot:
    """Thread-safe hand-over of the current instruction from the sign side to the control side."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = SlotState(None, 0, False, 0.0)

    def get(self) -> SlotState:
        with self._lock:
            return self._state

    def set(self, instruction: str, t: float) -> SlotState:
        with self._lock:
            self._state = SlotState(instruction, self._state.version + 1, False, float(t))
            return self._state

    def stop(self, t: float) -> SlotState:
        with self._lock:
            self._state = SlotState(None, self._state.version + 1, True, float(t))
            return self._state

    def clear(self, t: float) -> SlotState:
        """No instruction and not stopped: a fresh start (the web page's scene reset)."""
        with self._lock:
            self._state = SlotState(None, self._state.version + 1, False, float(t))
            return self._state


@dataclass
class ControlStep:
    """One control step, as recorded."""

    index: int  # control step number since the start
    action: np.ndarray  # the (7,) action applied
    mode: str  # "wait", "idle", "act", "stop-hold", "fault-hold"
    instruction: str | None  # the instruction acted on (None when holding)
    version: int  # slot version the step saw
    success: bool  # task success after the step
    error: str | None = None  # the policy error when mode == "fault-hold"


# OSC_POSE maps an action of 1.0 to 5 cm of end-effector motion per step (robosuite/LIBERO).
OSC_POS_SCALE = 0.05
HOLD_GAIN = 1.0  # fraction of the drift from the hold point corrected per step


def hold_action(last: np.ndarray | None, eef: np.ndarray | None = None,
                anchor: np.ndarray | None = None) -> np.ndarray:
    """Hold still: gripper as last commanded (a held object stays held), no rotation, and - when
    the hold point ``anchor`` and the current ``eef`` position are known - a small corrective
    delta back to the anchor, so the arm brakes to where it was when the hold began instead of
    coasting on under a zero-delta target."""
    a = NOOP_ACTION.copy()
    if last is not None:
        a[6] = float(last[6])
    if eef is not None and anchor is not None:
        a[:3] = np.clip(HOLD_GAIN * (np.asarray(anchor) - np.asarray(eef)) / OSC_POS_SCALE,
                        -1.0, 1.0)
    return a


class _Preempted(Exception):
    """STOP or a new instruction came while the policy was still thinking."""


class _Busy(Exception):
    """A call abandoned by a preemption has not returned yet: no second call is started on
    the same client (a ZeroMQ socket used from two threads aborts the process)."""


# how often a control step waiting for the policy looks at the slot (STOP's latency bound)
PREEMPT_POLL_S = 0.02
# one lock per policy object: a runtime that replaces another (the web page's Reset scene) may
# share the policy while an abandoned call of the old one is still running on it
_POLICY_LOCKS: dict[int, threading.Lock] = {}
_LOCKS_GUARD = threading.Lock()


def _policy_lock(policy) -> threading.Lock:
    with _LOCKS_GUARD:
        return _POLICY_LOCKS.setdefault(id(policy), threading.Lock())


class RobotController:
    """The control side: one :meth:`step` reads the slot, asks the policy, steps the env.

    The policy runs on a worker thread of its own while the step watches the slot, so STOP (or
    a new instruction) ends the step at once, holding, even when a remote policy is slow or
    hung; the abandoned call's answer is dropped when it comes, and no other call starts on
    that policy until it has."""

    def __init__(self, env, policy, slot: InstructionSlot, config: RuntimeConfig | None = None,
                 on_step: Callable[[ControlStep, dict], None] | None = None) -> None:
        self.env = env
        self.policy = policy
        self.slot = slot
        self.config = config or RuntimeConfig()
        self.on_step = on_step
        self.timer = StageTimer()
        self.steps: list[ControlStep] = []
        self.faults: list[str] = []
        self._queue: list[np.ndarray] = []
        self._version = -1
        self._last_action: np.ndarray | None = None
        self._anchor: np.ndarray | None = None  # where a hold began (eef position)
        self.obs: dict[str, Any] | None = None
        self.steps_on_instruction = 0
        self.first_action_step: dict[int, int] = {}  # slot version -> first "act" step index
        suite = getattr(getattr(env, "task", None), "suite", "object")
        self.max_steps = self.config.max_steps or MAX_STEPS.get(suite, 300)
        self._pool = None  # the policy's worker thread (made on first use)
        self._pending = None  # the policy call in flight, if one was abandoned
        self._needs_reset = False  # a new instruction's policy reset has not happened yet

    def _call(self, fn, *args, version: int | None = None):
        """``fn(*args)`` on the policy's worker thread, serialised per policy object; raises
        :class:`_Preempted` when the slot moves on from ``version`` before it returns, and
        :class:`_Busy` while an abandoned call is still running."""
        from concurrent.futures import ThreadPoolExecutor
        from concurrent.futures import TimeoutError as FutureTimeout

        if self._pending is not None:
            if not self._pending.done():
                raise _Busy()
            self._pending = None
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="policy")
        lock = _policy_lock(self.policy)

        def run():
            with lock:
                return fn(*args)

        fut = self._pool.submit(run)
        while True:
            try:
                return fut.result(timeout=PREEMPT_POLL_S)
            except FutureTimeout:
                if version is not None and self.slot.get().version != version:
                    self._pending = fut
                    raise _Preempted() from None

    def close(self) -> None:
        """Let go of the policy's worker thread (a call still running ends on its own)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def reset(self, init_state: int = 0) -> dict[str, Any]:
        self.obs = self.env.reset(init_state)
        with contextlib.suppress(_Busy):  # a call still running: the next instruction resets
            self._call(self.policy.reset)
        self.steps.clear()
        self._queue.clear()
        self._version = -1
        self._last_action = None
        self._anchor = None
        return self.obs

    def _hold(self) -> np.ndarray:
        eef = self.obs.get("robot0_eef_pos") if self.obs is not None else None
        if self._anchor is None and eef is not None:
            self._anchor = np.asarray(eef, float).copy()
        return hold_action(self._last_action, eef, self._anchor)

    @property
    def index(self) -> int:
        return len(self.steps)

    def _policy_action(self, instruction: str, version: int) -> np.ndarray:
        if not self._queue:
            with self.timer.stage("policy"):
                chunk = check_chunk(self._call(self.policy.infer, self.obs, instruction,
                                               version=version),
                                    self.policy.metadata.name)
            n = self.config.replan_steps or int(
                (self.policy.metadata.extra or {}).get("replan_steps") or len(chunk))
            self._queue = list(chunk[: max(1, n)])
        return self._queue.pop(0)

    def step(self) -> ControlStep:
        """One control step (never raises on policy failure: it holds and records the error)."""
        if self.obs is None:
            raise RuntimeError("RobotController.step() before reset()")
        st = self.slot.get()
        if st.version != self._version:
            # A new instruction (or STOP): drop the queued chunk at once.
            self._queue.clear()
            self._version = st.version
            self.steps_on_instruction = 0
            self._needs_reset = st.instruction is not None
        if self._needs_reset and st.instruction is not None:
            try:
                self._call(self.policy.reset, version=st.version)
                self._needs_reset = False
            except (_Preempted, _Busy):
                pass  # the step below holds; the reset is tried again before the policy acts
            except Exception as exc:  # a dead server must not stop the control loop
                self._needs_reset = False
                self.faults.append(f"reset: {type(exc).__name__}: {exc}")
        error = None
        if self.index < self.config.wait_steps:
            mode, action = "wait", NOOP_ACTION.copy()
        elif st.instruction is None:
            mode = "stop-hold" if st.stopped else "idle"
            action = self._hold() if st.stopped else NOOP_ACTION.copy()
        elif self.steps_on_instruction >= self.max_steps:
            mode, action = "idle", self._hold()
        elif self._needs_reset:  # never act on a new instruction with the old one's history
            mode, action = "fault-hold", self._hold()
            error = "the policy is still answering an abandoned call; holding"
        else:
            try:
                action = self._policy_action(st.instruction, st.version)
                mode = "act"
                self.steps_on_instruction += 1
                self.first_action_step.setdefault(st.version, self.index)
            except _Preempted:  # STOP (or a new instruction) while the policy was thinking
                self._queue.clear()
                mode, action = ("stop-hold" if self.slot.get().stopped else "idle"), self._hold()
            except _Busy:  # the abandoned call has not returned: hold, and call no one else
                mode, action = ("stop-hold" if st.stopped else "fault-hold"), self._hold()
                error = "the policy is still answering an abandoned call; holding"
            except Exception as exc:  # PolicyError, timeouts, bad replies: hold still
                if isinstance(exc, KeyboardInterrupt):
                    raise
                error = f"{type(exc).__name__}: {exc}"
                self.faults.append(error)
                self._queue.clear()
                mode, action = "fault-hold", self._hold()
        # A STOP that arrived while the policy was thinking wins over the action it produced.
        if mode == "act" and self.slot.get().version != st.version:
            mode, action = "stop-hold", self._hold()
        if mode == "act":
            self._anchor = None  # a later hold anchors where the arm is then
        with self.timer.stage("env"):
            self.obs, _, _, info = self.env.step(action)
        self._last_action = action
        success = bool(info.get("success", False)) if isinstance(info, dict) else False
        rec = ControlStep(self.index, action, mode, st.instruction if mode == "act" else None,
                          st.version, success, error)
        self.steps.append(rec)
        if self.on_step is not None:
            self.on_step(rec, self.obs)
        return rec


@dataclass
class RunResult:
    """What a run did, for reports."""

    glosses: list[str] = field(default_factory=list)
    commits: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    instructions: list[dict] = field(default_factory=list)  # {instruction, t, step}
    stops: list[dict] = field(default_factory=list)  # {t, step, hold_step}
    success: bool = False
    success_step: int | None = None
    control_steps: int = 0
    frames: int = 0
    faults: list[str] = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    latency: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(vars(self))


def apply_events(events: Iterable, slot: InstructionSlot, result: RunResult, step: int) -> None:
    """Route the session's events into the slot (the one place that decides what reaches the
    robot): a confirmed instruction replaces the current one; STOP clears it."""
    from signvla.language.session import InstructionConfirmed, Stop

    for ev in events:
        if isinstance(ev, InstructionConfirmed):
            slot.set(ev.translation.instruction, ev.t)
            result.instructions.append({"instruction": ev.translation.instruction, "t": ev.t,
                                        "step": step, "version": slot.get().version})
        elif isinstance(ev, Stop):
            slot.stop(ev.t)
            result.stops.append({"t": ev.t, "step": step, "version": slot.get().version})


def _percentiles(xs: list[float]) -> dict:
    if not xs:
        return {}
    a = np.asarray(xs, float)
    return {"count": int(a.size), "p50": float(np.percentile(a, 50)),
            "p95": float(np.percentile(a, 95))}


def run_lockstep(frames: Iterable, pipeline, controller: RobotController, fps: float,
                 init_state: int = 0, tail_steps: int | None = None,
                 on_frame: Callable[[Any, Any], None] | None = None,
                 progress: Callable[[int], None] | None = None,
                 on_signing_done: Callable[[], None] | None = None,
                 pipelined: bool = False) -> RunResult:
    """Offline driver: after each video frame at time t, the control side catches up to
    ``t * control_hz`` steps. After the video, control runs on (signer idle) until success or
    the instruction's step budget. Deterministic for a given video.

    ``pipelined``: MediaPipe reads the next frames on the landmark thread while this thread runs
    the rest of the sign side and the control steps; lossless (no frame is ever dropped), so the
    result is the sequential one, only sooner."""
    from signvla.stream.live import event_to_dict
    from signvla.stream.pipelining import LOSSLESS, SEQUENTIAL

    result = RunResult()
    slot = controller.slot
    controller.reset(init_state)
    hz = controller.config.control_hz
    with pipeline.run(frames, LOSSLESS if pipelined else SEQUENTIAL) as run:
        for frame, out in run:
            apply_events(out.events, slot, result, controller.index)
            if on_frame is not None:
                on_frame(frame, out)
            while controller.index < int((frame.t + 1.0 / fps) * hz):
                controller.step()
            if progress is not None:
                progress(1)
    # Signing is over: let the robot finish the current instruction.
    if on_signing_done is not None:
        on_signing_done()
    budget = tail_steps if tail_steps is not None else controller.max_steps + 5
    for _ in range(budget):
        st = slot.get()
        if st.instruction is None or controller.steps_on_instruction >= controller.max_steps:
            break
        if controller.config.stop_on_success and controller.steps and controller.steps[-1].success:
            break
        controller.step()
    _finish(result, pipeline, controller)
    result.events = [event_to_dict(e) for e in pipeline.events]
    return result


def _finish(result: RunResult, pipeline, controller: RobotController) -> None:
    result.commits = [c.to_dict() for c in pipeline.commits]
    result.glosses = [c.gloss for c in pipeline.commits]
    result.frames = pipeline.frames
    result.control_steps = controller.index
    result.faults = list(controller.faults)
    succ = [s.index for s in controller.steps if s.success]
    result.success = bool(succ)
    result.success_step = succ[0] if succ else None
    result.timing = {"sign": pipeline.timer.summary(), "control": controller.timer.summary()}
    # confirm -> first robot action, in control steps and in seconds of (simulated) time
    lat = []
    for ins in result.instructions:
        first = controller.first_action_step.get(ins["version"])
        if first is not None:
            lat.append(first - ins["step"])
            ins["first_action_step"] = first
    stop_lat = []
    for s in result.stops:
        holds = [st.index for st in controller.steps
                 if st.index >= s["step"] and st.mode == "stop-hold"]
        if holds:
            s["hold_step"] = holds[0]
            stop_lat.append(holds[0] - s["step"])
    result.latency = {"confirm_to_action_steps": _percentiles(lat),
                      "stop_to_hold_steps": _percentiles(stop_lat)}


class LiveRuntime:
    """Threaded driver: perception in one thread, 20 Hz control in another.

    The control thread never waits for perception: it reads the slot, steps, and sleeps to the
    next period. ``latest_view`` holds the newest robot camera frame for a display or web page.
    """

    def __init__(self, pipeline, controller: RobotController, render_every: int = 4) -> None:
        self.pipeline = pipeline
        self.controller = controller
        self.slot = controller.slot
        self.result = RunResult()
        self.render_every = max(0, int(render_every))  # 0: never render (headless control)
        self.latest_view: np.ndarray | None = None
        self.latest_step: ControlStep | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._control_thread: threading.Thread | None = None
        self.commit_wall: dict[int, float] = {}  # slot version -> wall time of its commit
        self.action_wall: dict[int, float] = {}  # slot version -> wall time of its first action
        self.perception_times: list[float] = []

    # -- control side
    def start_control(self, init_state: int = 0) -> None:
        self.controller.reset(init_state)
        self._control_thread = threading.Thread(target=self._control_loop, name="control",
                                                daemon=True)
        self._control_thread.start()

    def _control_loop(self) -> None:
        period = 1.0 / self.controller.config.control_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            rec = self.controller.step()
            if rec.mode == "act" and rec.version not in self.action_wall:
                self.action_wall[rec.version] = time.monotonic()
            if self.render_every and rec.index % self.render_every == 0:
                try:
                    size = self.controller.config.view_size
                    img = self.controller.env.render(("agentview",), size)["agentview_image"]
                    self.latest_view = to_policy(img)  # what the policy sees
                except Exception:  # a render hiccup must not stop control
                    pass
            self.latest_step = rec
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                nxt = time.monotonic()  # fell behind: don't try to catch up in a burst

    # -- sign side
    def process(self, rgb: np.ndarray, t: float):
        """Feed one frame from the perception thread (or the web server)."""
        return self._feed(lambda: self.pipeline.process(rgb, t))

    def process_landmarks(self, hands, t: float):
        """Feed one frame's landmarks (landmark streams, benchmarks)."""
        return self._feed(lambda: self.pipeline.process_landmarks(hands, t))

    def _feed(self, run):
        t0 = time.perf_counter()
        with self._lock:
            out = run()
            before = self.slot.get().version
            apply_events(out.events, self.slot, self.result, self.controller.index)
            after = self.slot.get().version
            if after != before:
                self.commit_wall[after] = time.monotonic()
        self.perception_times.append(time.perf_counter() - t0)
        return out

    def stop_now(self, t: float) -> None:
        """The STOP button (web app): same effect as the STOP sign."""
        with self._lock:
            self.slot.stop(t)
            self.result.stops.append({"t": t, "step": self.controller.index,
                                      "version": self.slot.get().version})

    def close(self) -> RunResult:
        self._stop.set()
        if self._control_thread is not None:
            self._control_thread.join(timeout=5)
        self.controller.close()
        from signvla.stream.live import event_to_dict

        _finish(self.result, self.pipeline, self.controller)
        self.result.events = [event_to_dict(e) for e in self.pipeline.events]
        lat = [self.action_wall[v] - self.commit_wall[v] for v in self.commit_wall
               if v in self.action_wall]
        self.result.latency["confirm_to_action_ms"] = _percentiles([x * 1000 for x in lat])
        if self.perception_times:
            tot = float(np.sum(self.perception_times))
            fps = len(self.perception_times) / tot if tot else 0.0
            run = getattr(self.pipeline, "last_run", None)
            if run is not None:
                stats = run.stats()
                self.result.latency["sign_side_run"] = stats
                lm = self.pipeline.timer.summary().get("landmarks")
                if stats["pipelined"] and lm and fps:
                    # Two stages on two threads: the slower one sets the pace.
                    fps = min(fps, 1000.0 / lm["mean_ms"])
                elif lm and tot:
                    fps = len(self.perception_times) / (tot + lm["mean_ms"] * lm["count"] / 1000)
            self.result.latency["perception_fps"] = fps
        return self.result
