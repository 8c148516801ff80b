"""The web app's state: one runtime, one sign-side worker thread, at most one controlling page.

:class:`WebApp` holds what all connections share and does the work behind each message
(a camera frame, a typed gloss, STOP, a scene reset); the server only moves messages. The sign
side from landmarks on always runs on :attr:`WebApp.worker`, one thread, so frames and glosses
reach the session in order; a frame's decoding and MediaPipe run before that on
:attr:`WebApp.landmarker`, so the next frame's landmarks overlap this frame's features, model
and session (both release the GIL in native code). STOP goes to the instruction slot from any
thread, ahead of queued frames, and bumps :attr:`WebApp.generation` so frames received before
it are dropped unconsumed.
"""

from __future__ import annotations

import contextlib
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from signvla.app.web.config import ServeConfig
from signvla.app.web.protocol import KEYS, decode_frame, hands_json
from signvla.app.web.wiring import build_runtime, task_spec
from signvla.console import warn
from signvla.errors import InputError

# a frame whose capture time lies further than this from the page's first one is not believed
# (see WebApp._clock): a page runs for days at most, its clock in milliseconds
MAX_CLIENT_SPAN_MS = 1e9


def scene_record(result: dict) -> dict:
    """What one scene (from a start or a Reset scene to the next) did, for the summary."""
    keys = ("instructions", "stops", "success", "success_step", "control_steps", "faults")
    return {k: result.get(k) for k in keys}


class WebApp:
    """State shared by all connections: one runtime, one sign-side worker thread, at most one
    controlling page."""

    def __init__(self, config: ServeConfig, runtime_factory=None) -> None:
        self.config = config
        self.factory = runtime_factory or build_runtime
        self.runtime = None
        self.load_error: str | None = None
        self.ready = threading.Event()
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sign-side")
        self.landmarker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="landmarks")
        self.generation = 0  # bumped by STOP: frames received before it are not consumed
        self.active = None  # the controlling connection
        self.connections = 0
        self.typed: list[dict] = []  # glosses typed or clicked (YES/NO buttons), not recognised
        self.commits_sent = 0
        self.last_t = 0.0  # sign-side clock (s), monotonic across connections
        self._client_origin: tuple[float, float] | None = None  # (client ms, server t) at start
        self.frames_in = 0
        self.frames_bad = 0
        self.started = time.monotonic()
        self.stats = {"frames": 0, "errors": 0, "stops": 0}
        # what the summary must not forget: scenes ended by Reset scene, and the signs read by
        # pages that have since disconnected (a new page starts a fresh sign side)
        self.scenes: list[dict] = []
        self.earlier_commits: list[dict] = []

    # -- lifecycle
    def load(self) -> None:
        try:
            self.runtime = self.factory(self.config)
        except Exception as exc:  # shown on the page and in the log; the server keeps serving
            self.load_error = f"{type(exc).__name__}: {exc}"
            warn(f"serve: the runtime failed to start: {self.load_error}")
        finally:
            self.ready.set()

    def close(self) -> dict | None:
        self.landmarker.shutdown(wait=True, cancel_futures=True)
        self.worker.shutdown(wait=True, cancel_futures=True)
        rt = self.runtime
        self.runtime = None
        if rt is None:
            return None
        result = rt.close().to_dict()
        with contextlib.suppress(Exception):
            rt.controller.env.close()
        with contextlib.suppress(Exception):
            rt.pipeline.extractor.close()
        result["commits"] = self.earlier_commits + result["commits"]
        result["glosses"] = [c["gloss"] for c in result["commits"]]
        result["scenes"] = [*self.scenes, scene_record(result)]
        return result

    # -- descriptions
    def task_info(self) -> dict:
        info_: dict[str, Any] = {"suite": self.config.suite, "task": self.config.task}
        try:
            spec = task_spec(self.config)
            info_.update(instruction=spec.instruction, objects=list(spec.objects), name=spec.name)
        except Exception as exc:
            info_["error"] = str(exc)
        return info_

    def welcome(self) -> dict:
        rt = self.runtime
        vocab = list(rt.pipeline.vocab.glosses) if rt is not None else []
        return {"type": "welcome", "ready": self.ready.is_set() and rt is not None,
                "error": self.load_error, "task": self.task_info(), "confirm": self.config.confirm,
                "policy": self.config.policy, "glosses": vocab, "keys": KEYS,
                "limits": {"max_frame_bytes": self.config.max_frame_bytes,
                           "max_in_flight": self.config.max_in_flight,
                           "max_text_bytes": self.config.max_text_bytes},
                "synthetic_note": "the embedded recognizer is trained on a synthetic signer",
                "left_handed": self.left_handed()}

    def robot_state(self) -> dict:
        rt = self.runtime
        if rt is None:
            return {"type": "robot", "ready": False, "error": self.load_error}
        st = rt.slot.get()
        step = rt.latest_step
        c = rt.controller
        return {"type": "robot", "ready": True, "step": c.index,
                "mode": step.mode if step is not None else "starting",
                "instruction": st.instruction, "stopped": st.stopped, "version": st.version,
                "success": bool(step.success) if step is not None else False,
                "faults": len(c.faults), "last_fault": c.faults[-1] if c.faults else None}

    def session_state(self) -> dict:
        rt = self.runtime
        if rt is None:
            return {}
        pipe = rt.pipeline
        sess = pipe.session
        st = rt.slot.get()
        glosses = [{"gloss": c.gloss, "t": round(float(c.t), 3),
                    "confidence": round(float(c.confidence), 3), "typed": False}
                   for c in pipe.commits] + self.typed
        glosses.sort(key=lambda g: g["t"])
        return {"glosses": glosses[-40:],
                "pending": list(sess.pending) if sess is not None else [],
                "waiting": sess.waiting.instruction if sess is not None and sess.waiting else None,
                "instruction": st.instruction, "stopped": st.stopped, "version": st.version}

    # -- the sign side (always on the worker thread)
    def _clock(self, client_ms: float) -> float:
        """Client capture time -> sign-side time: the client's own spacing, monotonic."""
        if self._client_origin is None:
            self._client_origin = (client_ms, self.last_t + 0.1 if self.last_t else 0.0)
        c0, s0 = self._client_origin
        t = s0 + (client_ms - c0) / 1000.0
        if not np.isfinite(t) or abs(client_ms - c0) > MAX_CLIENT_SPAN_MS or t <= self.last_t:
            # NaN, or a capture time from nowhere (1e300 froze every later frame's time):
            # not believed, and it does not move the page's clock origin either
            t = self.last_t + 1e-3
        self.last_t = t
        return t

    def new_session(self) -> None:
        """A page connected: a fresh sign side (the robot keeps its scene)."""
        rt = self.runtime
        self._client_origin = None
        self.typed = []
        if rt is None:
            return
        self.earlier_commits.extend(c.to_dict() for c in rt.pipeline.commits)
        rt.pipeline.reset()
        if rt.pipeline.session is not None:
            rt.pipeline.session.reset()

    def process_frame(self, seq: int, client_ms: float, data: bytes) -> dict:
        """Both stages of one frame, one after the other (``serve --sequential``, tests)."""
        return self.consume_frame(self.extract_frame(seq, client_ms, data))

    def extract_frame(self, seq: int, client_ms: float, data: bytes) -> dict:
        """Stage 1, on :attr:`landmarker`, in frame order: decode, the sign-side clock,
        MediaPipe. Touches nothing stage 2 reads."""
        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting; try again shortly")
        rgb = decode_frame(data, self.config.max_frame_side)
        t = self._clock(client_ms)
        t0 = time.perf_counter()
        hands = rt.pipeline.extract(rgb, t)
        return {"seq": seq, "t": t, "size": (rgb.shape[1], rgb.shape[0]), "hands": hands,
                "landmarks_ms": (time.perf_counter() - t0) * 1000.0}

    def consume_frame(self, x: dict) -> dict:
        """Stage 2, on :attr:`worker`, in frame order: features, model, buffer, session, and
        the reply for the page."""
        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting; try again shortly")
        seq, t, (w, h) = x["seq"], x["t"], x["size"]
        rt.pipeline.streamer.set_aspect(w / h)
        t0 = time.perf_counter()
        out = rt.process_landmarks(x["hands"], t)
        ms = x["landmarks_ms"] + (time.perf_counter() - t0) * 1000.0
        self.stats["frames"] += 1
        from signvla.stream.live import event_to_dict

        probs = rt.pipeline.last_probs
        vocab = rt.pipeline.vocab.glosses
        top = ([] if probs is None else
               [[vocab[i], round(float(probs[i]), 4)] for i in np.argsort(-probs)[:5]])
        commit = None
        if out.commit is not None:
            commit = {"gloss": out.commit.gloss, "confidence": round(float(out.commit.confidence), 3)}
        return {"type": "frame", "seq": seq, "t": round(t, 4), "size": [w, h],
                "hands": hands_json(out.hands), "top": top, "commit": commit,
                "events": [event_to_dict(e) for e in out.events],
                "state": self.session_state(), "ms": round(ms, 1),
                "ood": list(getattr(getattr(rt.pipeline.streamer, "ood", None), "messages", []))}

    def _now(self) -> float:
        """Sign-side time for a button press: never before what the session has seen."""
        rt = self.runtime
        grid = getattr(rt.pipeline, "last_time", 0.0) if rt is not None else 0.0
        return max(self.last_t, float(grid), 0.0)

    def left_handed(self) -> bool:
        """Whether the sign side reads a left-handed signer now."""
        from signvla.recognition.handedness import LeftHandedRecognizer

        rt = self.runtime
        return rt is not None and isinstance(rt.pipeline.streamer.recognizer, LeftHandedRecognizer)

    def set_left_handed(self, left: bool) -> dict:
        """The page's "I sign with my left hand" switch, on the sign-side thread: the same
        model read on mirrored windows (signvla.recognition.handedness) from the next frame on."""
        from signvla.recognition.handedness import LeftHandedRecognizer

        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting; try again shortly")
        if not isinstance(left, bool):
            raise InputError(f'"left" must be true or false, got {left!r}')
        pipe = rt.pipeline
        cur = pipe.streamer.recognizer
        base = cur.inner if isinstance(cur, LeftHandedRecognizer) else cur
        if left != isinstance(cur, LeftHandedRecognizer):
            pipe.set_recognizer(LeftHandedRecognizer(base) if left else base)
        return {"type": "hand", "left_handed": self.left_handed()}

    def feed_gloss(self, gloss: str, typed: bool = True) -> dict:
        """A gloss from a button or the keyboard, through the same session as signed ones."""
        from signvla.app.runtime import apply_events
        from signvla.stream.live import event_to_dict

        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting; try again shortly")
        g = str(gloss).strip().upper()
        vocab = rt.pipeline.vocab.glosses
        if g not in vocab or g == "IDLE":
            raise InputError(f"unknown gloss {gloss!r}; choose one of: "
                             f"{', '.join(x for x in vocab if x != 'IDLE')}")
        sess = rt.pipeline.session
        if sess is None:
            raise InputError("this pipeline has no YES/NO/STOP session")
        t = self._now()
        events = sess.feed(g, t)
        apply_events(events, rt.slot, rt.result, rt.controller.index)
        if typed:
            self.typed.append({"gloss": g, "t": round(t, 3), "confidence": 1.0, "typed": True})
        return {"type": "state", "events": [event_to_dict(e) for e in events],
                "state": self.session_state()}

    def stop(self) -> dict:
        """The STOP button: straight to the slot (the robot holds on its next step)."""
        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting")
        rt.stop_now(self._now())
        self.stats["stops"] += 1
        return {"step": rt.controller.index, "version": rt.slot.get().version}

    def stop_session(self) -> dict:
        """After :meth:`stop`, on the sign-side thread: the session drops its pending and
        current command like the STOP sign does. A frame that was already being processed when
        STOP came may have confirmed a command meanwhile: STOP wins, the slot is stopped again."""
        from signvla.stream.live import event_to_dict

        rt = self.runtime
        sess = rt.pipeline.session if rt is not None else None
        events = sess.feed("STOP", self._now()) if sess is not None else []
        if rt is not None and not rt.slot.get().stopped:
            rt.stop_now(self._now())
        return {"type": "state", "events": [event_to_dict(e) for e in events],
                "state": self.session_state()}

    def reset_scene(self) -> dict:
        """Robot and objects back to the task's init state (a fresh control thread)."""
        from signvla.app.runtime import LiveRuntime

        old = self.runtime
        if old is None:
            raise InputError(self.load_error or "the runtime is still starting")
        self.scenes.append(scene_record(old.close().to_dict()))
        new = LiveRuntime(old.pipeline, old.controller, render_every=old.render_every)
        # back to the start: no instruction and not STOPPED (the page then shows "waiting for a
        # command"), and the session forgets a half-signed or pending command
        new.slot.clear(self._now())
        if new.pipeline.session is not None:
            new.pipeline.session.reset()
        new.start_control(self.config.init_state)
        self.runtime = new
        return {"type": "state", "events": [{"event": "SceneReset", "t": self._now()}],
                "state": self.session_state()}


__all__ = ["WebApp", "scene_record"]
