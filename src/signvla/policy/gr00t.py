"""GR00T (NVIDIA Isaac-GR00T N1.5 / N1.6) over its own ZeroMQ REQ/REP protocol: client and server.

Wire facts (PROTOCOLS.md section 1, checked against ``gr00t/eval/service.py`` and
``gr00t/policy/server_client.py``): one msgpack request ``{"endpoint", "data"?, "api_token"?}``
per reply; no ``endpoint`` means ``get_action``; errors are ``{"error": msg}``. N1.5 sends the
flat observation and gets the flat action dict; N1.6 sends ``{"observation", "options"}`` (batch
dims added) and gets ``[action, info]``.

Variants read and spoken, both directions: the ``npy`` and ``msgpack-numpy`` wire forms
(:mod:`signvla.policy.codec_gr00t`; our server answers in the form a request used, our client
speaks the form of the server's first reply that carries one), and N1.5 ``robot.py``'s
``RobotInferenceServer``, whose ``get_action`` takes ``data={"observations": obs, "config":
cfg}`` (``video.*`` may be lists of JPEG bytes). Our client speaks it with ``api=n1.5-robot``, or
switches to it by itself (once, then for good) when an auto-detected N1.5 server answers the flat
form with ``"Missing required argument: observations"``.

Unlike upstream's client, ours sets a receive timeout and re-creates the REQ socket after one
(a REQ socket that missed its reply can never send again). A served policy may ask, through its
modality config, for privileged simulator state (modality ``"privileged"``) and say it needs no
images (no ``"video"`` modality); our client sends exactly what the config lists.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy import codec_gr00t as codec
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
from signvla.policy.codec_gr00t import ModalityConfig, WireModalityConfig
from signvla.policy.remote import RemoteConfig, RemoteServerError, map_observation
from signvla.policy.serving import UNAUTHORIZED, PolicyServerBase

PRIVILEGED = "privileged"  # our extra modality: simulator state keys a served expert needs
# our extra modality: delta_indices lists the actions of each served chunk that are the policy's
# own (the rest hold its last action, see serving.shape_chunk); our client executes those
REPLAN = "replan"
# what service.py's EndpointHandler answers when get_action(observations, config) gets flat data
ROBOT_MISSING_ARG = "Missing required argument: observations"
APIS = ("n1.5", "n1.5-robot", "n1.6")


class BadReplyError(PolicyError):
    """The server answered, but its reply does not parse under the protocol (the message names
    the reply): a configuration mismatch to fix, not a transient failure to wait out."""


def _layout_api(api: str) -> str:
    """Key layout of an api: robot.py's server is N1.5 shaped."""
    return "n1.6" if api == "n1.6" else "n1.5"


def libero_modality_config(*, api: str, horizon: int = m.GR00T_HORIZON, video: bool = True,
                           privileged: tuple[str, ...] = ()) -> dict[str, ModalityConfig]:
    """GR00T's LIBERO modality config. N1.5 lists keys with their modality prefix
    (``video.image``), N1.6 without (``image``)."""
    def keys(mod: str, names: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(f"{mod}.{n}" for n in names) if _layout_api(api) == "n1.5" else names

    cfg = {}
    if video:
        cfg["video"] = ModalityConfig((0,), keys("video", m.GR00T_VIDEO_KEYS))
    cfg["state"] = ModalityConfig((0,), keys("state", m.GR00T_STATE_KEYS))
    cfg["action"] = ModalityConfig(tuple(range(horizon)), keys("action", m.GR00T_ACTION_KEYS))
    cfg["language"] = ModalityConfig((0,), (m.GR00T_LANGUAGE_KEY,))
    if privileged:
        cfg[PRIVILEGED] = ModalityConfig((0,), keys(PRIVILEGED, tuple(privileged)))
    return cfg


def _strip(key: str, mod: str) -> str:
    return key[len(mod) + 1:] if key.startswith(mod + ".") else key


class Gr00tClient:
    """``gr00t://HOST:PORT``: a LIBERO Policy backed by a GR00T policy server."""

    def __init__(self, host: str, port: int, config: RemoteConfig | None = None):
        self._zmq = require("zmq", purpose="the GR00T client")
        self.host, self.port = host, int(port)
        self.config = config or RemoteConfig()
        self.url = f"gr00t://{host}:{self.port}"
        self._ctx = self._zmq.Context()
        self._sock = None
        self._modality: dict[str, ModalityConfig] | None = None
        self._api: str | None = None if self.config.api == "auto" else self.config.api
        # wire form we speak: fixed by ?wire=, else learnt from the first reply that shows one
        self._form: str | None = None if self.config.wire == "auto" else self.config.wire
        self.calls = 0
        self.timeouts = 0
        self._replied = False  # until a first reply, calls wait only connect_timeout_s

    # -- transport -------------------------------------------------------------------------
    def _socket(self):
        if self._sock is None:
            zmq = self._zmq
            s = self._ctx.socket(zmq.REQ)
            ms = int(self._wait_s() * 1000)
            s.setsockopt(zmq.RCVTIMEO, ms)
            s.setsockopt(zmq.SNDTIMEO, ms)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.MAXMSGSIZE, self.config.max_message_bytes)
            s.connect(f"tcp://{self.host}:{self.port}")
            self._sock = s
        return self._sock

    def _wait_s(self) -> float:
        """ZMQ has no connect handshake, so a dead server shows only as a missing reply: wait
        the (short) connect timeout for the first one, the full receive timeout after it."""
        if self._replied:
            return self.config.timeout_s
        return min(self.config.timeout_s, self.config.connect_timeout_s)

    def _drop_socket(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None

    def call_endpoint(self, endpoint: str, data: Any = None, requires_input: bool = True) -> Any:
        """One request/reply, like upstream's ``call_endpoint``, but bounded in time."""
        request: dict[str, Any] = {"endpoint": endpoint}
        if requires_input:
            request["data"] = data
        if self.config.token:
            request["api_token"] = self.config.token
        payload = codec.packb(request, modality_json_as_string=self._api != "n1.6",
                              form=self._form or codec.NPY)
        sock = self._socket()
        self.calls += 1
        waited = self._wait_s()
        try:
            sock.send(payload)
            reply = sock.recv()
        except self._zmq.Again as exc:
            self.timeouts += 1
            self._drop_socket()  # a REQ socket that missed its reply is stuck for good
            raise PolicyError(f"{self.url}: no reply to {endpoint!r} within "
                              f"{waited:g}s (server down, hung or unreachable)") from exc
        except self._zmq.ZMQError as exc:
            self._drop_socket()
            raise PolicyError(f"{self.url}: {endpoint!r} failed: {exc}") from exc
        if not self._replied:
            self._replied = True
            sock.setsockopt(self._zmq.RCVTIMEO, int(self.config.timeout_s * 1000))
            sock.setsockopt(self._zmq.SNDTIMEO, int(self.config.timeout_s * 1000))
        if reply == b"ERROR":  # N1.6 servers' raw failure reply
            raise RemoteServerError(f"{self.url}: server error on {endpoint!r} (raw 'ERROR' reply)")
        try:
            response, form = codec.unpackb_form(reply, max_bytes=self.config.max_message_bytes)
        except CodecError as exc:
            raise BadReplyError(f"{self.url}: bad reply to {endpoint!r}: {exc}; the server "
                                f"replied {reply[:300]!r}") from exc
        if self._form is None and form is not None:
            self._form = form
        if isinstance(response, dict) and "error" in response:
            raise RemoteServerError(f"{self.url}: server error on {endpoint!r}: {response['error']}")
        return response

    # -- endpoints -------------------------------------------------------------------------
    def ping(self) -> bool:
        try:
            r = self.call_endpoint("ping", requires_input=False)
        except PolicyError:
            return False
        return isinstance(r, dict) and r.get("status") == "ok"

    @property
    def wire_form(self) -> str | None:
        """The wire form spoken (None until a reply showed one and none was configured)."""
        return self._form

    def get_modality_config(self) -> dict[str, ModalityConfig]:
        raw = self.call_endpoint("get_modality_config", requires_input=False)
        if not isinstance(raw, dict):
            raise BadReplyError(f"{self.url}: get_modality_config returned "
                                f"{type(raw).__name__}; the server replied {raw!r:.300}")
        try:
            cfg = {str(k): codec.modality_config(v) for k, v in raw.items()}
        except CodecError as exc:
            raise BadReplyError(f"{self.url}: bad modality config: {exc}; the server replied "
                                f"{raw!r:.300}") from exc
        if self._api is None:
            as_string = [v.json_as_string for v in raw.values() if isinstance(v, WireModalityConfig)]
            prefixed = any(k.startswith(f"{mod}.") for mod, c in cfg.items()
                           for k in c.modality_keys if mod in ("video", "state", "action"))
            if as_string:
                self._api = "n1.5" if all(as_string) else "n1.6"
            else:
                self._api = "n1.5" if prefixed or not cfg else "n1.6"
        self._modality = cfg
        return cfg

    def kill_server(self) -> Any:
        return self.call_endpoint("kill", requires_input=False)

    @property
    def api(self) -> str:
        if self._api is None:
            self._ensure_config()
        return self._api or "n1.5"

    def _ensure_config(self, required: bool = False) -> dict[str, ModalityConfig] | None:
        """The server's modality config, fetched once. A server without the endpoint gets
        LIBERO's layout; a reply that does not parse raises (:class:`BadReplyError`, naming
        the reply) even from ``metadata``, never silently defaulting; only an unreachable
        server leaves it unknown (``metadata.extra["config_known"]`` False) until it answers."""
        if self._modality is None:
            try:
                self.get_modality_config()
            except RemoteServerError:
                # A server without the endpoint: use LIBERO's layout for the chosen api.
                self._api = self._api or "n1.5"
                self._modality = libero_modality_config(api=_layout_api(self._api))
            except BadReplyError:
                raise
            except PolicyError:
                if required:
                    raise
                return None
        return self._modality

    # -- Policy ----------------------------------------------------------------------------
    @property
    def metadata(self) -> PolicyMetadata:
        cfg = self._ensure_config() or {}
        horizon = len(cfg["action"].delta_indices) if "action" in cfg else m.GR00T_HORIZON
        priv = tuple(_strip(k, PRIVILEGED) for k in cfg[PRIVILEGED].modality_keys) \
            if PRIVILEGED in cfg else ()
        own = len(cfg[REPLAN].delta_indices) if REPLAN in cfg else max(1, horizon)
        return PolicyMetadata(
            name=self.url, action_horizon=max(1, horizon),
            needs_images=("video" in cfg) if cfg else True, privileged_keys=priv,
            extra={"protocol": "gr00t", "api": self._api,
                   "replan_steps": self.config.replan_steps or own, "wire": self._form,
                   "config_known": bool(cfg)})

    def reset(self) -> None:
        if self._api == "n1.6":
            self.call_endpoint("reset", {"options": None})
            return
        try:  # N1.5 servers have no reset endpoint; ours accept it as an extension
            self.call_endpoint("reset", {"options": None})
        except RemoteServerError as exc:
            if "Unknown endpoint" not in str(exc):
                raise

    def build_observation(self, obs: Observation, instruction: str) -> dict[str, Any]:
        cfg = self._ensure_config(required=True) or {}
        batched = self.api == "n1.6"  # (n1.5-robot sends the flat N1.5 layout)
        video = tuple(_strip(k, "video") for k in cfg["video"].modality_keys) \
            if "video" in cfg else ()
        lang = cfg["language"].modality_keys[0] if "language" in cfg else m.GR00T_LANGUAGE_KEY
        if "state" in cfg:
            unknown = [k for k in cfg["state"].modality_keys
                       if _strip(k, "state") not in m.GR00T_STATE_KEYS]
            if unknown:
                raise PolicyError(f"{self.url}: server wants state keys {unknown} that the "
                                  f"LIBERO mapping does not provide ({', '.join(m.GR00T_STATE_KEYS)})")
        flat = m.libero_to_gr00t(obs, instruction, batched=batched, video_keys=video,
                                 language_key=lang)
        if PRIVILEGED in cfg:
            names = [_strip(k, PRIVILEGED) for k in cfg[PRIVILEGED].modality_keys]
            for k, v in m.privileged_values(obs, names).items():
                flat[f"{PRIVILEGED}.{k}"] = v
        return flat

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        flat = map_observation(self.url, self.build_observation, obs, instruction)
        if self.api == "n1.6":
            reply = self.call_endpoint("get_action", {"observation": flat, "options": None})
            if not (isinstance(reply, (list, tuple)) and len(reply) == 2 and isinstance(reply[0], dict)):
                raise PolicyError(f"{self.url}: N1.6 get_action must reply [action, info], got "
                                  f"{type(reply).__name__}")
            action = reply[0]
        else:
            action = self._get_action_n15(flat)
            if not isinstance(action, dict):
                raise PolicyError(f"{self.url}: get_action replied {type(action).__name__}, "
                                  "expected the action dict")
        try:
            chunk = m.gr00t_to_libero_actions(action)
        except InputError as exc:
            raise PolicyError(f"{self.url}: {exc}") from exc
        except MALFORMED as exc:
            raise PolicyError(f"{self.url}: an action reply that is not actions "
                              f"({type(exc).__name__}: {exc})") from None
        return check_chunk(chunk, self.url)

    def _get_action_n15(self, flat: dict[str, Any]) -> Any:
        if self._api == "n1.5-robot":
            return self.call_endpoint("get_action", {"observations": flat, "config": None})
        try:
            return self.call_endpoint("get_action", flat)
        except RemoteServerError as exc:
            # N1.5 robot.py's server: get_action(observations, config). Switch once, for good,
            # unless the user pinned api=n1.5.
            if self.config.api != "auto" or ROBOT_MISSING_ARG not in str(exc):
                raise
        self._api = "n1.5-robot"
        return self.call_endpoint("get_action", {"observations": flat, "config": None})

    def close(self) -> None:
        self._drop_socket()
        self._ctx.term()


class Gr00tServer(PolicyServerBase):
    """Serves a local Policy as a GR00T policy server, N1.5 or N1.6 shaped.

    One ROUTER socket (REQ peers see a REP server), so replies can follow each peer: a request
    that carries arrays or configs is answered in its wire form, one that carries none (ping,
    get_modality_config) in the form that peer last used, else in ``wire``. ``get_action``
    also takes N1.5 ``robot.py``'s ``{"observations", "config"}`` data, JPEG video lists too."""

    protocol = "gr00t"
    MAX_PEERS_REMEMBERED = 4096  # wire forms kept per peer id (oldest forgotten first)

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 5555, *,
                 api: str = "n1.5", wire: str = codec.NPY, **kw: Any):
        if api not in ("n1.5", "n1.6"):
            raise InputError(f"unknown GR00T api {api!r}; choose one of: n1.5, n1.6")
        if wire not in codec.WIRE_FORMS:
            raise InputError(f"unknown GR00T wire form {wire!r}; choose one of: "
                             + ", ".join(codec.WIRE_FORMS))
        super().__init__(policy, host, port, **kw)
        self.api = api
        self.wire = wire
        self._zmq = require("zmq", purpose="the GR00T server")
        self._ctx = None
        self._sock = None
        self._peer_forms: dict[bytes, str] = {}
        self._endpoints = {"ping": (self._ping, False), "kill": (self._kill, False),
                           "get_action": (self._get_action, True),
                           "get_modality_config": (self._modality, False),
                           "reset": (self._reset, True)}

    # -- endpoints -------------------------------------------------------------------------
    def _ping(self) -> dict[str, str]:
        return {"status": "ok", "message": "Server is running"}

    def _kill(self) -> dict[str, str]:
        # Upstream replies nil; a map works with both upstream clients (N1.5's crashes on nil).
        self._stop.set()
        return {"status": "ok", "message": "Server is shutting down"}

    def _modality(self) -> dict[str, WireModalityConfig]:
        meta = self.policy.metadata
        cfg = libero_modality_config(api=self.api, horizon=self.served_horizon,
                                     video=meta.needs_images, privileged=tuple(meta.privileged_keys))
        if self.replan_steps < self.served_horizon:
            cfg[REPLAN] = ModalityConfig(tuple(range(self.replan_steps)), ("action",))
        return {k: WireModalityConfig(v, self.api == "n1.5") for k, v in cfg.items()}

    def _reset(self, data: Any = None) -> dict[str, Any]:
        self.call_policy("reset")
        return {}

    def _get_action(self, data: Any) -> Any:
        if not isinstance(data, dict):
            raise InputError(f"get_action data must be a map, got {type(data).__name__}")
        robot = "observations" in data  # N1.5 robot.py: get_action(observations, config)
        n16 = not robot and "observation" in data
        flat = data["observations"] if robot else data["observation"] if n16 else data
        if not isinstance(flat, dict):
            raise InputError(f"get_action {'observations' if robot else 'observation'!r} must be "
                             "a map")
        flat = codec.decode_jpeg_videos(flat)
        obs, instruction = m.gr00t_to_libero_obs(flat)
        for k, v in flat.items():
            if isinstance(k, str) and k.startswith(PRIVILEGED + "."):
                obs[k[len(PRIVILEGED) + 1:]] = v
        chunk = self.infer_chunk(obs, instruction)
        action = m.libero_to_gr00t_actions(chunk, batched=n16)
        return [action, {}] if n16 else action

    # -- loop ------------------------------------------------------------------------------
    def _bind(self) -> None:
        zmq = self._zmq
        lim = self.limits
        self._ctx = zmq.Context()
        s = self._ctx.socket(zmq.ROUTER)
        s.setsockopt(zmq.LINGER, 0)
        # Hard cap well above the soft limit: oversize-but-sane requests still get an error
        # reply; absurd ones are dropped by ZeroMQ before we hold them in memory.
        s.setsockopt(zmq.MAXMSGSIZE, 4 * self.max_message_bytes)
        # a peer that opens TCP but never completes the ZMTP greeting is dropped...
        s.setsockopt(zmq.HANDSHAKE_IVL, int(lim.header_timeout_s * 1000))
        # ...and one that stops answering pings (stalled mid-message, or gone) too
        s.setsockopt(zmq.HEARTBEAT_IVL, int(min(lim.body_timeout_s, 5.0) * 1000))
        s.setsockopt(zmq.HEARTBEAT_TIMEOUT, int(lim.body_timeout_s * 1000))
        try:
            if self.port == 0:
                s.bind(f"tcp://{self.host}:*")
            else:
                s.bind(f"tcp://{self.host}:{self.port}")
        except zmq.ZMQError as exc:  # a busy port reads like the other servers' OSError
            s.close(linger=0)
            self._ctx.term()
            raise OSError(exc.errno, str(exc)) from None
        self.port = int(s.getsockopt_string(zmq.LAST_ENDPOINT).rsplit(":", 1)[1])
        self._sock = s

    def handle(self, message: bytes, peer: bytes | None = None) -> bytes:
        """One request's bytes -> the reply's bytes (never raises)."""
        self.requests += 1
        as_string = self.api == "n1.5"
        form = self._peer_forms.get(peer, self.wire) if peer is not None else self.wire
        try:
            if len(message) > self.max_message_bytes:
                raise InputError(f"request of {len(message)} bytes exceeds the server's limit of "
                                 f"{self.max_message_bytes} bytes")
            request, spoken = codec.unpackb_form(message, max_bytes=self.max_message_bytes)
            if spoken is not None:
                form = spoken
                if peer is not None:
                    self._remember(peer, spoken)
            if not isinstance(request, dict):
                raise InputError(f"request must be a map, got {type(request).__name__}")
            if not self.token_ok(request.get("api_token")):
                self.errors += 1
                return codec.packb({"error": UNAUTHORIZED})
            endpoint = request.get("endpoint", "get_action")
            if endpoint not in self._endpoints:
                raise InputError(f"Unknown endpoint: {endpoint}")
            fn, takes_input = self._endpoints[endpoint]
            result = fn(request.get("data", {})) if takes_input else fn()
            return codec.packb(result, modality_json_as_string=as_string, form=form)
        except Exception as exc:  # upstream replies {"error": str(e)} and keeps serving
            self.errors += 1
            return codec.packb({"error": str(exc) or type(exc).__name__})

    def _remember(self, peer: bytes, form: str) -> None:
        forms = self._peer_forms
        forms.pop(peer, None)
        forms[peer] = form
        while len(forms) > self.MAX_PEERS_REMEMBERED:
            forms.pop(next(iter(forms)))

    def _serve(self) -> None:
        zmq = self._zmq
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        while not self._stop.is_set():
            if not poller.poll(100):
                continue
            try:
                frames = self._sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                continue
            # REQ peers send [id, b"", body]; anything else has no REQ envelope to answer
            if len(frames) != 3 or frames[1] != b"":
                self.requests += 1
                self.errors += 1
                continue
            peer, _, body = frames
            self._sock.send_multipart([peer, b"", self.handle(body, peer)])

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        if self._ctx is not None:
            self._ctx.term()
