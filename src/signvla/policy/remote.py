"""What every remote-policy client shares: its address, its timeouts, its token.

A policy name like ``gr00t://10.0.0.5:5555?api=n1.6&timeout=20`` or ``openpi://gpu-box:8000``
is parsed here into a scheme, host, port and a :class:`RemoteConfig`; the query string may set
any config field. Tokens may also come from the environment (``SIGNVLA_API_TOKEN``) so they stay
out of shell history and logs.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from signvla.errors import InputError
from signvla.policy.base import Observation, PolicyError

DEFAULT_PORTS = {"gr00t": 5555, "openpi": 8000, "openvla": 8000}
TOKEN_ENV = "SIGNVLA_API_TOKEN"


class RemoteServerError(PolicyError):
    """The server answered with its protocol's error reply: GR00T's ``{"error": ...}`` (or a
    raw ``ERROR``), openpi's TEXT traceback before close 1011, an OpenVLA HTTP error or
    upstream's ``"error"`` string. One class for all protocols, so callers (the robot
    controller, ``signvla doctor``) tell "the server refused" from "the server is gone"
    without knowing the protocol."""


def map_observation(url: str, build: Callable[[Observation, str], Any], obs: Observation,
                    instruction: str) -> Any:
    """``build(obs, instruction)``, the client's wire message; a LIBERO observation that does not
    map (a missing camera, a wrong shape) is a ``PolicyError`` naming the server, so the episode
    loop holds the robot still instead of crashing."""
    try:
        return build(obs, instruction)
    except InputError as exc:
        raise PolicyError(f"{url}: cannot map the observation: {exc}") from exc


@dataclass(frozen=True)
class RemoteConfig:
    """How a client talks to a policy server."""

    timeout_s: float = 30.0  # receive timeout per call; a dead/hung server fails within this
    connect_timeout_s: float = 10.0  # opening a connection (WebSocket/HTTP handshake)
    api_token: str | None = None  # GR00T api_token / openpi+OpenVLA Authorization header
    api: str = "auto"  # GR00T only: n1.5, n1.5-robot, n1.6, or auto (from the server's replies)
    wire: str = "auto"  # GR00T only: npy, msgpack-numpy, or auto (the form of the server's replies)
    replan_steps: int | None = None  # actions to execute per chunk (None: protocol default)
    max_message_bytes: int = 64 * 1024 * 1024  # refuse replies larger than this
    resize: int = 224  # openpi/OpenVLA image side after resize-with-pad
    variant: str = "openvla"  # OpenVLA only: "openvla" (one action) or "oft" (chunk, wrist, state)
    unnorm_key: str | None = None  # OpenVLA only: dataset statistics key, e.g. "libero_object"

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise InputError(f"timeout_s must be > 0, got {self.timeout_s!r}")
        if not self.connect_timeout_s > 0:
            raise InputError(f"connect_timeout_s must be > 0, got {self.connect_timeout_s!r}")
        if self.api not in ("auto", "n1.5", "n1.5-robot", "n1.6"):
            raise InputError(f"unknown GR00T api {self.api!r}; choose one of: auto, n1.5, "
                             "n1.5-robot, n1.6")
        if self.wire not in ("auto", "npy", "msgpack-numpy"):
            raise InputError(f"unknown GR00T wire form {self.wire!r}; choose one of: auto, npy, "
                             "msgpack-numpy")
        if self.replan_steps is not None and self.replan_steps < 1:
            raise InputError(f"replan_steps must be >= 1, got {self.replan_steps!r}")
        if self.max_message_bytes < 1024:
            raise InputError(f"max_message_bytes must be >= 1024, got {self.max_message_bytes!r}")
        if not 16 <= self.resize <= 4096:
            raise InputError(f"resize must be in [16, 4096], got {self.resize!r}")
        if self.variant not in ("openvla", "oft"):
            raise InputError(f"unknown OpenVLA variant {self.variant!r}; choose one of: openvla, oft")

    @property
    def token(self) -> str | None:
        return self.api_token or os.environ.get(TOKEN_ENV) or None


_ALIASES = {"timeout": "timeout_s", "connect_timeout": "connect_timeout_s", "token": "api_token",
            "replan": "replan_steps", "max_bytes": "max_message_bytes"}


@dataclass(frozen=True)
class RemoteAddress:
    scheme: str  # gr00t | openpi | openvla
    host: str
    port: int
    config: RemoteConfig

    @property
    def url(self) -> str:
        """The name without secrets (tokens never appear in logs or metadata)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def parse_address(name: str, config: RemoteConfig | None = None) -> RemoteAddress:
    """``SCHEME://HOST[:PORT][?field=value&...]`` -> :class:`RemoteAddress`."""
    parts = urlsplit(name)
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS:
        raise InputError(f"unknown remote policy scheme in {name!r}; choose one of: "
                         + ", ".join(f"{s}://HOST:PORT" for s in DEFAULT_PORTS))
    if not parts.hostname:
        raise InputError(f"remote policy {name!r} has no host; write {scheme}://HOST:PORT")
    try:
        port = parts.port or DEFAULT_PORTS[scheme]
    except ValueError as exc:
        raise InputError(f"bad port in {name!r}: {exc}") from exc
    cfg = config or RemoteConfig()
    known = {f.name: f for f in fields(RemoteConfig)}
    updates: dict[str, Any] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        field_name = _ALIASES.get(key, key)
        if field_name not in known:
            raise InputError(f"unknown option {key!r} in {name!r}; choose one of: "
                             + ", ".join(sorted(set(known) | set(_ALIASES))))
        default = getattr(RemoteConfig(), field_name)
        try:
            if field_name in ("timeout_s", "connect_timeout_s"):
                updates[field_name] = float(value)
            elif field_name in ("replan_steps", "max_message_bytes", "resize"):
                updates[field_name] = int(value)
            else:
                updates[field_name] = value if value != "" or default is not None else None
        except ValueError as exc:
            raise InputError(f"bad value {value!r} for {key!r} in {name!r}") from exc
    return RemoteAddress(scheme, parts.hostname, port, replace(cfg, **updates))


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost' (what a server may bind without a token)."""
    if host in ("localhost", "::1", "ip6-localhost"):
        return True
    try:
        return socket.inet_aton(host)[0] == 127
    except OSError:
        return False


def free_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free right now (for tests and benchmarks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
