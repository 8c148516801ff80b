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
                               {"type": "hand", "left": true}      read a left-handed signer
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
frames in flight and drops the rest); :class:`signvla.stream.rate.RateAdapter` resamples their
landmarks onto the recognizer's 30 Hz frame grid, so a sign signed at normal speed still looks
like one to the model when only 12 frames a second get through.

The package, one module per seam:

* :mod:`.protocol`: the binary frame codec, image header checks, ``decode_frame`` /
  ``encode_jpeg``, JSON messages;
* :mod:`.auth`: the loopback rule, token comparison, query / cookie / bearer tokens, Origin;
* :mod:`.config`: :class:`ServeConfig`;
* :mod:`.state`: :class:`WebApp`, the state all connections share;
* :mod:`.wiring`: :func:`build_runtime`, the real runtime (and the one place that makes the
  policy and the environment);
* :mod:`.server`: :class:`WebServer` (asyncio) and :class:`ServerHandle` (a server on a thread);
* :mod:`.cli`: the ``signvla serve`` command.

The names below are re-exported so ``from signvla.app.web import ServerHandle`` keeps working.
"""

from __future__ import annotations

from signvla.app.web.auth import (
    COOKIE,
    MIN_TOKEN_LEN,
    TOKEN_CHARS,
    TOKEN_ENV,
    is_loopback,
    tokens_equal,
)
from signvla.app.web.cli import add_serve_args, cmd_serve, config_from_args
from signvla.app.web.config import ServeConfig
from signvla.app.web.protocol import (
    FRAME_HEADER,
    FRAME_IN,
    KEYS,
    VIEW_OUT,
    decode_frame,
    encode_jpeg,
    image_size,
    upright_view,
)
from signvla.app.web.server import SECURITY_HEADERS, STATIC_FILES, ServerHandle, WebServer
from signvla.app.web.state import WebApp
from signvla.app.web.wiring import build_runtime
from signvla.stream.rate import RateAdapter  # its home is the sign side; kept importable here

__all__ = ["COOKIE", "FRAME_HEADER", "FRAME_IN", "KEYS", "MIN_TOKEN_LEN", "SECURITY_HEADERS",
           "STATIC_FILES", "TOKEN_CHARS", "TOKEN_ENV", "VIEW_OUT", "RateAdapter", "ServeConfig",
           "ServerHandle", "WebApp", "WebServer", "add_serve_args", "build_runtime", "cmd_serve",
           "config_from_args", "decode_frame", "encode_jpeg", "image_size", "is_loopback",
           "tokens_equal", "upright_view"]
