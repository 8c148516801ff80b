"""Who may use the web app: the loopback rule and the shared token.

A bind that other machines can reach needs a token, and then every connection presents it:
HTTP by ``?token=`` (answered with an HttpOnly cookie, so the page's assets and its WebSocket
carry it) or ``Authorization: Bearer``; the WebSocket by query, cookie or its first message.
The WebSocket also refuses a foreign ``Origin`` (another web site cannot drive the robot).
Pure functions of strings and header mappings, so the rules are testable without a server.
"""

from __future__ import annotations

import hmac
import ipaddress
import re
from urllib.parse import parse_qs, urlsplit

TOKEN_ENV = "SIGNVLA_WEB_TOKEN"
COOKIE = "signvla_token"
MIN_TOKEN_LEN = 8
TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~+/=-]+")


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
    """Constant-time comparison (no timing hint about the token); no expected token: any."""
    if not expected:
        return True
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "replace"), expected.encode("utf-8"))


def query_token(path: str) -> str | None:
    """The ``?token=`` of a request path, if any."""
    q = parse_qs(urlsplit(path).query)
    v = q.get("token")
    return v[0] if v else None


def cookie_token(headers) -> str | None:
    """The token cookie this server sets, if the request carries it."""
    raw = headers.get("Cookie")
    if not raw:
        return None
    for part in raw.split(";"):
        k, _, v = part.strip().partition("=")
        if k == COOKIE:
            return v
    return None


def bearer_token(headers) -> str | None:
    """The token of an ``Authorization: Bearer`` header, if any."""
    raw = headers.get("Authorization") or ""
    return raw[7:].strip() if raw.lower().startswith("bearer ") else None


def presents_token(path: str, headers, expected: str | None) -> bool:
    """True when the request's query, cookie or bearer header carries ``expected``."""
    return any(tokens_equal(tok, expected)
               for tok in (query_token(path), cookie_token(headers), bearer_token(headers)))


def token_cookie(token: str) -> str:
    """The ``Set-Cookie`` value that lets a page opened with ``?token=`` load its assets and
    open its WebSocket without the token in every URL."""
    return f"{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/"


def same_origin(headers) -> bool:
    """The WebSocket's Origin check: no Origin (not a browser, or a same-origin browser that
    sends none) or one whose host is this server's."""
    origin = headers.get("Origin")
    if origin is None:
        return True  # not a browser (or a same-origin browser that sends none)
    host = headers.get("Host", "")
    o = urlsplit(origin)
    return o.scheme in ("http", "https") and o.netloc.lower() == host.lower()


__all__ = ["COOKIE", "MIN_TOKEN_LEN", "TOKEN_CHARS", "TOKEN_ENV", "bearer_token", "cookie_token",
           "is_loopback", "presents_token", "query_token", "same_origin", "token_cookie",
           "tokens_equal"]
