"""Issue 21's upstream variants over real loopback sockets, both directions: GR00T's
msgpack-numpy wire form (Isaac-GR00T main, 2026), N1.5 ``robot.py``'s get_action(observations,
config) with JPEG video lists, metadata errors at connect, stalled clients against every server,
served chunk lengths and OpenVLA's upstream error style.

Peers are written here from each format's description (PROTOCOLS.md, issue 21); the
msgpack-numpy peer uses the ``msgpack-numpy==0.4.8`` package itself (the ``dev`` extra)."""

from __future__ import annotations

import base64
import http.client
import json
import os
import socket
import struct
import threading
import time

import msgpack
import numpy as np
import pytest

zmq = pytest.importorskip("zmq", reason="pyzmq (signvla[remote]) not installed")

from signvla.policy import codec_gr00t as codec  # noqa: E402
from signvla.policy.codec_errors import CodecError  # noqa: E402
from signvla.policy.echo import EchoPolicy, expected_chunk  # noqa: E402
from signvla.policy.gr00t import BadReplyError, Gr00tClient, Gr00tServer  # noqa: E402
from signvla.policy.remote import RemoteConfig, RemoteServerError  # noqa: E402
from signvla.policy.serving import ServerLimits, shape_chunk  # noqa: E402

pytestmark = pytest.mark.network
ACTION_KEYS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")


def libero_obs(seed=0):
    rng = np.random.default_rng(seed)
    return {"agentview_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
            "robot0_gripper_qpos": np.array([0.039, -0.039])}


def mnp_map(arr: np.ndarray) -> dict:
    """msgpack-numpy 0.4.8's array map, written from its description (bin keys)."""
    return {b"nd": True, b"type": arr.dtype.str, b"kind": b"", b"shape": list(arr.shape),
            b"data": arr.tobytes()}


class Req:
    """A bare REQ peer (what any upstream client is on the wire)."""

    def __init__(self, port):
        self.ctx = zmq.Context()
        self.s = self.ctx.socket(zmq.REQ)
        self.s.setsockopt(zmq.RCVTIMEO, 10_000)
        self.s.setsockopt(zmq.LINGER, 0)
        self.s.connect(f"tcp://127.0.0.1:{port}")

    def call(self, payload: bytes) -> bytes:
        self.s.send(payload)
        return self.s.recv()

    def close(self):
        self.s.close()
        self.ctx.term()


def flat_n15(obs, instruction="pick up the milk"):
    from signvla.policy import mapping as m

    return m.libero_to_gr00t(obs, instruction, batched=False, video_keys=("image", "wrist_image"),
                             language_key=m.GR00T_LANGUAGE_KEY)


# -- the msgpack-numpy form: byte fixtures ---------------------------------------------------
def test_msgpack_numpy_fixtures_decode_and_refuse_pickle_before_numpy():
    arr = np.arange(6, dtype="<f4").reshape(2, 3)
    for keys in ("bytes", "str"):  # use_bin_type peers send bin keys; older packers str keys
        m = mnp_map(arr)
        if keys == "str":
            m = {k.decode(): v for k, v in m.items()}
        got, form = codec.unpackb_form(msgpack.packb({"a": m}))
        assert form == codec.MNP and np.array_equal(got["a"], arr) and got["a"].dtype == "<f4"
    scalar = {b"nd": False, b"type": "<f8", b"data": struct.pack("<d", 2.5)}
    assert codec.unpackb(msgpack.packb(scalar)) == 2.5
    # kind b"O" is msgpack-numpy's pickle path: refused, data never looked at (not a pickle here)
    for bad, match in (({**mnp_map(arr), b"kind": b"O", b"data": b"not a pickle"}, "refusing kind"),
                       ({**mnp_map(arr), b"kind": b"V"}, "refusing kind"),
                       ({**mnp_map(arr), b"type": "|O"}, "refusing numpy dtype"),
                       ({**mnp_map(arr), b"type": "<c8"}, "refusing numpy dtype"),
                       ({**mnp_map(arr), b"shape": [7, 3]}, "do not fill"),
                       ({b"complex": True, b"data": "(1+2j)"}, "complex")):
        with pytest.raises(CodecError, match=match):
            codec.unpackb(msgpack.packb(bad))
    # the modality tag of that form, as_json a map (N1.6 style) or a JSON string (N1.5 style)
    tagged = {"__ModalityConfig__": True, "as_json": {"delta_indices": [0], "modality_keys": ["a"]}}
    got, form = codec.unpackb_form(msgpack.packb({"video": tagged}))
    assert form == codec.MNP and got["video"].config.modality_keys == ("a",)


def test_our_msgpack_numpy_bytes_are_msgpack_numpy_0_4_8s():
    mnp = pytest.importorskip("msgpack_numpy", reason="msgpack-numpy (dev extra) not installed")
    obj = {"video.image": np.zeros((1, 4, 4, 3), np.uint8), "s": np.float32(1.5),
           "state.x": np.ones((1, 1), np.float64), "lang": ["pick"]}
    assert codec.packb(obj, form=codec.MNP) == mnp.packb(obj)
    back = mnp.unpackb(codec.packb(obj, form=codec.MNP))
    assert back["s"] == np.float32(1.5) and back["video.image"].shape == (1, 4, 4, 3)


# -- the msgpack-numpy form over loopback, both directions -----------------------------------
@pytest.mark.parametrize("api", ["n1.5", "n1.6"])
def test_our_server_answers_a_msgpack_numpy_client_in_its_form(api):
    mnp = pytest.importorskip("msgpack_numpy", reason="msgpack-numpy (dev extra) not installed")
    echo = EchoPolicy(horizon=16)
    obs = libero_obs()
    with Gr00tServer(echo, "127.0.0.1", 0, api=api) as server:
        peer = Req(server.port)
        try:
            flat = flat_n15(obs) if api == "n1.5" else {
                k: v[None] if isinstance(v, np.ndarray) else [v] for k, v in flat_n15(obs).items()}
            data = flat if api == "n1.5" else {"observation": flat, "options": None}
            raw = peer.call(mnp.packb({"endpoint": "get_action", "data": data}))
            assert b"\xc4\x02nd" in raw and b"__ndarray_class__" not in raw  # answered as spoken
            reply = mnp.unpackb(raw)
            action = reply[0] if api == "n1.6" else reply
            chunk = np.stack([np.asarray(action[f"action.{k}"]).reshape(16) for k in ACTION_KEYS], 1)
            ref = expected_chunk(obs, "pick up the milk")
            assert np.allclose(chunk[:, :6], ref[:, :6], atol=1e-5)
            # a request without arrays from the same peer: answered in the form it last used
            cfg = msgpack.unpackb(peer.call(msgpack.packb({"endpoint": "get_modality_config"})))
            assert cfg["video"]["__ModalityConfig__"] is True and "__ModalityConfig_class__" not in cfg["video"]
        finally:
            peer.close()
        fresh = Req(server.port)  # a new peer gets the server's default (npy)
        try:
            cfg = msgpack.unpackb(fresh.call(msgpack.packb({"endpoint": "get_modality_config"})))
            assert "__ModalityConfig_class__" in cfg["video"]
        finally:
            fresh.close()
    with Gr00tServer(echo, "127.0.0.1", 0, api=api, wire=codec.MNP) as server:
        fresh = Req(server.port)
        try:
            cfg = msgpack.unpackb(fresh.call(msgpack.packb({"endpoint": "get_modality_config"})))
            assert "__ModalityConfig__" in cfg["video"]  # --gr00t-wire msgpack-numpy
        finally:
            fresh.close()


def _fake_server(handler, n):
    """A REP peer answering ``n`` requests with ``handler(request_bytes) -> reply_bytes``."""
    ctx = zmq.Context()
    rep = ctx.socket(zmq.REP)
    rep.setsockopt(zmq.LINGER, 0)
    port = rep.bind_to_random_port("tcp://127.0.0.1")
    seen = []

    def run():
        for _ in range(n):
            msg = rep.recv()
            seen.append(msg)
            rep.send(handler(msg))
        rep.close()
        ctx.term()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return port, seen, t


def test_our_client_learns_the_msgpack_numpy_form_from_a_2026_server():
    mnp = pytest.importorskip("msgpack_numpy", reason="msgpack-numpy (dev extra) not installed")

    def mc(keys, n):
        return {"__ModalityConfig__": True, "as_json": {
            "delta_indices": list(range(n)), "modality_keys": keys, "sin_cos_embedding_keys": None,
            "mean_std_embedding_keys": None, "action_configs": None}}

    config = {"video": mc(["image", "wrist_image"], 1), "state": mc(list(ACTION_KEYS), 1),
              "action": mc(list(ACTION_KEYS), 16),
              "language": mc(["annotation.human.action.task_description"], 1)}
    action = {f"action.{k}": np.full((1, 16, 1), 0.25, np.float32) for k in ACTION_KEYS}

    def handle(msg):
        req = mnp.unpackb(msg)
        if req["endpoint"] == "get_modality_config":
            return mnp.packb(config)
        return mnp.packb([action, {}])

    port, seen, t = _fake_server(handle, 2)
    client = Gr00tClient("127.0.0.1", port, RemoteConfig(timeout_s=5))
    meta = client.metadata  # connect: the config parses, api and form detected
    assert meta.extra["api"] == "n1.6" and client.wire_form == codec.MNP
    chunk = client.infer(libero_obs(), "pick up the milk")
    t.join(5)
    client.close()
    assert chunk.shape == (16, 7) and np.allclose(chunk[:, 0], 0.25)
    assert b"\xc4\x02nd" in seen[1] and b"__ndarray_class__" not in seen[1]  # spoke the server's form
    req = mnp.unpackb(seen[1])
    assert req["data"]["observation"]["video.image"].shape == (1, 1, 256, 256, 3)


def test_a_config_that_does_not_parse_fails_at_connect_naming_the_reply():
    port, _, t = _fake_server(lambda msg: msgpack.packb({"video": {"__Mystery__": True}}), 1)
    client = Gr00tClient("127.0.0.1", port, RemoteConfig(timeout_s=5))
    with pytest.raises(BadReplyError, match="bad modality config.*server replied.*__Mystery__"):
        client.metadata  # noqa: B018 - the property is the connect-time check
    t.join(5)
    client.close()


# -- N1.5 robot.py: get_action(observations, config), JPEG video lists -----------------------
def _jpeg(img):
    cv2 = pytest.importorskip("cv2", reason="opencv not installed")
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def test_our_server_accepts_robot_py_observations_and_jpeg_lists():
    echo = EchoPolicy(horizon=16)
    obs = libero_obs()
    smooth = np.zeros((256, 256, 3), np.uint8)
    smooth[:, :, 0] = np.linspace(0, 255, 256, dtype=np.uint8)[None]  # JPEG-friendly content
    smooth[:, :, 2] = 90
    obs["agentview_image"] = smooth[::-1, ::-1].copy()
    flat = flat_n15(obs)
    flat["video.image"] = [_jpeg(f) for f in flat["video.image"]]  # robot.py's encode_video
    flat["video.wrist_image"] = [_jpeg(f) for f in flat["video.wrist_image"]]
    with Gr00tServer(echo, "127.0.0.1", 0, api="n1.5") as server:
        peer = Req(server.port)
        try:
            reply = codec.unpackb(peer.call(codec.packb(
                {"endpoint": "get_action", "data": {"observations": flat, "config": None}})))
            assert reply["action.x"].shape == (16, 1)  # flat N1.5 action dict
            seen = echo.last_obs["agentview_image"]
            assert seen.shape == (256, 256, 3)
            assert np.abs(seen.astype(int) - obs["agentview_image"]).mean() < 4  # channel order kept
            # a JPEG header that claims 60000x60000 is refused before decoding
            bomb = b"\xff\xd8\xff\xc0\x00\x11\x08" + struct.pack(">HH", 60000, 60000) + b"\x03" * 10
            reply = codec.unpackb(peer.call(codec.packb({"endpoint": "get_action", "data": {
                "observations": {**flat, "video.image": [bomb]}, "config": None}})))
            assert "exceeds 4096x4096" in reply["error"]
            reply = codec.unpackb(peer.call(codec.packb({"endpoint": "get_action", "data": {
                "observations": {**flat, "video.image": [b"\xff\xd8junk"]}, "config": None}})))
            assert "JPEG" in reply["error"]
            # each key within its limits, the request not: 2 keys x 64 frames of 4096x4096 would
            # decode to 6 GiB from 33 MB (all their headers are read first)
            big = np.zeros((4096, 4096, 3), np.uint8)
            tiny_big = _jpeg(big)
            assert len(tiny_big) < 600_000
            many = {f"video.cam{k}": [tiny_big] * 64 for k in range(2)}
            t0 = time.monotonic()
            reply = codec.unpackb(peer.call(codec.packb({"endpoint": "get_action", "data": {
                "observations": {**flat, **many}, "config": None}})))
            assert "would decode to" in reply["error"] and "per request" in reply["error"]
            assert time.monotonic() - t0 < 5  # refused from the headers, nothing decoded
            # and the server still serves the honest request
            reply = codec.unpackb(peer.call(codec.packb(
                {"endpoint": "get_action", "data": {"observations": flat, "config": None}})))
            assert reply["action.x"].shape == (16, 1)
        finally:
            peer.close()


@pytest.mark.parametrize("explicit", [True, False], ids=["api=n1.5-robot", "auto"])
def test_our_client_speaks_robot_py(explicit):
    """A robot.py-shaped peer: get_action's data must be {"observations", "config"}, else it
    answers service.py's missing-argument error."""
    action = {f"action.{k}": np.full((16, 1), 0.5, np.float32) for k in ACTION_KEYS}

    def handle(msg):
        req = codec.unpackb(msg)
        if req.get("endpoint") == "get_modality_config":
            return msgpack.packb({"error": "Unknown endpoint: get_modality_config"})
        data = req["data"]
        if set(data) != {"observations", "config"}:
            return msgpack.packb({"error": "Missing required argument: observations"})
        assert data["observations"]["video.image"].shape == (1, 256, 256, 3)
        return codec.packb(action)

    port, seen, t = _fake_server(handle, 2 if explicit else 3)
    client = Gr00tClient("127.0.0.1", port, RemoteConfig(
        timeout_s=5, api="n1.5-robot" if explicit else "auto"))
    chunk = client.infer(libero_obs(), "pick up the milk")
    assert chunk.shape == (16, 7) and client.api == "n1.5-robot"
    t.join(5)
    client.close()
    assert len(seen) == (2 if explicit else 3)


# -- stalled clients: closed within the timeout, others served meanwhile ---------------------
LIMITS = ServerLimits(header_timeout_s=1.0, body_timeout_s=1.0, idle_timeout_s=2.0,
                      max_connections=4)


def _closed_within(sock, seconds):
    """Read until the server closes the connection; fails if it has not within ``seconds``."""
    sock.settimeout(seconds)
    data = b""
    while True:
        chunk = sock.recv(65536)  # raises TimeoutError if the server keeps it open too long
        if not chunk:
            return data
        data += chunk


def test_openvla_stalled_body_is_closed_and_others_are_served():
    from signvla.policy.openvla import OpenvlaClient, OpenvlaServer

    with OpenvlaServer(EchoPolicy(horizon=1), "127.0.0.1", 0, limits=LIMITS) as server:
        stalled = socket.create_connection(("127.0.0.1", server.port))
        stalled.sendall(b"POST /act HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                        b"Content-Length: 100\r\n\r\n" + b"0123456789")
        client = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        assert client.infer({**libero_obs(), "agentview_image": np.zeros((224, 224, 3), np.uint8)},
                            "pick").shape == (1, 7)  # served while the other one stalls
        client.close()
        reply = _closed_within(stalled, 10)
        assert reply.startswith(b"HTTP/1.1 408") and server.timeouts == 1
        stalled.close()
        # headers trickled forever: closed at the header deadline
        slow = socket.create_connection(("127.0.0.1", server.port))
        slow.sendall(b"POST /act HTTP/1.1\r\nHost: x\r\n")
        _closed_within(slow, 10)
        slow.close()
        # over max_connections: 503 at once, earlier connections unaffected
        idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(4)]
        extra = socket.create_connection(("127.0.0.1", server.port))
        assert _closed_within(extra, 10).startswith(b"HTTP/1.1 503")
        for s in idle + [extra]:
            s.close()


def test_openvla_upstream_error_style():
    from signvla.policy.openvla import OpenvlaClient, OpenvlaServer

    with OpenvlaServer(EchoPolicy(horizon=1), "127.0.0.1", 0, error_style="upstream") as server:
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
        conn.request("POST", "/act", body=b'{"instruction": "x"}',
                     headers={"Content-Type": "application/json"})
        r = conn.getresponse()
        assert (r.status, r.read()) == (200, b'"error"')
        conn.close()
        client = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        with pytest.raises(RemoteServerError, match='replied "error"'):
            client.act_raw({"instruction": "x"})
        client.close()


def _raw_reply(port: int, request: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(request)
        data = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                return data
            data += chunk
            head, _, body = data.partition(b"\r\n\r\n")
            n = [int(line.split(b":")[1]) for line in head.split(b"\r\n")
                 if line.lower().startswith(b"content-length:")]
            if n and len(body) >= n[0]:
                return data


def test_every_refusal_of_the_openvla_server_is_json():
    """PUT, DELETE, HEAD got http.server's HTML "501 Unsupported method" page; a client that
    reads JSON errors choked on it."""
    from signvla.policy.openvla import OpenvlaClient, OpenvlaServer

    with OpenvlaServer(EchoPolicy(horizon=1), "127.0.0.1", 0) as server:
        for method in ("PUT", "DELETE", "PATCH", "OPTIONS"):
            r = _raw_reply(server.port, f"{method} /act HTTP/1.1\r\nHost: x\r\n"
                                         f"Content-Length: 2\r\n\r\n{{}}".encode())
            head, _, body = r.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 405") and b"\r\nAllow: GET, POST" in head, r
            assert b"application/json" in head and method in json.loads(body)["error"]
        r = _raw_reply(server.port, b"FOO /act HTTP/1.1\r\nHost: x\r\n\r\n")
        head, _, body = r.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 501") and "FOO" in json.loads(body)["error"]
        r = _raw_reply(server.port, b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n")
        head, _, body = r.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 414") and "error" in json.loads(body)
        client = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        assert client.infer(libero_obs(), "pick up the milk").shape[-1] == 7  # still serving
        client.close()


def test_the_openpi_server_answers_every_plain_http_request():
    from signvla.policy.openpi import OpenpiServer

    with OpenpiServer(EchoPolicy(horizon=1), "127.0.0.1", 0) as server:
        for req in (b"POST / HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n",
                    b"DELETE /healthz HTTP/1.1\r\nHost: x\r\n\r\n"):
            head = _raw_reply(server.port, req).partition(b"\r\n\r\n")[0]
            assert head.startswith(b"HTTP/1.1 405") and b"\r\nAllow: GET" in head, head
        r = _raw_reply(server.port, b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        assert r.startswith(b"HTTP/1.1 200") and r.endswith(b"OK\n")


def _ws_handshake(port) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16))
    s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
              b"Sec-WebSocket-Key: " + key + b"\r\nSec-WebSocket-Version: 13\r\n\r\n")
    s.settimeout(5)
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert head.startswith(b"HTTP/1.1 101")
    return s


def test_openpi_stalled_handshake_and_frame_are_closed_and_others_are_served():
    pytest.importorskip("websockets", reason="websockets not installed")
    from signvla.policy.openpi import OpenpiClient, OpenpiServer

    with OpenpiServer(EchoPolicy(horizon=10), "127.0.0.1", 0, limits=LIMITS) as server:
        half = socket.create_connection(("127.0.0.1", server.port))
        half.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")  # handshake never finished
        mid = _ws_handshake(server.port)
        # a masked binary frame announcing 100 bytes, 10 sent
        mid.sendall(bytes([0x82, 0x80 | 100]) + os.urandom(4) + b"0123456789")
        client = OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        obs = {**libero_obs(), "agentview_image": np.zeros((224, 224, 3), np.uint8)}
        assert client.infer(obs, "pick").shape == (10, 7)
        client.close()
        _closed_within(half, 10)
        _closed_within(mid, 15)  # unanswered keepalive ping -> closed
        half.close()
        mid.close()


def test_gr00t_stalled_greeting_is_dropped_and_others_are_served():
    with Gr00tServer(EchoPolicy(horizon=16), "127.0.0.1", 0, limits=LIMITS) as server:
        stalled = socket.create_connection(("127.0.0.1", server.port))
        stalled.sendall(b"\xff\x00\x00\x00")  # the start of a ZMTP greeting, then nothing
        client = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        assert client.ping()
        _closed_within(stalled, 10)
        stalled.close()
        client.close()


# -- served chunk length ---------------------------------------------------------------------
def test_shape_chunk_holds_the_last_action_and_cuts_long_chunks():
    a = np.array([[0.1, 0, 0, 0, 0, 0, 1.0], [0.2, 0, 0, 0, 0, 0, -1.0]], np.float32)
    padded = shape_chunk(a, 5)
    assert padded.shape == (5, 7) and np.array_equal(padded[2:], np.repeat(a[1:], 3, 0))
    assert np.array_equal(shape_chunk(a, 1), a[:1]) and np.array_equal(shape_chunk(a, None), a)


@pytest.mark.parametrize("protocol", ["gr00t", "openpi", "openvla-oft"])
def test_served_one_step_policy_answers_upstream_length_chunks(protocol):
    """A 1-step policy (like the scripted expert) served with the protocol's default chunk:
    upstream clients get a full chunk (openpi's LIBERO client needs >= replan_steps=5); ours
    execute only the policy's own action."""
    pytest.importorskip("websockets", reason="websockets not installed")
    from signvla.policy import codec_openpi
    from signvla.policy.cli import make_server
    from signvla.rollout.policies import make_policy

    proto, variant = (protocol.split("-") + ["openvla"])[:2]
    echo = EchoPolicy(horizon=1)
    obs = {**libero_obs(), "agentview_image": np.zeros((224, 224, 3), np.uint8),
           "robot0_eye_in_hand_image": np.zeros((224, 224, 3), np.uint8)}
    with make_server(proto, echo, port=0, openvla_variant=variant) as server:
        want = {"gr00t": 16, "openpi": 10, "openvla": 8}[proto]
        assert server.served_horizon == want
        query = "?timeout=5" + ("&variant=oft" if variant == "oft" else "")
        client = make_policy(f"{proto}://127.0.0.1:{server.port}{query}")
        chunk = client.infer(obs, "pick up the milk")
        assert chunk.shape == (want, 7) and np.allclose(chunk, chunk[:1])  # held
        meta = client.metadata
        assert meta.extra["replan_steps"] == 1 and meta.action_horizon == want
        if proto == "openpi":  # what openpi's LIBERO client checks
            from websockets.sync.client import connect

            with connect(f"ws://127.0.0.1:{server.port}", compression=None) as ws:
                ws.recv()
                ws.send(codec_openpi.packb(client.build_observation(obs, "pick up the milk")))
                actions = codec_openpi.unpackb(ws.recv())["actions"]
            assert len(actions) >= 5
        getattr(client, "close", lambda: None)()
