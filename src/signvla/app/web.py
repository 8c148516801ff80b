"""`signvla serve`: the web app. The browser's camera -> signs -> robot, with YES / NO / STOP.

One port serves both the page (plain HTTP GET for ``/``, ``/app.js``, ``/style.css``) and the
live stream (a WebSocket at ``/ws``), with the ``websockets`` package's ``process_request`` hook.

Protocol (never pickle; JSON for control, binary for images)::

    browser -> server  binary  0x01 | seq u32 LE | capture time ms f64 LE | JPEG or PNG bytes
                       text    {"type": "hello", "token": "..."}   first message (token optional
                                                                     when the page URL had it)
                               {"type": "yes"} {"type": "no"} {"type": "stop"}
                               {"type": "gloss", "gloss": "PICK"}  typed gloss (keyboard fallback)
                               {"type": "reset"}                   robot back to its start state
                               {"type": "ping"}
    server -> browser  text    welcome / status / frame (landmarks, top-k, commits, session
                               state, seq ack) / state / robot / error / pong
                       binary  0x02 | JPEG of the robot camera (upright), a few per second

Rules that keep it safe:

* Binds 127.0.0.1 by default. A non-loopback bind needs a token (``--token`` or the
  ``SIGNVLA_WEB_TOKEN`` environment variable), and then *every* connection presents it: HTTP by
  ``?token=`` (answered with an HttpOnly cookie, so the page's assets and its WebSocket carry it)
  or ``Authorization: Bearer``; the WebSocket by query, cookie or its first message.
* The WebSocket refuses foreign ``Origin`` headers (another web site cannot drive the robot).
* One controlling page at a time; when it disconnects the robot is stopped (dead man's rule).
* Message sizes are limited; a bad message gets an ``error`` reply and the server lives.
* STOP (button, Space/Escape, or the STOP sign) goes straight to the instruction slot, not
  behind queued camera frames: the next control step holds the arm.

Camera frames arrive at whatever rate the browser and this machine manage (the page keeps a few
frames in flight and drops the rest); :class:`RateAdapter` resamples their landmarks onto the
recognizer's 30 Hz frame grid, so a sign signed at normal speed still looks like one to the
model when only 12 frames a second get through.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hmac
import ipaddress
import json
import os
import re
import signal
import struct
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from signvla.console import info, warn
from signvla.errors import InputError, SignVLAError

FRAME_IN = 0x01  # binary message kind: a camera frame from the page
VIEW_OUT = 0x02  # binary message kind: a robot camera JPEG to the page
FRAME_HEADER = struct.Struct("<BId")  # kind, seq, capture time (ms)
TOKEN_ENV = "SIGNVLA_WEB_TOKEN"
COOKIE = "signvla_token"
MIN_TOKEN_LEN = 8
TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~+/=-]+")
STATIC_FILES = {  # URL path -> (file in signvla/app/static, content type)
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
SECURITY_HEADERS = {
    "Content-Security-Policy": ("default-src 'self'; img-src 'self' blob: data:; "
                                "media-src 'self' blob: mediastream:; connect-src 'self' ws: wss:; "
                                "style-src 'self'; script-src 'self'; frame-ancestors 'none'"),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-store",
}
KEYS = {"yes": ["Y", "Enter"], "no": ["N"], "stop": ["Space", "Escape"], "reset": ["R"]}


# ------------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class ServeConfig:
    """Everything `signvla serve` needs."""

    host: str = "127.0.0.1"  # bind address; non-loopback needs a token
    port: int = 8765  # TCP port for the page and the WebSocket (0: any free port)
    token: str | None = None  # shared secret every connection must present (None: none)
    suite: str = "object"  # simulation suite (and the scene commands are validated against)
    task: int = 6  # task of the suite whose scene is on the table (6: the butter)
    init_state: int = 0  # fixed init state of the task
    policy: str = "scripted"  # any policy name (signvla.policy.registry)
    checkpoint: str = "signs"  # recognizer checkpoint path or embedded name (signs: the live model)
    preset: str = "live"  # stability buffer preset (live: the paper's + no double commits)
    confirm: str = "yes"  # "yes": commands wait for YES; "none": execute at once
    view_fps: float = 4.0  # robot camera frames per second sent to the page
    view_size: int = 224  # robot camera render size (pixels, square)
    grid_fps: float = 30.0  # frame rate the recognizer expects (camera frames are resampled)
    max_gap_s: float = 0.5  # a longer pause between frames restarts the grid (no fake motion)
    max_frame_bytes: int = 1 << 20  # largest accepted camera image
    max_frame_side: int = 1920  # largest accepted camera image width or height (pixels)
    max_text_bytes: int = 4096  # largest accepted JSON control message
    max_in_flight: int = 3  # camera frames the page may have unanswered (it drops the rest)
    jpeg_quality: int = 80  # robot view JPEG quality

    def __post_init__(self) -> None:
        if not self.host or any(c.isspace() for c in self.host):
            raise ValueError(f"ServeConfig.host must be an address, got {self.host!r}")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"ServeConfig.port must be in 0..65535, got {self.port!r}")
        if self.token is not None and len(self.token) < MIN_TOKEN_LEN:
            raise ValueError(f"ServeConfig.token must have at least {MIN_TOKEN_LEN} characters "
                             f"(got {len(self.token)})")
        if self.token is not None and not TOKEN_CHARS.fullmatch(self.token):
            raise ValueError("ServeConfig.token may only use letters, digits and . _ ~ + / = - "
                             "(it travels in a URL and a cookie)")
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"binding to {self.host!r} (not loopback) requires a token: pass "
                             f"--token T (>= {MIN_TOKEN_LEN} characters) or set {TOKEN_ENV}")
        if self.confirm not in ("yes", "none"):
            raise ValueError(f"ServeConfig.confirm {self.confirm!r}; choose one of: yes, none")
        if int(self.task) < 0 or int(self.init_state) < 0:
            raise ValueError(f"ServeConfig.task/init_state must be >= 0, got {self.task!r}/"
                             f"{self.init_state!r}")
        if not 0.2 <= float(self.view_fps) <= 30:
            raise ValueError(f"ServeConfig.view_fps must be in 0.2..30, got {self.view_fps!r}")
        if not 32 <= int(self.view_size) <= 1024:
            raise ValueError(f"ServeConfig.view_size must be in 32..1024, got {self.view_size!r}")
        if not 1 <= float(self.grid_fps) <= 120:
            raise ValueError(f"ServeConfig.grid_fps must be in 1..120, got {self.grid_fps!r}")
        if not float(self.max_gap_s) > 0:
            raise ValueError(f"ServeConfig.max_gap_s must be > 0, got {self.max_gap_s!r}")
        if not 1024 <= int(self.max_frame_bytes) <= (8 << 20):
            raise ValueError(f"ServeConfig.max_frame_bytes must be in 1 KiB..8 MiB, got "
                             f"{self.max_frame_bytes!r}")
        if not 16 <= int(self.max_frame_side) <= 4096:
            raise ValueError(f"ServeConfig.max_frame_side must be in 16..4096, got "
                             f"{self.max_frame_side!r}")
        if not 64 <= int(self.max_text_bytes) <= 65536:
            raise ValueError(f"ServeConfig.max_text_bytes must be in 64..65536, got "
                             f"{self.max_text_bytes!r}")
        if not 1 <= int(self.max_in_flight) <= 1000:
            raise ValueError(f"ServeConfig.max_in_flight must be in 1..1000, got "
                             f"{self.max_in_flight!r}")
        if not 10 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"ServeConfig.jpeg_quality must be in 10..100, got "
                             f"{self.jpeg_quality!r}")

    @property
    def token_required(self) -> bool:
        return bool(self.token)


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost' (what only this machine can reach)."""
    h = host.strip().strip("[]").lower()
    if h in ("localhost", "localhost.", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False  # a host name: assume it is reachable from elsewhere


def tokens_equal(given: str | None, expected: str | None) -> bool:
    if not expected:
        return True
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "replace"), expected.encode("utf-8"))


# ------------------------------------------------------------------------------ images


def image_size(data: bytes) -> tuple[str, int, int]:
    """(format, width, height) of a JPEG or PNG, read from its header before decoding (a small
    file can declare a huge image; we refuse those instead of allocating them)."""
    b = memoryview(data)
    if len(b) >= 24 and bytes(b[:8]) == b"\x89PNG\r\n\x1a\n" and bytes(b[12:16]) == b"IHDR":
        w, h = struct.unpack(">II", b[16:24])
        return "png", int(w), int(h)
    if len(b) < 4 or b[0] != 0xFF or b[1] != 0xD8:
        raise InputError("camera frame is neither JPEG nor PNG")
    i = 2
    n = len(b)
    while i + 4 <= n:
        if b[i] != 0xFF:
            raise InputError(f"corrupt JPEG: no marker at byte {i}")
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        seg = (b[i + 2] << 8) | b[i + 3]
        if seg < 2:
            raise InputError(f"corrupt JPEG: segment length {seg} at byte {i}")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > n:
                break
            h = (b[i + 5] << 8) | b[i + 6]
            w = (b[i + 7] << 8) | b[i + 8]
            return "jpeg", int(w), int(h)
        i += 2 + seg
    raise InputError("corrupt JPEG: no frame header (SOF) found")


def decode_frame(data: bytes, max_side: int) -> np.ndarray:
    """A JPEG/PNG camera frame -> RGB uint8 (H, W, 3); InputError names what is wrong."""
    from signvla._optional import require

    fmt, w, h = image_size(data)
    if not (16 <= w <= max_side and 16 <= h <= max_side):
        raise InputError(f"camera frame is {w}x{h}; width and height must be in 16..{max_side}")
    cv2 = require("cv2", purpose="decoding camera frames")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or img.shape[:2] != (h, w):
        raise InputError(f"camera frame ({fmt}, {w}x{h}) could not be decoded")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def encode_jpeg(rgb: np.ndarray, quality: int = 80) -> bytes:
    from signvla._optional import require

    cv2 = require("cv2", purpose="encoding the robot view")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]),
                           [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise SignVLAError("JPEG encoding of the robot view failed")
    return buf.tobytes()


def upright_view(latest_view: np.ndarray) -> np.ndarray:
    """LiveRuntime.latest_view is the LIBERO 180-degree rotation of the render (what policies
    see: the upright view mirrored left-right); people get the upright picture."""
    return np.ascontiguousarray(latest_view[:, ::-1])


# --------------------------------------------------------------------- rate adaptation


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
        self._last_ms = -1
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
        ms = max(int(round(t * 1000)), self._last_ms + 1)  # MediaPipe wants rising timestamps
        self._last_ms = ms
        with self.pipeline.timer.stage("landmarks"):
            hands = self.pipeline.extractor.process(rgb, ms)
        return self.process_landmarks(hands, t)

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


# ------------------------------------------------------------------------------- the app


def _json(obj: Any) -> str:
    from signvla.console import to_json

    return to_json(obj, lenient=True, separators=(",", ":"))


def _hands_json(hands) -> list:
    out = []
    for s in range(2):
        if hands is None or not bool(hands.present[s]):
            out.append(None)
        else:
            out.append(np.round(hands.landmarks[s, :, :2].astype(float), 4).tolist())
    return out


def build_runtime(config: ServeConfig):
    """The real thing: MediaPipe + recognizer + buffer + session, the environment and the
    policy, wired by :class:`signvla.app.runtime.LiveRuntime`, control thread started."""
    from signvla.app.runtime import InstructionSlot, LiveRuntime, RobotController, RuntimeConfig
    from signvla.policy.registry import make_policy
    from signvla.sim.tabletop import SimConfig, make_env
    from signvla.stream.cli import build_pipeline

    try:
        pipeline = build_pipeline(config.checkpoint, config.suite, config.preset, config.confirm,
                                  aspect=640 / 480)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    adapter = RateAdapter(pipeline, config.grid_fps, config.max_gap_s)
    try:
        policy = make_policy(config.policy)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    needs_images = bool(getattr(policy.metadata, "needs_images", True))
    env = make_env(config.suite, config.task, SimConfig(render=needs_images))
    rcfg = RuntimeConfig(view_size=config.view_size)
    controller = RobotController(env, policy, InstructionSlot(), rcfg)
    render_every = max(1, int(round(rcfg.control_hz / config.view_fps)))
    rt = LiveRuntime(adapter, controller, render_every=render_every)
    rt.start_control(config.init_state)
    return rt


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
        self.worker.shutdown(wait=True, cancel_futures=True)
        rt = self.runtime
        self.runtime = None
        if rt is None:
            return None
        result = rt.close()
        with contextlib.suppress(Exception):
            rt.controller.env.close()
        with contextlib.suppress(Exception):
            rt.pipeline.extractor.close()
        return result.to_dict()

    # -- descriptions
    def task_info(self) -> dict:
        info_: dict[str, Any] = {"suite": self.config.suite, "task": self.config.task}
        try:
            from signvla.sim.suites import get_sim_task

            spec = get_sim_task(self.config.suite, self.config.task).spec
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
                "synthetic_note": "the embedded recognizer is trained on a synthetic signer"}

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
                "instruction": st.instruction, "stopped": st.stopped}

    # -- the sign side (always on the worker thread)
    def _clock(self, client_ms: float) -> float:
        """Client capture time -> sign-side time: the client's own spacing, monotonic."""
        if self._client_origin is None:
            self._client_origin = (client_ms, self.last_t + 0.1 if self.last_t else 0.0)
        c0, s0 = self._client_origin
        t = s0 + (client_ms - c0) / 1000.0
        if not np.isfinite(t) or t <= self.last_t:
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
        rt.pipeline.reset()
        if rt.pipeline.session is not None:
            rt.pipeline.session.reset()

    def process_frame(self, seq: int, client_ms: float, data: bytes) -> dict:
        rt = self.runtime
        if rt is None:
            raise InputError(self.load_error or "the runtime is still starting; try again shortly")
        rgb = decode_frame(data, self.config.max_frame_side)
        h, w = rgb.shape[:2]
        rt.pipeline.streamer.set_aspect(w / h)
        t = self._clock(client_ms)
        t0 = time.perf_counter()
        out = rt.process(rgb, t)
        ms = (time.perf_counter() - t0) * 1000.0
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
                "hands": _hands_json(out.hands), "top": top, "commit": commit,
                "events": [event_to_dict(e) for e in out.events],
                "state": self.session_state(), "ms": round(ms, 1)}

    def _now(self) -> float:
        """Sign-side time for a button press: never before what the session has seen."""
        rt = self.runtime
        grid = getattr(rt.pipeline, "last_time", 0.0) if rt is not None else 0.0
        return max(self.last_t, float(grid), 0.0)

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
        old.close()
        new = LiveRuntime(old.pipeline, old.controller, render_every=old.render_every)
        new.slot.stop(self._now())
        new.start_control(self.config.init_state)
        self.runtime = new
        return {"type": "state", "events": [{"event": "SceneReset", "t": self._now()}],
                "state": self.session_state()}


# ------------------------------------------------------------------------- the server


def _query_token(path: str) -> str | None:
    q = parse_qs(urlsplit(path).query)
    v = q.get("token")
    return v[0] if v else None


def _cookie_token(headers) -> str | None:
    raw = headers.get("Cookie")
    if not raw:
        return None
    for part in raw.split(";"):
        k, _, v = part.strip().partition("=")
        if k == COOKIE:
            return v
    return None


def _bearer(headers) -> str | None:
    raw = headers.get("Authorization") or ""
    return raw[7:].strip() if raw.lower().startswith("bearer ") else None


class WebServer:
    """The asyncio side: HTTP for the page, WebSocket for the stream."""

    def __init__(self, app: WebApp) -> None:
        self.app = app
        self.config = app.config
        self._static: dict[str, tuple[bytes, str]] = {}
        base = resources.files("signvla") / "app" / "static"
        for path, (name, ctype) in STATIC_FILES.items():
            self._static[path] = ((base / name).read_bytes(), ctype)
        self.server = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.port: int | None = None

    # -- HTTP
    def _response(self, connection, status: int, body: bytes, ctype: str, extra=None):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        resp = connection.respond(status, "")
        # websockets' Headers is a multi-dict (assignment appends): build the set afresh.
        fields = {k: v for k, v in resp.headers.raw_items()
                  if k.lower() not in ("content-type", "content-length")}
        fields.update({"Content-Type": ctype, "Content-Length": str(len(body)),
                       **SECURITY_HEADERS, **(extra or {})})
        return Response(resp.status_code, resp.reason_phrase, Headers(list(fields.items())), body)

    def _authorised_http(self, request) -> tuple[bool, str | None]:
        """(ok, token from the query) for an HTTP request."""
        q = _query_token(request.path)
        if not self.config.token_required:
            return True, None
        for tok in (q, _cookie_token(request.headers), _bearer(request.headers)):
            if tokens_equal(tok, self.config.token):
                return True, q
        return False, None

    def _origin_ok(self, request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return True  # not a browser (or a same-origin browser that sends none)
        host = request.headers.get("Host", "")
        o = urlsplit(origin)
        return o.scheme in ("http", "https") and o.netloc.lower() == host.lower()

    def process_request(self, connection, request):
        path = urlsplit(request.path).path
        if path == "/ws":
            if not self._origin_ok(request):
                return self._response(connection, 403, b"foreign Origin refused\n",
                                      "text/plain; charset=utf-8")
            return None  # WebSocket handshake; the token is checked in the handler
        ok, q = self._authorised_http(request)
        if not ok:
            body = (b"401: this SignVLA server needs its token. Open the page as "
                    b"http://HOST:PORT/?token=YOUR_TOKEN\n")
            return self._response(connection, 401, body, "text/plain; charset=utf-8",
                                  {"WWW-Authenticate": 'Bearer realm="signvla"'})
        extra = {}
        if q is not None and self.config.token_required:
            extra["Set-Cookie"] = f"{COOKIE}={q}; HttpOnly; SameSite=Strict; Path=/"
        if path == "/health":
            body = _json({"ok": True, "ready": self.app.runtime is not None,
                          "error": self.app.load_error,
                          "connected": self.app.active is not None}).encode()
            return self._response(connection, 200, body, "application/json", extra)
        if path == "/favicon.ico":
            return self._response(connection, 204, b"", "image/x-icon", extra)
        if path in self._static:
            body, ctype = self._static[path]
            return self._response(connection, 200, body, ctype, extra)
        return self._response(connection, 404, f"404: no such page {path!r}\n".encode(),
                              "text/plain; charset=utf-8")

    # -- WebSocket
    async def _send(self, ws, obj) -> None:
        # A closed connection is noticed by the reader; a failed send is not an error here.
        with contextlib.suppress(Exception):
            await ws.send(obj if isinstance(obj, (bytes, bytearray)) else _json(obj))

    async def _authenticate(self, ws) -> bool:
        req = ws.request
        if not self.config.token_required:
            return True
        for tok in (_query_token(req.path), _cookie_token(req.headers), _bearer(req.headers)):
            if tokens_equal(tok, self.config.token):
                return True
        # Otherwise the first message must be {"type": "hello", "token": ...} within 10 s.
        try:
            msg = await asyncio.wait_for(ws.recv(), timeout=10)
        except (asyncio.TimeoutError, Exception):
            return False
        if isinstance(msg, str) and len(msg) <= self.config.max_text_bytes:
            try:
                d = json.loads(msg)
            except ValueError:
                d = None
            if isinstance(d, dict) and d.get("type") == "hello" and tokens_equal(
                    str(d.get("token") or ""), self.config.token):
                return True
        return False

    async def handler(self, ws) -> None:
        app = self.app
        loop = asyncio.get_running_loop()
        if not await self._authenticate(ws):
            await self._send(ws, {"type": "error", "error": "missing or wrong token",
                                  "fatal": True})
            await ws.close(1008, "token required")
            return
        if app.active is not None:
            await self._send(ws, {"type": "error", "fatal": True,
                                  "error": "another page is connected to this robot; close it "
                                           "first"})
            await ws.close(1013, "busy")
            return
        app.active = ws
        app.connections += 1
        tasks: list[asyncio.Task] = []
        try:
            if not app.ready.is_set():
                await self._send(ws, app.welcome())  # ready: false -> the page says "starting"
                await loop.run_in_executor(None, app.ready.wait)
            await loop.run_in_executor(app.worker, app.new_session)
            await self._send(ws, app.welcome())
            queue: asyncio.Queue = asyncio.Queue(maxsize=max(4, 2 * self.config.max_in_flight))
            tasks = [asyncio.create_task(self._frames(ws, queue)),
                     asyncio.create_task(self._robot_view(ws))]
            async for msg in ws:
                await self._dispatch(ws, msg, queue)
        except Exception:
            pass  # a dropped connection ends the loop like a close does
        finally:
            for t in tasks:
                t.cancel()
            app.active = None
            if app.runtime is not None:  # dead man's rule: no page, no motion
                try:
                    await loop.run_in_executor(None, app.stop)
                    await loop.run_in_executor(app.worker, app.stop_session)
                except Exception:
                    pass

    async def _error(self, ws, text: str, **kw) -> None:
        self.app.stats["errors"] += 1
        await self._send(ws, {"type": "error", "error": text, **kw})

    async def _dispatch(self, ws, msg, queue: asyncio.Queue) -> None:
        app = self.app
        cfg = self.config
        loop = asyncio.get_running_loop()
        if isinstance(msg, (bytes, bytearray)):
            if len(msg) < FRAME_HEADER.size or msg[0] != FRAME_IN:
                await self._error(ws, f"binary message must start with the {FRAME_HEADER.size}-"
                                      f"byte frame header (kind 0x01); got {len(msg)} bytes")
                return
            kind, seq, cms = FRAME_HEADER.unpack_from(msg, 0)
            body = bytes(msg[FRAME_HEADER.size:])
            if len(body) > cfg.max_frame_bytes:
                await self._error(ws, f"camera frame {seq} is {len(body)} bytes; the limit is "
                                      f"{cfg.max_frame_bytes}", seq=seq)
                return
            if queue.full():
                await self._error(ws, f"frame {seq} dropped: the server is busy", seq=seq,
                                  dropped=True)
                return
            await queue.put((seq, cms, body))
            return
        if len(msg) > cfg.max_text_bytes:
            await self._error(ws, f"control message is {len(msg)} characters; the limit is "
                                  f"{cfg.max_text_bytes}")
            return
        try:
            d = json.loads(msg)
        except ValueError as exc:
            await self._error(ws, f"control message is not JSON: {exc}")
            return
        if not isinstance(d, dict) or not isinstance(d.get("type"), str):
            await self._error(ws, 'control message must be a JSON object with a "type"')
            return
        kind = d["type"]
        try:
            if kind == "stop":
                # Straight to the slot, ahead of queued frames: the next control step holds.
                r = await loop.run_in_executor(None, app.stop)
                # Frames captured before STOP must not confirm anything after it: drop them.
                while not queue.empty():
                    seq, _, _ = queue.get_nowait()
                    await self._send(ws, {"type": "error", "error": f"frame {seq} dropped: STOP",
                                          "seq": seq, "dropped": True})
                out = await loop.run_in_executor(app.worker, app.stop_session)
                out["stop"] = r
                await self._send(ws, out)
                await self._send(ws, app.robot_state())
            elif kind in ("yes", "no"):
                out = await loop.run_in_executor(app.worker, app.feed_gloss, kind.upper())
                await self._send(ws, out)
            elif kind == "gloss":
                g = d.get("gloss")
                if not isinstance(g, str) or not g.strip() or len(g) > 32:
                    raise InputError(f'"gloss" must be a gloss name, got {g!r}')
                if g.strip().upper() == "STOP":
                    await self._dispatch(ws, '{"type":"stop"}', queue)
                    return
                out = await loop.run_in_executor(app.worker, app.feed_gloss, g)
                await self._send(ws, out)
            elif kind == "reset":
                out = await loop.run_in_executor(app.worker, app.reset_scene)
                await self._send(ws, out)
            elif kind == "hello":
                await self._send(ws, app.welcome())
            elif kind == "ping":
                await self._send(ws, {"type": "pong", "t": d.get("t")})
            else:
                await self._error(ws, f"unknown message type {kind!r}; choose one of: hello, "
                                      f"yes, no, stop, gloss, reset, ping")
        except InputError as exc:
            await self._error(ws, str(exc))
        except Exception as exc:  # a bug must not take the server down; say what happened
            await self._error(ws, f"{kind} failed: {type(exc).__name__}: {exc}")

    async def _frames(self, ws, queue: asyncio.Queue) -> None:
        app = self.app
        loop = asyncio.get_running_loop()
        while True:
            seq, cms, body = await queue.get()
            try:
                out = await loop.run_in_executor(app.worker, app.process_frame, seq, cms, body)
            except InputError as exc:
                app.frames_bad += 1
                await self._error(ws, f"frame {seq}: {exc}", seq=seq)
                continue
            except Exception as exc:
                app.frames_bad += 1
                await self._error(ws, f"frame {seq} failed: {type(exc).__name__}: {exc}", seq=seq)
                continue
            await self._send(ws, out)

    async def _robot_view(self, ws) -> None:
        """Robot status at >= 4 Hz; the camera JPEG at ``view_fps`` when a new render exists."""
        app = self.app
        loop = asyncio.get_running_loop()
        period = min(0.25, 1.0 / self.config.view_fps)
        next_view = 0.0
        last = None
        while True:
            rt = app.runtime
            await self._send(ws, app.robot_state())
            view = rt.latest_view if rt is not None else None
            now = time.monotonic()
            if view is not None and view is not last and now >= next_view:
                last = view
                next_view = now + 1.0 / self.config.view_fps
                try:
                    jpg = await loop.run_in_executor(
                        None, lambda v=view: encode_jpeg(upright_view(v), self.config.jpeg_quality))
                    await self._send(ws, bytes([VIEW_OUT]) + jpg)
                except Exception as exc:
                    await self._error(ws, f"robot view: {exc}")
            await asyncio.sleep(period)

    # -- running
    async def start(self) -> None:
        from signvla._optional import require

        require("websockets", extra="web", purpose="signvla serve")
        from websockets.asyncio.server import serve

        self.loop = asyncio.get_running_loop()
        # The hard cap closes the connection (1009); below it our own limits answer errors.
        hard = max(self.config.max_frame_bytes, self.config.max_text_bytes) + 64 * 1024
        self.server = await serve(self.handler, self.config.host, self.config.port,
                                  process_request=self.process_request, max_size=hard,
                                  max_queue=16, ping_interval=20, ping_timeout=20)
        self.port = self.server.sockets[0].getsockname()[1]

    async def stop(self) -> None:
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()


class ServerHandle:
    """A running server on its own thread (for tests and embedding): ``url``, ``stop()``."""

    def __init__(self, config: ServeConfig, runtime_factory=None, load: bool = True) -> None:
        self.app = WebApp(config, runtime_factory)
        self.web = WebServer(self.app)
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=self._run, name="signvla-web", daemon=True)
        self._thread.start()
        self._started.wait(30)
        if self._error is not None:
            raise self._error
        if load:
            threading.Thread(target=self.app.load, name="signvla-load", daemon=True).start()

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self.web.start())
        except BaseException as exc:
            self._error = exc
            self._started.set()
            return
        self._started.set()
        loop.run_forever()
        loop.run_until_complete(self.web.stop())
        loop.close()

    @property
    def port(self) -> int:
        return int(self.web.port)

    @property
    def url(self) -> str:
        host = self.app.config.host
        host = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
        return f"http://{host}:{self.port}/"

    def stop(self) -> dict | None:
        if self._loop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self.app.ready.wait(120)
        return self.app.close()


# ---------------------------------------------------------------------------------- CLI


def add_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1",
                   help="bind address (default 127.0.0.1; anything else needs --token)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 = any)")
    p.add_argument("--token", default=None,
                   help=f"shared secret every connection must present (>= {MIN_TOKEN_LEN} "
                        f"characters; default: ${TOKEN_ENV}); open the page as /?token=T")
    p.add_argument("--suite", default="object", help="simulation suite (default object)")
    p.add_argument("--task", type=int, default=6,
                   help="task of the suite whose scene is on the table (default 6: the butter)")
    p.add_argument("--init-state", type=int, default=0, help="fixed init state of the task")
    p.add_argument("--policy", default="scripted", help="any policy name (default scripted)")
    p.add_argument("--checkpoint", default="signs",
                   help="recognizer checkpoint path or embedded name (default signs, the live model)")
    p.add_argument("--preset", default="live",
                   help="stability buffer preset (default live: the paper's + no double commits)")
    p.add_argument("--confirm", choices=("yes", "none"), default="yes",
                   help="'yes': commands wait for YES; 'none': execute at once")
    p.add_argument("--view-fps", type=float, default=4.0,
                   help="robot camera frames per second sent to the page (default 4)")
    p.add_argument("--view-size", type=int, default=224, help="robot camera size (default 224)")
    p.add_argument("--max-in-flight", type=int, default=3,
                   help="camera frames the page may have unanswered before it drops (default 3)")


def config_from_args(args: argparse.Namespace) -> ServeConfig:
    token = args.token if args.token is not None else (os.environ.get(TOKEN_ENV) or None)
    try:
        return ServeConfig(host=args.host, port=args.port, token=token, suite=args.suite,
                           task=args.task, init_state=args.init_state, policy=args.policy,
                           checkpoint=args.checkpoint, preset=args.preset, confirm=args.confirm,
                           view_fps=args.view_fps, view_size=args.view_size,
                           max_in_flight=args.max_in_flight)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def cmd_serve(args: argparse.Namespace) -> dict:
    config = config_from_args(args)
    from signvla._optional import require

    require("websockets", extra="web", purpose="signvla serve")
    app = WebApp(config)
    web = WebServer(app)

    async def main() -> None:
        # Ctrl-C / SIGTERM end the server through this event, on the loop, so shutdown takes
        # one ordered path (close the listener and the pages, then the runtime) instead of
        # depending on where a KeyboardInterrupt lands.
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, stop.set)
        await web.start()
        shown = "127.0.0.1" if config.host in ("0.0.0.0", "::") else config.host
        url = f"http://{shown}:{web.port}/" + (f"?token={config.token}" if config.token else "")
        info(f"SignVLA web app on {url}  (suite {config.suite}, task {config.task}, policy "
             f"{config.policy}; Ctrl-C stops)")
        if not is_loopback(config.host):
            warn(f"listening on {config.host}: anyone who can reach this port and has the token "
                 f"can drive the robot")
        threading.Thread(target=app.load, name="signvla-load", daemon=True).start()
        await stop.wait()
        info("stopping")
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(web.stop(), 10)

    t0 = time.monotonic()
    try:
        asyncio.run(main())
    except KeyboardInterrupt:  # where the loop could not take the signal itself
        info("stopping")
    except OSError as exc:
        raise SignVLAError(f"cannot listen on {config.host}:{config.port}: {exc}") from None
    app.ready.wait(60)
    result = app.close() or {}
    return {"ok": app.load_error is None, "host": config.host, "port": web.port,
            "uptime_s": round(time.monotonic() - t0, 1), "connections": app.connections,
            "frames": app.stats["frames"], "stops": app.stats["stops"],
            "error": app.load_error, "run": result}


__all__ = ["RateAdapter", "ServeConfig", "ServerHandle", "WebApp", "WebServer", "add_serve_args",
           "build_runtime", "cmd_serve", "decode_frame", "image_size", "is_loopback",
           "tokens_equal"]
