"""openpi (Physical Intelligence: pi0, pi0-FAST, pi0.5) over its own WebSocket protocol.

Wire facts (PROTOCOLS.md section 2; ``openpi_client.websocket_client_policy`` and
``openpi/serving/websocket_policy_server.py``): on connect the server sends one binary frame,
msgpack of its metadata; then each binary frame ``pack(obs)`` gets one binary frame
``pack({"actions": (H,7), "policy_timing", "server_timing"})``. On error the server sends the
traceback as a TEXT frame and closes with 1011. ``GET /healthz`` answers 200 ``OK``.
No compression, keys of the array maps are msgpack bin.

Our client is built on the same ``websockets`` sync client and options the official
``openpi-client`` uses, plus what it lacks: a receive timeout, a reconnect on the next call
after any failure, and bounded message sizes. The official client drives our server in the
conformance tests.

Our server bounds each connection (``serving.ServerLimits``): the opening handshake must finish
within ``header_timeout_s``, a peer must answer keepalive pings within ``body_timeout_s`` (one
stalled half-way through a frame cannot, and is closed), and beyond ``max_connections`` open
connections the upgrade is refused with 503.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy import codec_openpi as codec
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

META_NS = "signvla"  # our namespace inside the metadata frame (upstream servers send {} or theirs)
PRIVILEGED_PREFIX = "privileged/"
DEFAULT_HORIZON = 10  # pi0/pi0-FAST LIBERO checkpoints predict 10-step chunks


def _auth_header(token: str | None) -> dict[str, str] | None:
    # openpi-client >= 0.1.2 sends "Authorization: Api-Key <key>"; we use the same header.
    return {"Authorization": f"Api-Key {token}"} if token else None


class OpenpiClient:
    """``openpi://HOST:PORT``: a LIBERO Policy backed by an openpi policy server."""

    def __init__(self, host: str, port: int, config: RemoteConfig | None = None):
        self._ws_mod = require("websockets", purpose="the openpi client")
        require("websockets.sync.client", extra="remote")
        self.host, self.port = host, int(port)
        self.config = config or RemoteConfig()
        self.url = f"openpi://{host}:{self.port}"
        self._uri = f"ws://{host}:{self.port}"
        self._ws = None
        self.server_metadata: dict[str, Any] | None = None
        self._last_horizon: int | None = None
        self.connects = 0

    # -- transport -------------------------------------------------------------------------
    def connect(self) -> dict[str, Any]:
        """(Re)connect and read the metadata frame; returns the server's metadata."""
        from websockets.sync.client import connect

        self.close()
        try:
            ws = connect(self._uri, compression=None, max_size=self.config.max_message_bytes,
                         open_timeout=self.config.connect_timeout_s,
                         additional_headers=_auth_header(self.config.token)).__enter__()
            # (websockets >= 17.1 wants connect() as a context manager; __enter__ works on all)
        except Exception as exc:  # refused, DNS, handshake rejected (401), timeout
            raise PolicyError(f"{self.url}: cannot connect: {type(exc).__name__}: {exc}") from exc
        self._ws = ws
        self.connects += 1
        first = self._recv("the metadata frame")
        if isinstance(first, str):
            self.close()
            raise RemoteServerError(f"{self.url}: server error instead of metadata:\n{first}")
        meta = codec.unpackb(first, max_bytes=self.config.max_message_bytes)
        if not isinstance(meta, dict):
            self.close()
            raise PolicyError(f"{self.url}: metadata frame is {type(meta).__name__}, expected a map")
        self.server_metadata = meta
        return meta

    def _recv(self, what: str) -> bytes | str:
        ws = self._ws
        try:
            return ws.recv(timeout=self.config.timeout_s)
        except TimeoutError as exc:
            self.close()
            raise PolicyError(f"{self.url}: no {what} within {self.config.timeout_s:g}s "
                              "(server hung or too slow)") from exc
        except self._ws_mod.ConnectionClosed as exc:
            self._ws = None
            raise PolicyError(f"{self.url}: connection closed while waiting for {what} "
                              f"({exc})") from exc

    def close(self) -> None:
        if self._ws is not None:
            with contextlib.suppress(Exception):  # already closed / broken: nothing to do
                self._ws.close()
            self._ws = None

    def call(self, obs: dict[str, Any]) -> dict[str, Any]:
        """One raw ``infer`` round trip: the openpi observation dict -> the result dict."""
        data = codec.packb(obs)
        for attempt in (0, 1):
            if self._ws is None:
                self.connect()
            try:
                self._ws.send(data)
                break
            except self._ws_mod.ConnectionClosed as exc:
                # Closed before this request reached the server (its idle timeout, a restart):
                # nothing was asked yet, so one fresh connection is tried at once instead of
                # failing the first step of the next instruction.
                self._ws = None
                if attempt:
                    raise PolicyError(f"{self.url}: connection lost while sending ({exc})") from exc
        reply = self._recv("reply")
        if isinstance(reply, str):
            self.close()
            last = reply.strip().splitlines()[-1] if reply.strip() else "(empty traceback)"
            raise RemoteServerError(f"{self.url}: server error: {last}\n--- server traceback ---\n"
                                    f"{reply}")
        try:
            result = codec.unpackb(reply, max_bytes=self.config.max_message_bytes)
        except CodecError as exc:
            self.close()
            raise PolicyError(f"{self.url}: bad reply: {exc}") from exc
        if not isinstance(result, dict):
            raise PolicyError(f"{self.url}: reply is {type(result).__name__}, expected a map")
        return result

    def healthz(self) -> bool:
        """HTTP ``GET /healthz`` (openpi's health check)."""
        import http.client

        conn = http.client.HTTPConnection(self.host, self.port, timeout=self.config.connect_timeout_s)
        try:
            conn.request("GET", "/healthz")
            r = conn.getresponse()
            return r.status == 200 and r.read().strip() == b"OK"
        except OSError:
            return False
        finally:
            conn.close()

    # -- Policy ----------------------------------------------------------------------------
    def _ours(self) -> dict[str, Any]:
        meta = self.server_metadata
        if meta is None:
            try:
                meta = self.connect()
            except PolicyError:
                return {}
        ours = meta.get(META_NS) if isinstance(meta, dict) else None
        return ours if isinstance(ours, dict) else {}

    @property
    def metadata(self) -> PolicyMetadata:
        ours = self._ours()
        horizon = int(ours.get("action_horizon") or self._last_horizon or DEFAULT_HORIZON)
        return PolicyMetadata(
            name=self.url, action_horizon=max(1, horizon),
            needs_images=bool(ours.get("needs_images", True)),
            privileged_keys=tuple(str(k) for k in ours.get("privileged_keys", ()) or ()),
            extra={"protocol": "openpi",
                   "replan_steps": self.config.replan_steps or int(ours.get("replan_steps")
                                                                   or m.OPENPI_REPLAN_STEPS),
                   "server_metadata": {k: v for k, v in (self.server_metadata or {}).items()
                                       if isinstance(v, (str, int, float, bool))}})

    def reset(self) -> None:
        """openpi's protocol has no reset. When the server's metadata announces ``ctrl`` (ours
        do), send the ``{"__ctrl__": "episode_start"}`` control message that newer openpi
        LIBERO clients send, so the served policy resets; other servers get nothing."""
        if self._ours().get("ctrl"):
            r = self.call({"__ctrl__": "episode_start"})
            if r.get("__ack__") != "episode_start":
                raise PolicyError(f"{self.url}: episode_start not acknowledged: {r!r:.200}")

    def build_observation(self, obs: Observation, instruction: str) -> dict[str, Any]:
        ours = self._ours()
        out = m.libero_to_openpi(obs, instruction, resize=self.config.resize,
                                 images=bool(ours.get("needs_images", True)))
        for k, v in m.privileged_values(obs, list(ours.get("privileged_keys", ()) or ())).items():
            out[PRIVILEGED_PREFIX + k] = v
        return out

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        element = map_observation(self.url, self.build_observation, obs, instruction)
        result = self.call(element)
        if "actions" not in result:
            raise PolicyError(f"{self.url}: reply lacks 'actions' (keys: {sorted(map(str, result))})")
        try:
            actions = np.asarray(result["actions"])[..., :7]
        except MALFORMED as exc:
            raise PolicyError(f"{self.url}: 'actions' is not an array of actions "
                              f"({type(exc).__name__}: {exc})") from None
        chunk = check_chunk(actions, self.url)
        self._last_horizon = len(chunk)
        return chunk


class OpenpiServer(PolicyServerBase):
    """Serves a local Policy as an openpi WebSocket policy server."""

    protocol = "openpi"

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 8000, **kw: Any):
        super().__init__(policy, host, port, **kw)
        self._ws_mod = require("websockets", purpose="the openpi server")
        require("websockets.sync.server", extra="remote")
        self._server = None
        self._conns: set = set()
        self.refused = 0  # upgrades refused over max_connections

    def metadata_frame(self) -> dict[str, Any]:
        meta = self.policy.metadata
        # replan_steps only when chunks are padded: otherwise clients keep openpi's own advice
        own = {"replan_steps": self.replan_steps} if self.replan_steps < self.served_horizon else {}
        return {META_NS: {"policy": meta.name, "action_horizon": self.served_horizon, **own,
                          "needs_images": bool(meta.needs_images),
                          "privileged_keys": list(meta.privileged_keys), "ctrl": True}}

    def _process_request(self, connection, request):
        import http

        method = getattr(request, "method", "GET") or "GET"
        if method != "GET":  # websockets' own 405 for the handshake; /healthz is a GET too
            resp = connection.respond(http.HTTPStatus.METHOD_NOT_ALLOWED,
                                      f"{method} is not served; GET /healthz or a WebSocket\n")
            resp.headers["Allow"] = "GET"
            return resp
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if len(self._conns) >= self.limits.max_connections:
            self.refused += 1
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      "too many open connections\n")
        if self.api_token is not None:
            auth = request.headers.get("Authorization", "")
            token = auth.split(" ", 1)[1] if " " in auth else None
            if not self.token_ok(token):
                self.errors += 1
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, UNAUTHORIZED + "\n")
        return None

    def _infer(self, obs: Any) -> dict[str, Any]:
        if not isinstance(obs, dict):
            raise InputError(f"observation must be a map, got {type(obs).__name__}")
        libero, prompt = m.openpi_to_libero_obs(obs)
        for k, v in obs.items():
            if isinstance(k, str) and k.startswith(PRIVILEGED_PREFIX):
                libero[k[len(PRIVILEGED_PREFIX):]] = v
        t0 = time.monotonic()
        chunk = self.infer_chunk(libero, prompt)
        return {"actions": chunk.astype(np.float32),
                "policy_timing": {"infer_ms": (time.monotonic() - t0) * 1000}}

    def _handler(self, ws) -> None:
        from websockets.frames import CloseCode

        self._conns.add(ws)
        prev_total: float | None = None
        try:
            ws.send(codec.packb(self.metadata_frame()))
            while not self._stop.is_set():
                try:
                    # a client that holds its connection and never sends frees its slot after
                    # the idle timeout (ServerLimits.idle_timeout_s), as an HTTP keep-alive does
                    msg = ws.recv(timeout=self.limits.idle_timeout_s)
                except TimeoutError:
                    ws.close(CloseCode.GOING_AWAY, "idle: no request within "
                                                   f"{self.limits.idle_timeout_s:g} s")
                    return
                except self._ws_mod.ConnectionClosed:
                    return
                start = time.monotonic()
                self.requests += 1
                try:
                    if isinstance(msg, str):
                        raise InputError("expected a binary msgpack frame, got a text frame")
                    if len(msg) > self.max_message_bytes:
                        raise InputError(f"frame of {len(msg)} bytes exceeds the server's limit "
                                         f"of {self.max_message_bytes} bytes")
                    obs = codec.unpackb(msg, max_bytes=self.max_message_bytes)
                    if isinstance(obs, dict) and "__ctrl__" in obs:
                        ctrl = obs["__ctrl__"]
                        if ctrl == "episode_start":
                            self.call_policy("reset")
                        ack = ctrl if ctrl in ("episode_start", "episode_end") else "ignored"
                        ws.send(codec.packb({"__ack__": ack}))
                        continue
                    t_infer = time.monotonic()
                    result = self._infer(obs)
                    result["server_timing"] = {"infer_ms": (time.monotonic() - t_infer) * 1000}
                    if prev_total is not None:
                        result["server_timing"]["prev_total_ms"] = prev_total * 1000
                    ws.send(codec.packb(result))
                    prev_total = time.monotonic() - start
                except self._ws_mod.ConnectionClosed:
                    return
                except Exception as exc:
                    # openpi's error reply: the traceback as a TEXT frame, then close 1011.
                    self.errors += 1
                    try:
                        ws.send(self.traceback_text(exc))
                        ws.close(CloseCode.INTERNAL_ERROR,
                                 "Internal server error. Traceback included in previous frame.")
                    except Exception:
                        pass
                    return
        finally:
            self._conns.discard(ws)

    def _bind(self) -> None:
        from websockets.sync.server import serve

        lim = self.limits
        self._server = serve(self._handler, self.host, self.port, compression=None,
                             max_size=4 * self.max_message_bytes,
                             process_request=self._process_request,
                             open_timeout=lim.header_timeout_s,
                             ping_interval=min(lim.body_timeout_s, 5.0),
                             ping_timeout=lim.body_timeout_s)
        self.port = int(self._server.socket.getsockname()[1])

    def _serve(self) -> None:
        self._server.serve_forever()

    def _request_stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
        for ws in list(self._conns):
            with contextlib.suppress(Exception):
                ws.close()

    def _close(self) -> None:
        if self._server is not None:
            self._server.socket.close()
