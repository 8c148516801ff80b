"""``signvla serve-policy``'s servers and run loop: any policy over the GR00T, openpi or OpenVLA
protocol.

So a real upstream client (GR00T's LIBERO eval, openpi's ``examples/libero/main.py``, an
OpenVLA ``requests`` client) can drive a SignVLA policy, and so our own clients are tested end
to end over real sockets. Served chunks have the length upstream clients expect
(:func:`default_chunk`, or ``--chunk H``); a policy that returns fewer actions is padded by
holding its last action (``serving.shape_chunk``), and our own clients execute only the policy's
own actions (the servers announce them). Binds 127.0.0.1 unless ``--host`` says
otherwise; a non-loopback bind
needs ``--token`` (or ``--insecure``).
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from signvla.argtypes import float_above
from signvla.console import info
from signvla.errors import InputError
from signvla.files import atomic_write_text

PROTOCOLS = ("gr00t", "openpi", "openvla")
DEFAULT_PORT = {"gr00t": 5555, "openpi": 8000, "openvla": 8000}
# Served chunk length by default: GR00T's LIBERO clients take 16-step chunks; openpi's pi0 LIBERO
# servers send 10 (its client executes replan_steps=5 and asserts at least that many); OpenVLA
# answers exactly one action, OFT exactly 8 (its client queues NUM_ACTIONS_CHUNK=8).
MIN_CHUNK = {"gr00t": 16, "openpi": 10}
EXACT_CHUNK = {"openvla": 1, "oft": 8}


def default_chunk(protocol: str, policy_horizon: int, openvla_variant: str = "openvla") -> int:
    """The chunk length a served policy answers with unless ``--chunk`` says otherwise: the
    protocol's exact length (OpenVLA 1, OFT 8), else the longer of the policy's own horizon and
    what upstream clients of the protocol expect (GR00T 16, openpi 10)."""
    if protocol == "openvla":
        return EXACT_CHUNK[openvla_variant]
    return max(int(policy_horizon), MIN_CHUNK[protocol])


def add_serve_policy_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--protocol", required=True, choices=PROTOCOLS, help="wire protocol to speak")
    p.add_argument("--policy", required=True,
                   help="policy to serve: scripted, local (the shipped local VLA), local:PATH, or a "
                        "remote name (a bridge)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None,
                   help="port (default: gr00t 5555, openpi/openvla 8000; 0 = any free port)")
    p.add_argument("--token", "--api-token", dest="api_token", default=None,
                   help="require this token (GR00T api_token; openpi/OpenVLA Authorization "
                        "header); default $SIGNVLA_SERVE_TOKEN (--api-token: the old name)")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback bind without a token (warns)")
    p.add_argument("--gr00t-api", default="n1.5", choices=("n1.5", "n1.6"),
                   help="GR00T message shapes to speak (flat N1.5 or N1.6 observation/options)")
    p.add_argument("--openvla-variant", default="openvla", choices=("openvla", "oft"),
                   help="OpenVLA: one (7,) action per call, or OFT's 8-step chunk + wrist + state")
    p.add_argument("--gr00t-wire", default="npy", choices=("npy", "msgpack-numpy"),
                   help="GR00T: wire form for replies to requests that carry no arrays, from "
                        "peers not heard yet (requests with arrays are answered in their form)")
    p.add_argument("--chunk", type=int, default=None, metavar="H",
                   help="actions per served chunk (default: gr00t max(16, policy's), openpi "
                        "max(10, policy's), openvla 1, oft 8; 0 = the policy's own); a shorter "
                        "chunk is padded by holding its last action")
    p.add_argument("--error-style", default="http", choices=("http", "upstream"),
                   help="OpenVLA: answer /act failures with HTTP errors + {'error'} (default) or "
                        "as deploy.py does (200 and the string \"error\")")
    p.add_argument("--max-connections", type=int, default=64,
                   help="open connections at once (HTTP/WebSocket); more are refused with 503")
    p.add_argument("--max-message-mb", type=float, default=64.0,
                   help="largest request accepted, in MiB (bigger ones get an error reply)")
    p.add_argument("--port-file", type=Path, default=None,
                   help="write the bound port here once listening (useful with --port 0)")
    p.add_argument("--duration-s", type=float_above(0), default=None,
                   help="stop after this many seconds (default: until Ctrl-C / SIGTERM / kill)")


def make_server(protocol: str, policy: Any, *, host: str = "127.0.0.1", port: int | None = None,
                api_token: str | None = None, insecure: bool = False, gr00t_api: str = "n1.5",
                openvla_variant: str = "openvla", max_message_bytes: int = 64 * 1024 * 1024,
                chunk: int | None = None, error_style: str = "http", gr00t_wire: str = "npy",
                limits: Any = None):
    """A (not yet started) server of ``protocol`` for ``policy``; ``chunk`` None serves
    :func:`default_chunk`, 0 the policy's own chunks."""
    if protocol not in PROTOCOLS:
        raise InputError(f"unknown protocol {protocol!r}; choose one of: {', '.join(PROTOCOLS)}")
    if chunk is None:
        chunk = default_chunk(protocol, policy.metadata.action_horizon, openvla_variant)
    kw: dict[str, Any] = {"api_token": api_token, "max_message_bytes": max_message_bytes,
                          "allow_unauthenticated_remote": insecure, "chunk": chunk or None,
                          "limits": limits}
    port = DEFAULT_PORT[protocol] if port is None else port
    if protocol == "gr00t":
        from signvla.policy.gr00t import Gr00tServer

        return Gr00tServer(policy, host, port, api=gr00t_api, wire=gr00t_wire, **kw)
    if protocol == "openpi":
        from signvla.policy.openpi import OpenpiServer

        return OpenpiServer(policy, host, port, **kw)
    if protocol == "openvla":
        from signvla.policy.openvla import OpenvlaServer

        return OpenvlaServer(policy, host, port, variant=openvla_variant,
                             error_style=error_style, **kw)
    raise InputError(f"unknown protocol {protocol!r}; choose one of: {', '.join(PROTOCOLS)}")


def check_serve_policy_args(args: argparse.Namespace) -> None:
    """Refuse bad options before a policy is built (loading one can take seconds)."""
    if args.max_message_mb <= 0:
        raise InputError(f"--max-message-mb must be > 0, got {args.max_message_mb!r}")
    if args.chunk is not None and not 0 <= args.chunk <= 1024:
        raise InputError(f"--chunk must be in 0..1024 (0 = the policy's own), got {args.chunk!r}")
    if args.protocol == "openvla" and args.openvla_variant == "openvla" and args.chunk not in (
            None, 0, 1):
        raise InputError(f"--chunk {args.chunk}: OpenVLA answers one action per call; use "
                         "--openvla-variant oft for chunks")
    if args.max_connections < 1:
        raise InputError(f"--max-connections must be >= 1, got {args.max_connections!r}")
    # a protocol's own option given with another protocol would be ignored: say so
    for flag, value, default, owner in (("--gr00t-wire", args.gr00t_wire, "npy", "gr00t"),
                                        ("--gr00t-api", args.gr00t_api, "n1.5", "gr00t"),
                                        ("--openvla-variant", args.openvla_variant, "openvla",
                                         "openvla"),
                                        ("--error-style", args.error_style, "http", "openvla")):
        if value != default and args.protocol != owner:
            raise InputError(f"{flag} {value} applies to --protocol {owner}, not "
                             f"{args.protocol!r}")


def check_protocol_carries_cameras(protocol: str, openvla_variant: str, meta: Any) -> None:
    """Refuse, before serving, a policy that reads a camera the protocol does not carry: plain
    OpenVLA's /act sends the agent view only (OFT adds the wrist view and the state)."""
    cams = (meta.extra or {}).get("cameras", []) if isinstance(meta.extra, dict) else []
    if protocol == "openvla" and openvla_variant == "openvla" and "robot0_eye_in_hand" in cams:
        raise InputError(f"policy {meta.name!r} reads the wrist camera, which the plain OpenVLA "
                         "protocol does not carry; use --openvla-variant oft (wrist view + state)")


def serve_policy(args: argparse.Namespace, policy: Any) -> dict[str, Any]:
    """Serve ``policy`` as ``signvla serve-policy`` says, until stopped; the run's summary.
    (The command itself is registered by the rollout layer, whose registry also knows the
    simulator's scripted expert.)"""
    check_serve_policy_args(args)
    check_protocol_carries_cameras(args.protocol, args.openvla_variant, policy.metadata)
    token = args.api_token or os.environ.get("SIGNVLA_SERVE_TOKEN") or None
    from signvla.policy.serving import ServerLimits

    server = make_server(args.protocol, policy, host=args.host, port=args.port, api_token=token,
                         insecure=args.insecure, gr00t_api=args.gr00t_api,
                         openvla_variant=args.openvla_variant,
                         max_message_bytes=int(args.max_message_mb * 1024 * 1024),
                         chunk=args.chunk, error_style=args.error_style,
                         gr00t_wire=args.gr00t_wire,
                         limits=ServerLimits(max_connections=args.max_connections))
    try:
        server.start()
    except OSError as exc:
        raise InputError(f"cannot bind {args.protocol} server to {args.host}:{server.port}: {exc}") \
            from exc
    if args.port_file is not None:
        atomic_write_text(args.port_file, f"{server.port}\n")
    info(f"serving policy {policy.metadata.name!r} over {args.protocol} at "
         f"{args.host}:{server.port}, {server.served_horizon}-action chunks"
         + (" (token required)" if token else ""))

    def on_term(signum: int, frame: Any) -> None:
        server.stop(timeout_s=0)

    in_main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, on_term) if in_main else None
    t0 = time.monotonic()
    try:
        while server.running:
            if args.duration_s is not None and time.monotonic() - t0 >= args.duration_s:
                break
            server.wait(0.2)
    except KeyboardInterrupt:
        info("stopping")
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old)
        server.stop()
    return {"ok": True, "protocol": args.protocol, "policy": policy.metadata.name,
            "host": args.host, "port": server.port, "chunk": server.served_horizon,
            "requests": server.requests,
            "errors": server.errors, "served_s": round(time.monotonic() - t0, 3)}
