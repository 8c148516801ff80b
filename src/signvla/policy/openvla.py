"""OpenVLA (and OpenVLA-OFT) over its REST protocol: ``POST /act`` with json-numpy bodies.

Wire facts (PROTOCOLS.md section 3; ``vla-scripts/deploy.py``): the body is JSON with numpy
arrays encoded json-numpy style; OpenVLA reads ``{"image", "instruction", "unnorm_key"?}`` and
replies the bare encoded (7,) action; OFT reads ``{"full_image", "wrist_image", "state",
"instruction"}`` and replies a list of (7,) arrays (an 8-step chunk). A body ``{"encoded": str}``
carries the payload double-encoded and gets a double-encoded reply. Our servers add ``GET
/metadata`` (horizon, privileged keys, whether to send the 8-d ``state`` in plain OpenVLA mode,
which upstream servers ignore) and ``POST /reset``; against upstream (404) the client defaults. On failure upstream replies
the JSON string ``"error"`` with status 200: our client treats that as an error, and our server
answers real HTTP errors (400 malformed, 401 token, 404 path, 413 too large, 422 missing
fields, 500 policy failure) with a JSON ``{"error": ...}`` body, and keeps serving;
``error_style="upstream"`` answers /act failures as upstream does (200, the string ``"error"``)
for clients that expect it. Each connection is bounded (``serving.ServerLimits``): the request
line and headers must arrive within ``header_timeout_s`` of the first byte, an announced body
within ``body_timeout_s`` (a stalled body gets 408 and the connection closed), an idle
keep-alive connection is closed after ``idle_timeout_s``, and connections beyond
``max_connections`` get 503.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import socket
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.policy import codec_jsonnumpy as codec
from signvla.policy import mapping as m
from signvla.policy.base import (
    MALFORMED,
    Observation,
    Policy,
    PolicyError,
    PolicyMetadata,
    check_chunk,
)
from signvla.policy.codec_errors import CodecError
from signvla.policy.remote import RemoteConfig, RemoteServerError, map_observation
from signvla.policy.serving import UNAUTHORIZED, PolicyServerBase

OFT_HORIZON = 8  # OpenVLA-OFT's LIBERO action chunk
ERROR_STYLES = ("http", "upstream")  # ours (HTTP status + {"error"}) / deploy.py's 200 "error"


class OpenvlaClient:
    """``openvla://HOST:PORT`` (``?variant=oft`` for OpenVLA-OFT)."""

    def __init__(self, host: str, port: int, config: RemoteConfig | None = None):
        self.host, self.port = host, int(port)
        self.config = config or RemoteConfig()
        self.url = f"openvla://{host}:{self.port}"
        self.oft = self.config.variant == "oft"
        self._conn: http.client.HTTPConnection | None = None
        self._server_meta: dict[str, Any] | None = None

    def _request(self, method: str, path: str, body: bytes | None = None) -> tuple[int, bytes]:
        headers = {"Content-Type": "application/json"} if body is not None else {}
        if self.config.token:
            headers["Authorization"] = f"Bearer {self.config.token}"
        for attempt in (0, 1):  # one silent retry on a stale keep-alive connection
            if self._conn is None:
                self._conn = http.client.HTTPConnection(self.host, self.port,
                                                        timeout=self.config.timeout_s)
            try:
                self._conn.request(method, path, body=body, headers=headers)
                r = self._conn.getresponse()
                data = r.read(self.config.max_message_bytes + 1)
                if len(data) > self.config.max_message_bytes:
                    self.close()
                    raise PolicyError(f"{self.url}: reply exceeds {self.config.max_message_bytes} bytes")
                if r.getheader("Connection", "").lower() == "close":
                    self.close()
                return r.status, data
            except (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError) as exc:
                self.close()
                if attempt:
                    raise PolicyError(f"{self.url}: connection lost ({exc})") from exc
            except TimeoutError as exc:
                self.close()
                raise PolicyError(f"{self.url}: no reply to {method} {path} within "
                                  f"{self.config.timeout_s:g}s") from exc
            except OSError as exc:
                self.close()
                raise PolicyError(f"{self.url}: {method} {path} failed: {exc}") from exc
        raise AssertionError("unreachable")

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def server_metadata(self) -> dict[str, Any]:
        """Our servers' ``GET /metadata`` (an extension; upstream answers 404 -> {})."""
        if self._server_meta is None:
            try:
                status, data = self._request("GET", "/metadata")
                meta = json.loads(data) if status == 200 else {}
                self._server_meta = meta if isinstance(meta, dict) else {}
            except (PolicyError, ValueError):
                return {}
        return self._server_meta

    @property
    def metadata(self) -> PolicyMetadata:
        meta = self.server_metadata()
        h = OFT_HORIZON if self.oft else 1
        horizon = int(meta.get("action_horizon", h))
        return PolicyMetadata(
            name=self.url, action_horizon=horizon,
            needs_images=bool(meta.get("needs_images", True)),
            privileged_keys=tuple(meta.get("privileged_keys", ()) or ()),
            extra={"protocol": "openvla", "variant": self.config.variant,
                   "replan_steps": self.config.replan_steps or int(meta.get("replan_steps")
                                                                   or horizon),
                   "prompt_template": m.openvla_prompt("{instruction}")})

    def reset(self) -> None:
        if self.server_metadata().get("reset"):
            status, data = self._request("POST", "/reset", b"{}")
            if status != 200:
                raise RemoteServerError(f"{self.url}: /reset answered HTTP {status}: {data[:200]!r}")

    def build_body(self, obs: Observation, instruction: str) -> dict[str, Any]:
        meta = self.server_metadata()
        body = m.libero_to_openvla(obs, instruction, oft=self.oft, resize=self.config.resize,
                                   unnorm_key=self.config.unnorm_key,
                                   images=bool(meta.get("needs_images", True)))
        if meta.get("wants_state") and "state" not in body:
            # our servers serve policies that need proprioception; upstream OpenVLA ignores it
            body["state"] = m.libero_state8(obs)
        priv = list(meta.get("privileged_keys") or ())
        if priv:
            body["privileged"] = m.privileged_values(obs, priv)
        return body

    def act_raw(self, body: dict[str, Any]) -> Any:
        """POST /act; returns the decoded reply (array or list of arrays)."""
        status, data = self._request("POST", "/act", codec.dumps(body).encode())
        try:
            reply = codec.loads(data, max_bytes=self.config.max_message_bytes)
        except CodecError as exc:
            raise PolicyError(f"{self.url}: HTTP {status} with an undecodable body: {exc}") from exc
        if status != 200:
            msg = reply.get("error", reply.get("detail")) if isinstance(reply, dict) else reply
            raise RemoteServerError(f"{self.url}: /act answered HTTP {status}: {msg}")
        if isinstance(reply, str):
            if reply == "error":
                raise RemoteServerError(f"{self.url}: /act replied \"error\" (the OpenVLA server "
                                        "failed on this request; see its log)")
            reply = codec.loads(reply)  # a double-encoded reply
        return reply

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        body = map_observation(self.url, self.build_body, obs, instruction)
        reply = self.act_raw(body)
        try:
            chunk = m.openvla_to_libero_actions(reply)
        except InputError as exc:
            raise PolicyError(f"{self.url}: {exc}") from exc
        except MALFORMED as exc:
            raise PolicyError(f"{self.url}: an action reply that is not actions "
                              f"({type(exc).__name__}: {exc})") from None
        return check_chunk(chunk, self.url)


class _DeadlineReader:
    """The connection's buffered reader, but every read must finish by ``deadline``
    (``time.monotonic()``): per-recv socket timeouts alone let a client that trickles one byte
    at a time hold a connection forever. Raises ``TimeoutError`` past the deadline."""

    def __init__(self, raw, sock: socket.socket, deadline: float):
        self.raw, self.sock, self.deadline = raw, sock, deadline

    def _arm(self) -> None:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("request not received in time")
        self.sock.settimeout(left)

    def readline(self, limit: int = -1) -> bytes:
        out = bytearray()
        while limit < 0 or len(out) < limit:
            self._arm()
            buf = self.raw.peek(1)
            if not buf:
                break
            want = len(buf) if limit < 0 else min(len(buf), limit - len(out))
            nl = buf.find(b"\n", 0, want)
            out += self.raw.read(nl + 1 if nl >= 0 else want)
            if nl >= 0:
                break
        return bytes(out)

    def close(self) -> None:
        """The server closes its reader when the connection ends (socketserver.finish)."""
        self.raw.close()

    def read(self, n: int) -> bytes:
        out = bytearray()
        while len(out) < n:
            self._arm()
            chunk = self.raw.read1(n - len(out))
            if not chunk:
                break
            out += chunk
        return bytes(out)


class _Handler(BaseHTTPRequestHandler):
    server_version = "SignVLA-OpenVLA/1"
    protocol_version = "HTTP/1.1"
    owner: OpenvlaServer  # set on the subclass made per server

    def log_message(self, format: str, *args: Any) -> None:  # quiet; errors are counted
        pass

    def setup(self) -> None:
        super().setup()
        # headers and body go out in two writes: without TCP_NODELAY, Nagle + delayed ACK add
        # ~40 ms to every keep-alive reply on loopback (measured in bench_protocols.py)
        self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buffered = self.rfile

    def handle_one_request(self) -> None:
        """Wait (idle timeout) for a request's first byte, then give the request line and
        headers until the header deadline; ``do_POST`` moves the deadline for the body."""
        lim = self.owner.limits
        self.rfile = self._buffered
        try:
            self.connection.settimeout(lim.idle_timeout_s)
            if not self._buffered.peek(1):
                self.close_connection = True
                return
        except OSError:  # (TimeoutError is one) idle too long, or reset
            self.close_connection = True
            return
        self.rfile = _DeadlineReader(self._buffered, self.connection,
                                     time.monotonic() + lim.header_timeout_s)
        super().handle_one_request()

    def _read_body(self, length: int) -> bytes | None:
        """The announced body, or None after answering 408 (stalled) / closing (truncated)."""
        self.rfile.deadline = time.monotonic() + self.owner.limits.body_timeout_s
        try:
            raw: bytes | None = self.rfile.read(length)
        except OSError:  # TimeoutError included
            raw = None
        if raw is None or len(raw) < length:
            self.close_connection = True
            if raw is None:
                self.owner.timeouts += 1
                self._error(HTTPStatus.REQUEST_TIMEOUT,
                            f"body of {length} bytes not received within "
                            f"{self.owner.limits.body_timeout_s:g}s")
            return None
        return raw

    def _reply(self, status: int, payload: Any, *, raw: str | None = None,
               headers: dict[str, str] | None = None) -> None:
        body = (raw if raw is not None else codec.dumps(payload)).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
        """http.server's own refusals (a bad request line, headers too long, an unknown
        method) as JSON like every other reply here, not its HTML page."""
        self.owner.errors += 1
        self.close_connection = True
        text = message or HTTPStatus(code).phrase
        with contextlib.suppress(OSError):
            self._reply(code, {"error": text})

    def _not_allowed(self) -> None:
        self.owner.requests += 1
        self.owner.errors += 1
        self._discard_body()
        with contextlib.suppress(OSError):
            self._reply(HTTPStatus.METHOD_NOT_ALLOWED,
                        {"error": f"{self.command} is not served; GET /healthz, GET /metadata, "
                                  f"POST /act, POST /reset"}, headers={"Allow": "GET, POST"})

    do_PUT = do_DELETE = do_PATCH = do_HEAD = do_OPTIONS = _not_allowed

    def _error(self, status: int, msg: str) -> None:
        self.owner.errors += 1
        if (self.owner.error_style == "upstream" and self.path == "/act"
                and status in (400, 422, 500)):
            self._reply(200, None, raw='"error"')  # deploy.py's reply to any failure
            return
        try:
            self._reply(status, {"error": msg})
        except OSError:  # the peer is gone (e.g. after a stalled body)
            self.close_connection = True

    def _authorized(self) -> bool:
        if self.owner.api_token is None:
            return True
        auth = self.headers.get("Authorization", "")
        token = auth.split(" ", 1)[1] if " " in auth else None
        if self.owner.token_ok(token):
            return True
        self._error(HTTPStatus.UNAUTHORIZED, UNAUTHORIZED)
        return False

    def do_GET(self) -> None:
        self.owner.requests += 1
        if self.path == "/healthz":
            self._reply(200, None, raw='"OK"')
        elif self.path == "/metadata":
            if self._authorized():
                self._reply(200, self.owner.metadata_json())
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such path {self.path!r}; POST /act")

    def do_POST(self) -> None:
        self.owner.requests += 1
        if self.path not in ("/act", "/reset"):
            self._discard_body()
            self._error(HTTPStatus.NOT_FOUND, f"no such path {self.path!r}; POST /act")
            return
        if not self._authorized():
            self._discard_body()
            return
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            self.close_connection = True
            self._error(HTTPStatus.LENGTH_REQUIRED, "a Content-Length header is required")
            return
        if length < 0 or length > self.owner.max_message_bytes:
            self.close_connection = True  # don't read an oversized body; drop the connection
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                        f"body of {length} bytes exceeds the server's limit of "
                        f"{self.owner.max_message_bytes} bytes")
            return
        raw = self._read_body(length)
        if raw is None:
            return
        if self.path == "/reset":
            try:
                self.owner.call_policy("reset")
            except Exception as exc:
                self._error(HTTPStatus.INTERNAL_SERVER_ERROR, self.owner.error_text(exc))
                return
            self._reply(200, {})
            return
        try:
            payload = codec.loads(raw, max_bytes=self.owner.max_message_bytes)
            double = isinstance(payload, dict) and "encoded" in payload
            if double:
                if len(payload) != 1 or not isinstance(payload["encoded"], str):
                    raise InputError("an 'encoded' body must hold only the encoded string")
                payload = codec.loads(payload["encoded"])
            if not isinstance(payload, dict):
                raise InputError(f"body must be a JSON object, got {type(payload).__name__}")
        except (CodecError, InputError) as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
            return
        try:
            obs, instruction = m.openvla_to_libero_obs(payload)
            priv = payload.get("privileged") or {}
            if not isinstance(priv, dict):
                raise InputError("'privileged' must be an object")
            obs.update(priv)
        except InputError as exc:
            self._error(HTTPStatus.UNPROCESSABLE_ENTITY, str(exc))
            return
        except (ValueError, TypeError, IndexError, KeyError, AttributeError, OverflowError) as exc:
            # a field of the wrong kind (state "abc", a number for an image, inf in the state):
            # the client hears why, the connection is answered, never dropped
            self._error(HTTPStatus.UNPROCESSABLE_ENTITY,
                        f"a request field has the wrong type or value ({type(exc).__name__}: "
                        f"{exc})")
            return
        try:
            chunk = self.owner.infer_chunk(obs, instruction)
        except Exception as exc:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, self.owner.error_text(exc))
            return
        actions = m.libero_to_openvla_actions(chunk)
        result: Any = list(actions) if self.owner.oft else actions[0]
        text = codec.dumps(result)
        self._reply(200, None, raw=json.dumps(text) if double else text)

    def _discard_body(self) -> None:
        try:
            n = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            n = 0
        if 0 < n <= self.owner.max_message_bytes:
            if self._read_body(n) is None:
                return
        elif n:
            self.close_connection = True


class OpenvlaServer(PolicyServerBase):
    """Serves a local Policy as an OpenVLA (or OFT) REST server."""

    protocol = "openvla"

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 8000, *,
                 variant: str = "openvla", error_style: str = "http", **kw: Any):
        if variant not in ("openvla", "oft"):
            raise InputError(f"unknown OpenVLA variant {variant!r}; choose one of: openvla, oft")
        if error_style not in ERROR_STYLES:
            raise InputError(f"unknown error style {error_style!r}; choose one of: "
                             + ", ".join(ERROR_STYLES))
        super().__init__(policy, host, port, **kw)
        if variant != "oft" and self.chunk not in (None, 1):
            raise InputError(f"OpenVLA (variant openvla) answers one action per call; chunk "
                             f"{self.chunk} needs --openvla-variant oft")
        self.oft = variant == "oft"
        self.variant = variant
        self.error_style = error_style
        self.timeouts = 0  # bodies not received within the body timeout
        self.refused = 0  # connections refused over max_connections
        self._httpd: ThreadingHTTPServer | None = None

    def metadata_json(self) -> dict[str, Any]:
        meta = self.policy.metadata
        return {"policy": meta.name, "variant": self.variant,
                "action_horizon": self.served_horizon if self.oft else 1,
                "replan_steps": self.replan_steps if self.oft else 1,
                "needs_images": bool(meta.needs_images),
                "privileged_keys": list(meta.privileged_keys), "reset": True,
                "wants_state": True}

    def _bind(self) -> None:
        handler = type("Handler", (_Handler,), {"owner": self})
        self._httpd = _LimitedHTTPServer((self.host, self.port), handler)
        self._httpd.owner = self
        self._httpd.daemon_threads = True
        self.port = int(self._httpd.server_address[1])

    def _serve(self) -> None:
        self._httpd.serve_forever(poll_interval=0.1)

    def _request_stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()

    def _close(self) -> None:
        if self._httpd is not None:
            self._httpd.server_close()


_BUSY = b'{"error": "too many open connections"}'


class _LimitedHTTPServer(ThreadingHTTPServer):
    """A thread per connection, at most ``owner.limits.max_connections`` at once."""

    owner: OpenvlaServer

    def __init__(self, *a: Any, **kw: Any):
        super().__init__(*a, **kw)
        self._active = 0
        self._active_lock = threading.Lock()

    def verify_request(self, request: socket.socket, client_address: Any) -> bool:
        with self._active_lock:
            if self._active < self.owner.limits.max_connections:
                self._active += 1
                return True
        self.owner.refused += 1
        try:
            request.settimeout(1.0)
            request.sendall(b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json"
                            b"\r\nContent-Length: %d\r\nConnection: close\r\n\r\n%s"
                            % (len(_BUSY), _BUSY))
        except OSError:
            pass
        return False

    def process_request_thread(self, request: socket.socket, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._active_lock:
                self._active -= 1
