"""The web app's asyncio side: plain HTTP for the page, a WebSocket at ``/ws`` for the stream.

One port serves both, through the ``websockets`` package's ``process_request`` hook. The
server moves messages between the page and :class:`signvla.app.web.state.WebApp`; the rules
for who may connect are in :mod:`signvla.app.web.auth`, the wire format in
:mod:`signvla.app.web.protocol`. One controlling page at a time; when it disconnects the robot
is stopped (dead man's rule). A bad message gets an ``error`` reply and the server lives.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from importlib import resources
from urllib.parse import urlsplit

from signvla.app.web.auth import (
    presents_token,
    query_token,
    same_origin,
    token_cookie,
    tokens_equal,
)
from signvla.app.web.config import ServeConfig
from signvla.app.web.protocol import (
    encode_jpeg,
    message_json,
    parse_control,
    parse_frame,
    upright_view,
    view_message,
)
from signvla.app.web.state import WebApp
from signvla.errors import InputError

STATIC_FILES = {  # URL path -> (file in signvla/app/static, content type)
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
# a page that froze or lost the network is noticed within PING_INTERVAL_S + PING_TIMEOUT_S and
# the robot stopped (the browser answers pings below JavaScript, so a busy page still does);
# at 20 + 20 s a frozen page's robot went on for ~48 s and finished its task
PING_INTERVAL_S = 2.0
PING_TIMEOUT_S = 4.0
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def host_allowed(headers, config) -> bool:
    """Without a token, only requests addressed to this machine by a loopback name (or the
    --host it was told) are answered: a web page that rebinds its own name to 127.0.0.1
    (DNS rebinding) is same-origin with itself and would otherwise drive the robot."""
    if config.token_required:
        return True  # such a page has no token
    host = (headers.get("Host") or "").strip().lower()
    name = host[1:host.index("]")] if host.startswith("[") and "]" in host else \
        host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return name in (*LOOPBACK_NAMES, str(config.host).lower())

SECURITY_HEADERS = {
    "Content-Security-Policy": ("default-src 'self'; img-src 'self' blob: data:; "
                                "media-src 'self' blob: mediastream:; connect-src 'self' ws: wss:; "
                                "style-src 'self'; script-src 'self'; frame-ancestors 'none'"),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-store",
}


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
        self._background: set[asyncio.Task] = set()  # replies still being worked on (reset)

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
        q = query_token(request.path)
        if not self.config.token_required:
            return True, None
        if presents_token(request.path, request.headers, self.config.token):
            return True, q
        return False, None

    def process_request(self, connection, request):
        path = urlsplit(request.path).path
        method = getattr(request, "method", "GET") or "GET"
        if method != "GET":  # the page, /health and the WebSocket are read-only GETs
            return self._response(connection, 405, f"405: {method} is not served here; this "
                                  f"server answers GET only\n".encode(),
                                  "text/plain; charset=utf-8", {"Allow": "GET"})
        if not host_allowed(request.headers, self.config):
            return self._response(connection, 403, b"this server answers only to its own "
                                  b"address (localhost / 127.0.0.1)\n", "text/plain; charset=utf-8")
        if path == "/ws":
            if not same_origin(request.headers):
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
        if q is not None and self.config.token_required and tokens_equal(q, self.config.token):
            extra["Set-Cookie"] = token_cookie(self.config.token)  # never a value the URL chose
        if path == "/health":
            body = message_json({"ok": True, "ready": self.app.runtime is not None,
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
            await ws.send(obj if isinstance(obj, (bytes, bytearray)) else message_json(obj))

    async def _authenticate(self, ws) -> bool:
        req = ws.request
        if not self.config.token_required:
            return True
        if presents_token(req.path, req.headers, self.config.token):
            return True
        if query_token(req.path) is not None:
            return False  # a wrong ?token= is refused at once, not after the hello wait
        # Otherwise the first message must be {"type": "hello", "token": ...} within 10 s.
        try:
            msg = await asyncio.wait_for(ws.recv(), timeout=10)
        except (asyncio.TimeoutError, Exception):
            return False
        if isinstance(msg, str):
            try:
                d = parse_control(msg, self.config.max_text_bytes)
            except InputError:
                return False
            if d["type"] == "hello" and tokens_equal(str(d.get("token") or ""),
                                                     self.config.token):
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
                # A page that leaves while the runtime loads gives its slot back at once (it
                # was held until the load ended, and the next page was told "busy").
                gone = asyncio.ensure_future(ws.wait_closed())
                try:
                    while not app.ready.is_set() and not gone.done():
                        await asyncio.wait({gone}, timeout=0.1)
                finally:
                    gone.cancel()
                if not app.ready.is_set():
                    return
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
            try:
                seq, cms, body = parse_frame(msg)
            except InputError as exc:
                await self._error(ws, str(exc))
                return
            if len(body) > cfg.max_frame_bytes:
                await self._error(ws, f"camera frame {seq} is {len(body)} bytes; the limit is "
                                      f"{cfg.max_frame_bytes}", seq=seq)
                return
            if queue.full():
                await self._error(ws, f"frame {seq} dropped: the server is busy", seq=seq,
                                  dropped=True)
                return
            await queue.put((seq, cms, body, app.generation))
            return
        try:
            d = parse_control(msg, cfg.max_text_bytes)
        except InputError as exc:
            await self._error(ws, str(exc))
            return
        kind = d["type"]
        try:
            if kind == "stop":
                # Straight to the slot, ahead of queued frames: the next control step holds.
                r = await loop.run_in_executor(None, app.stop)
                # Frames captured before STOP must not confirm anything after it: drop them,
                # those queued here and those already past MediaPipe (their generation is old).
                app.generation += 1
                while not queue.empty():
                    seq, _, _, _ = queue.get_nowait()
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
                # Seconds of MuJoCo work on the sign-side thread: answered from a task, so a
                # STOP right behind it is read and applied at once, not after the reset.
                task = asyncio.create_task(self._reset(ws))
                self._background.add(task)
                task.add_done_callback(self._background.discard)
            elif kind == "hand":
                out = await loop.run_in_executor(app.worker, app.set_left_handed, d.get("left"))
                await self._send(ws, out)
            elif kind == "hello":
                await self._send(ws, app.welcome())
            elif kind == "ping":
                t = d.get("t")  # echoed for the page's round-trip time: only a real number
                ok = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                await self._send(ws, {"type": "pong", "t": t if ok else None})
            else:
                await self._error(ws, f"unknown message type {kind!r}; choose one of: hello, "
                                      f"yes, no, stop, gloss, reset, hand, ping")
        except InputError as exc:  # "about": the page shows it next to what caused it
            await self._error(ws, str(exc), about=kind)
        except Exception as exc:  # a bug must not take the server down; say what happened
            await self._error(ws, f"{kind} failed: {type(exc).__name__}: {exc}", about=kind)

    async def _reset(self, ws) -> None:
        loop = asyncio.get_running_loop()
        try:
            out = await loop.run_in_executor(self.app.worker, self.app.reset_scene)
            await self._send(ws, out)
        except InputError as exc:
            await self._error(ws, str(exc), about="reset")
        except Exception as exc:
            await self._error(ws, f"reset failed: {type(exc).__name__}: {exc}", about="reset")

    async def _frames(self, ws, queue: asyncio.Queue) -> None:
        """Frames in order through two stages: decode + MediaPipe on ``app.landmarker``, the
        rest on ``app.worker``, so frame t+1's landmarks overlap frame t's features, model and
        session (``--sequential``: both on the worker, one frame after the other)."""
        app = self.app
        loop = asyncio.get_running_loop()
        extracted: asyncio.Queue = asyncio.Queue(maxsize=2)  # stage 1 -> 2, in frame order

        async def stage1() -> None:
            while True:
                seq, cms, body, gen = await queue.get()
                fut = loop.run_in_executor(app.landmarker, app.extract_frame, seq, cms, body)
                await extracted.put((seq, gen, fut))

        feeder = asyncio.create_task(stage1()) if self.config.pipelined else None
        try:
            await self._consume(ws, queue, extracted)
        finally:
            if feeder is not None:
                feeder.cancel()

    async def _consume(self, ws, queue: asyncio.Queue, extracted: asyncio.Queue) -> None:
        app = self.app
        loop = asyncio.get_running_loop()
        while True:
            if self.config.pipelined:
                seq, gen, fut = await extracted.get()
            else:
                seq, cms, body, gen = await queue.get()
                fut = None
            try:
                if fut is None:
                    out = await loop.run_in_executor(app.worker, app.process_frame, seq, cms, body)
                else:
                    x = await fut
                    if gen != app.generation:  # received before a STOP: never consumed
                        await self._send(ws, {"type": "error", "error": f"frame {seq} dropped: "
                                              "STOP", "seq": seq, "dropped": True})
                        continue
                    out = await loop.run_in_executor(app.worker, app.consume_frame, x)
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
                    await self._send(ws, view_message(jpg))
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
                                  max_queue=16, ping_interval=PING_INTERVAL_S,
                                  ping_timeout=PING_TIMEOUT_S)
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



__all__ = ["SECURITY_HEADERS", "STATIC_FILES", "ServerHandle", "WebServer"]
