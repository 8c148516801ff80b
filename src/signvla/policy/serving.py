"""What every protocol server shares: a policy behind a lock, a bind policy, a thread, counters,
read limits and the served chunk length.

Servers bind 127.0.0.1 unless told otherwise, and refuse a non-loopback bind without an API
token unless the caller explicitly allows it (then they warn): a policy server moves a robot.

Every server bounds what one peer can hold (:class:`ServerLimits`): a peer gets
``header_timeout_s`` from its first byte to the end of a request's headers (HTTP request line,
WebSocket handshake, ZeroMQ greeting), ``body_timeout_s`` to deliver a body it announced (HTTP
Content-Length; WebSocket and ZeroMQ peers must answer keepalive pings within it, which a peer
stalled half-way through a frame cannot), ``idle_timeout_s`` between keep-alive requests, and
``max_connections`` connections at once; beyond that new ones are refused (HTTP 503, WebSocket
503 before the upgrade). So a stalled or half-open client costs one slot for bounded time and
never blocks other clients.
"""

from __future__ import annotations

import hmac
import threading
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from signvla.errors import InputError, SignVLAError
from signvla.policy.base import Policy, check_chunk
from signvla.policy.remote import is_loopback

UNAUTHORIZED = "Unauthorized: Invalid API token"  # GR00T's exact error string; reused by all


@dataclass(frozen=True)
class ServerLimits:
    """How long and how much one peer may hold a server (see the module docstring)."""

    header_timeout_s: float = 10.0  # first byte of a request -> end of its headers / handshake
    body_timeout_s: float = 30.0  # to deliver an announced body (64 MiB at >= 2 MB/s)
    idle_timeout_s: float = 300.0  # a keep-alive connection may wait this long between requests
    max_connections: int = 64  # concurrent connections (HTTP, WebSocket); more are refused

    def __post_init__(self) -> None:
        for name in ("header_timeout_s", "body_timeout_s", "idle_timeout_s"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_connections < 1:
            raise InputError(f"max_connections must be >= 1, got {self.max_connections!r}")


def shape_chunk(chunk: np.ndarray, horizon: int | None) -> np.ndarray:
    """The served chunk: ``horizon`` actions (None: as the policy returned them).

    Longer chunks are cut. A shorter one (a closed-loop policy such as the scripted expert
    returns one action) is padded by holding its last action, so an upstream client that
    executes several actions per request (openpi's LIBERO client: ``replan_steps=5``) keeps
    moving the way the policy last asked instead of stopping. Our own clients read the policy's
    real horizon from the server's metadata and execute only those actions (closed loop as
    before)."""
    a = check_chunk(chunk, "served policy")
    if horizon is None or len(a) == horizon:
        return a
    if len(a) > horizon:
        return a[:horizon]
    return np.concatenate([a, np.repeat(a[-1:], horizon - len(a), axis=0)])


class PolicyServerBase:
    """Serve one local :class:`Policy`; subclasses implement ``_bind`` / ``_serve`` / ``_close``."""

    protocol = "?"

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 0, *,
                 api_token: str | None = None, max_message_bytes: int = 64 * 1024 * 1024,
                 allow_unauthenticated_remote: bool = False, chunk: int | None = None,
                 limits: ServerLimits | None = None):
        if not (0 <= int(port) <= 65535):
            raise InputError(f"port must be in 0..65535, got {port!r}")
        if max_message_bytes < 1024:
            raise InputError(f"max_message_bytes must be >= 1024, got {max_message_bytes!r}")
        if chunk is not None and not 1 <= int(chunk) <= 1024:
            raise InputError(f"chunk must be in 1..1024 actions, got {chunk!r}")
        if not is_loopback(host) and not api_token:
            if not allow_unauthenticated_remote:
                raise InputError(
                    f"refusing to serve a robot policy on non-loopback address {host!r} without "
                    "an API token: pass --token T (alias --api-token; clients send it), or --insecure "
                    "to allow it")
            from signvla.console import warn

            warn(f"serving on {host!r} without an API token: anyone who can reach it can drive "
                 "the robot policy")
        self.policy = policy
        self.host = host
        self.port = int(port)
        self.api_token = api_token or None
        self.max_message_bytes = int(max_message_bytes)
        self.chunk = None if chunk is None else int(chunk)  # served chunk length (None: policy's)
        self.limits = limits or ServerLimits()
        self.requests = 0  # requests handled (any outcome)
        self.errors = 0  # requests answered with the protocol's error reply
        self._policy_lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._startup_error: BaseException | None = None

    # -- token -----------------------------------------------------------------------------
    def token_ok(self, token: Any) -> bool:
        if self.api_token is None:
            return True
        return isinstance(token, str) and hmac.compare_digest(token.encode(), self.api_token.encode())

    # -- policy calls, serialised (a Policy need not be thread-safe) --------------------------
    def call_policy(self, fn_name: str, *args: Any) -> Any:
        with self._policy_lock:
            return getattr(self.policy, fn_name)(*args)

    def infer_chunk(self, obs: Any, instruction: str) -> np.ndarray:
        """The policy's chunk for this request, shaped to the served length (:func:`shape_chunk`)."""
        return shape_chunk(self.call_policy("infer", obs, instruction), self.chunk)

    @property
    def served_horizon(self) -> int:
        """The chunk length clients get."""
        return self.chunk or max(1, int(self.policy.metadata.action_horizon))

    @property
    def replan_steps(self) -> int:
        """Actions of each served chunk that are the policy's own (the rest hold the last one):
        what our clients execute per request, read from the server's metadata."""
        return min(self.served_horizon, max(1, int(self.policy.metadata.action_horizon)))

    @staticmethod
    def error_text(exc: BaseException) -> str:
        return f"{type(exc).__name__}: {exc}"

    @staticmethod
    def traceback_text(exc: BaseException) -> str:
        return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def address(self) -> str:
        return f"{self.protocol}://{self.host}:{self.port}"

    def _bind(self) -> None:
        raise NotImplementedError

    def _serve(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def serve_forever(self) -> None:
        """Bind and serve in this thread until :meth:`stop` (or a GR00T ``kill``)."""
        self._bind()
        self._ready.set()
        try:
            self._serve()
        finally:
            self._close()

    def start(self, timeout_s: float = 10.0) -> PolicyServerBase:
        """Serve in a daemon thread; returns once bound (``self.port`` is then the real port)."""
        def run() -> None:
            try:
                self.serve_forever()
            except BaseException as exc:  # surfaced to start() / stop()
                self._startup_error = exc
                self._ready.set()

        self._thread = threading.Thread(target=run, name=f"{self.protocol}-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise SignVLAError(f"{self.protocol} server did not start within {timeout_s}s")
        if self._startup_error is not None:
            raise self._startup_error
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._request_stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _request_stop(self) -> None:
        """Wake a blocked serve loop (subclasses that block in a library call override this)."""

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the server stops; True when it did."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def __enter__(self) -> PolicyServerBase:
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
