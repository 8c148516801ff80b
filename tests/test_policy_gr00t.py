"""GR00T conformance over real ZeroMQ sockets on loopback: our client <-> our server, bytes
checked against the spec with an independent upstream-style encoder (msgpack + np.save)."""

from __future__ import annotations

import io
import signal
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

zmq = pytest.importorskip("zmq", reason="pyzmq (signvla[remote]) not installed")

from serving import serve_policy_subprocess  # noqa: E402
from signvla.policy.base import PolicyError, hold_action  # noqa: E402
from signvla.policy.echo import EchoPolicy, expected_chunk  # noqa: E402
from signvla.policy.gr00t import Gr00tClient, Gr00tServer  # noqa: E402
from signvla.policy.remote import RemoteConfig, RemoteServerError  # noqa: E402
from signvla.policy.wrappers import ChunkBroker, SafePolicy, SafetyConfig  # noqa: E402

pytestmark = pytest.mark.network
REPO = Path(__file__).resolve().parents[1]


def libero_obs(seed=0):
    rng = np.random.default_rng(seed)
    return {"agentview_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([0.9999, 0.0, 0.0, 0.0141]) / np.linalg.norm([0.9999, 0, 0, 0.0141]),
            "robot0_gripper_qpos": np.array([0.039, -0.039]), "milk_pos": np.array([0.1, 0.0, 0.85])}


# an upstream-style peer: GR00T's MsgSerializer written out independently of our codec
def up_encode(obj):
    if isinstance(obj, np.ndarray):
        buf = io.BytesIO()
        np.save(buf, obj, allow_pickle=False)
        return {"__ndarray_class__": True, "as_npy": buf.getvalue()}
    return obj


def up_decode(obj):
    if "__ndarray_class__" in obj:
        return np.load(io.BytesIO(obj["as_npy"]), allow_pickle=False)
    return obj


def raw_call(port, payload: bytes, timeout_ms=5000):
    ctx = zmq.Context()
    s = ctx.socket(zmq.REQ)
    s.setsockopt(zmq.RCVTIMEO, timeout_ms)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(f"tcp://127.0.0.1:{port}")
    try:
        s.send(payload)
        return msgpack.unpackb(s.recv(), object_hook=up_decode)
    finally:
        s.close()
        ctx.term()


@pytest.fixture(params=["n1.5", "n1.6"])
def served(request):
    echo = EchoPolicy(horizon=16)
    with Gr00tServer(echo, "127.0.0.1", 0, api=request.param) as server:
        client = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        yield request.param, echo, server, client
        client.close()


def test_every_endpoint_end_to_end(served):
    api, echo, server, client = served
    assert client.ping()
    cfg = client.get_modality_config()
    assert client.api == api  # detected from the wire (JSON string = N1.5, map = N1.6)
    prefix = "video." if api == "n1.5" else ""
    assert cfg["video"].modality_keys == (f"{prefix}image", f"{prefix}wrist_image")
    assert cfg["action"].delta_indices == tuple(range(16))
    assert cfg["language"].modality_keys == ("annotation.human.action.task_description",)
    obs = libero_obs()
    chunk = client.infer(obs, "pick up the milk")
    assert chunk.shape == (16, 7) and chunk.dtype == np.float32
    assert np.allclose(chunk, expected_chunk(obs, "pick up the milk"), atol=1e-5)
    # the served policy saw the LIBERO observation the client had (images rotated back)
    assert np.array_equal(echo.last_obs["agentview_image"], obs["agentview_image"])
    assert np.allclose(echo.last_obs["robot0_eef_quat"], obs["robot0_eef_quat"], atol=1e-6)
    assert echo.last_instruction == "pick up the milk"
    client.reset()
    assert echo.resets == 1
    meta = client.metadata
    assert meta.action_horizon == 16 and meta.needs_images and meta.extra["api"] == api
    assert client.kill_server()["status"] == "ok"
    assert server.wait(5)


def test_client_request_bytes_match_the_spec():
    """Capture what our client puts on the wire with a plain REP socket."""
    ctx = zmq.Context()
    rep = ctx.socket(zmq.REP)
    port = rep.bind_to_random_port("tcp://127.0.0.1")
    got = {}
    canned = {f"action.{k}": np.zeros((16, 1), np.float32)
              for k in ("x", "y", "z", "roll", "pitch", "yaw", "gripper")}

    def peer():
        for name in ("config", "action"):
            got[name] = rep.recv()
            if name == "config":
                rep.send(msgpack.packb({"error": "Unknown endpoint: get_modality_config"}))
            else:
                rep.send(msgpack.packb(canned, default=up_encode))

    t = threading.Thread(target=peer, daemon=True)
    t.start()
    client = Gr00tClient("127.0.0.1", port, RemoteConfig(timeout_s=5, api_token="s3cret", api="n1.5"))
    chunk = client.infer(libero_obs(), "pick up the milk")
    t.join(5)
    client.close()
    rep.close()
    ctx.term()
    cfg_req = msgpack.unpackb(got["config"], raw=False)
    assert cfg_req == {"endpoint": "get_modality_config", "api_token": "s3cret"}  # no "data"
    req = msgpack.unpackb(got["action"], raw=False, object_hook=up_decode)
    assert list(req) == ["endpoint", "data", "api_token"] and req["endpoint"] == "get_action"
    data = req["data"]
    assert isinstance(data["video.image"], np.ndarray) and data["video.image"].shape == (1, 256, 256, 3)
    assert np.array_equal(data["video.image"][0], libero_obs()["agentview_image"][::-1, ::-1])
    assert data["state.gripper"].shape == (1, 2) and data["state.roll"].shape == (1, 1)
    assert data["annotation.human.action.task_description"] == ["pick up the milk"]
    raw_keys = msgpack.unpackb(got["action"], raw=True)
    assert all(isinstance(k, bytes) for k in raw_keys)  # str-typed keys (raw=True shows bytes)
    assert b"\xa8endpoint" in got["action"]  # fixstr, not bin
    assert np.all(chunk[:, 6] == 1.0)  # gripper 0 -> sign(1 - 0) = +1


def test_server_speaks_to_an_upstream_style_client(served):
    api, echo, server, client = served
    obs = client.build_observation(libero_obs(), "pick up the milk")
    data = {"observation": obs, "options": None} if api == "n1.6" else obs
    # a request without "endpoint" means get_action
    reply = raw_call(server.port, msgpack.packb({"data": data}, default=up_encode))
    action = reply[0] if api == "n1.6" else reply
    if api == "n1.6":
        assert reply[1] == {} and action["action.x"].shape == (1, 16, 1)
    else:
        assert action["action.x"].shape == (16, 1)
    assert action["action.gripper"].dtype == np.float32
    assert set(np.unique(action["action.gripper"])) <= {0.0, 1.0}
    ping = raw_call(server.port, msgpack.packb({"endpoint": "ping"}))
    assert ping == {"status": "ok", "message": "Server is running"}
    cfg = msgpack.unpackb(msgpack.packb(raw_call(server.port, msgpack.packb(
        {"endpoint": "get_modality_config"}))), raw=False)
    assert cfg["video"]["__ModalityConfig_class__"] is True
    assert isinstance(cfg["video"]["as_json"], str if api == "n1.5" else dict)


def test_error_replies_keep_the_server_alive(served):
    api, echo, server, client = served
    assert raw_call(server.port, msgpack.packb({"endpoint": "nope"})) == \
        {"error": "Unknown endpoint: nope"}
    bad = raw_call(server.port, b"\xc1 not msgpack")
    assert "not valid msgpack" in bad["error"]
    forged = io.BytesIO()
    np.save(forged, np.array([object()], dtype=object), allow_pickle=True)
    evil = raw_call(server.port, msgpack.packb({"endpoint": "get_action", "data": {
        "video.image": {"__ndarray_class__": True, "as_npy": forged.getvalue()}}}))
    assert "refusing" in evil["error"] or "pickle" in evil["error"]
    missing = raw_call(server.port, msgpack.packb({"endpoint": "get_action", "data": {}}))
    assert "state" in missing["error"]
    assert raw_call(server.port, msgpack.packb([1, 2]))["error"].startswith("request must be a map")
    assert client.ping() and server.errors >= 5


def test_oversized_request_gets_an_error_and_server_lives():
    with Gr00tServer(EchoPolicy(), "127.0.0.1", 0, max_message_bytes=128 * 1024) as server:
        big = msgpack.packb({"endpoint": "ping", "data": b"x" * 200_000})
        assert "exceeds the server's limit" in raw_call(server.port, big)["error"]
        client = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=2))
        assert client.ping()
        with pytest.raises(RemoteServerError, match="exceeds"):
            client.infer(libero_obs(), "pick up the milk")  # two 256x256 images > 128 KiB
        assert client.ping()
        # beyond 4x the limit ZeroMQ drops the message unread: the client times out, recovers
        with pytest.raises(PolicyError, match="no reply"):
            client.call_endpoint("ping", b"x" * 600_000)
        assert client.ping()
        client.close()


def test_api_token_rejection():
    with Gr00tServer(EchoPolicy(), "127.0.0.1", 0, api_token="tok") as server:
        assert raw_call(server.port, msgpack.packb({"endpoint": "ping"})) == \
            {"error": "Unauthorized: Invalid API token"}
        assert raw_call(server.port, msgpack.packb({"endpoint": "ping", "api_token": "bad"})) == \
            {"error": "Unauthorized: Invalid API token"}
        anon = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        with pytest.raises(RemoteServerError, match="Unauthorized: Invalid API token"):
            anon.call_endpoint("ping", requires_input=False)
        assert not anon.ping()
        good = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5, api_token="tok"))
        assert good.ping() and good.infer(libero_obs(), "x").shape == (16, 7)
        anon.close()
        good.close()


def test_timeout_then_socket_recreation_against_a_hung_peer():
    ctx = zmq.Context()
    hung = ctx.socket(zmq.REP)  # receives, never replies: upstream's client would hang forever
    port = hung.bind_to_random_port("tcp://127.0.0.1")
    client = Gr00tClient("127.0.0.1", port, RemoteConfig(timeout_s=0.5))
    t0 = time.monotonic()
    with pytest.raises(PolicyError, match="no reply to 'ping' within 0.5s"):
        client.call_endpoint("ping", requires_input=False)
    assert time.monotonic() - t0 < 5 and client.timeouts == 1
    hung.close(linger=0)
    ctx.term()
    # a real server comes up on the same port: the re-created REQ socket works at once
    with Gr00tServer(EchoPolicy(), "127.0.0.1", port):
        assert client.ping()
    client.close()


def _serve_subprocess(tmp_path, *extra):
    return serve_policy_subprocess(tmp_path, *extra, timeout_s=60)


@pytest.mark.slow
def test_server_killed_mid_episode_client_holds_and_reports(tmp_path):
    proc, port = _serve_subprocess(tmp_path, "gr00t", "--policy", "echo")
    try:
        client = Gr00tClient("127.0.0.1", port, RemoteConfig(timeout_s=1.0))
        faults = []
        robot = ChunkBroker(SafePolicy(client, SafetyConfig(retry_interval_s=0),
                                       on_error=faults.append), n=4)
        obs = libero_obs()
        actions = [robot.act(obs, "pick up the milk") for _ in range(8)]
        assert all(a[6] == 1.0 for a in actions) and not faults
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        t0 = time.monotonic()
        held = [robot.act(obs, "pick up the milk") for _ in range(3)]
        assert time.monotonic() - t0 < 3 * 1.0 + 3  # each failed call ends within its timeout
        assert all(np.array_equal(a, hold_action(1.0)) for a in held)  # gripper kept closed
        assert len(faults) == 3 and "no reply to 'get_action' within 1s" in faults[0].error
        robot.reset()  # a new episode with the server still dead: held and reported, no raise
        assert len(faults) == 4 and "reset" in faults[-1].error
        client.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


def test_served_expert_declares_privileged_state_and_no_images():
    expert = EchoPolicy(horizon=1, needs_images=False, privileged_keys=("<object>_pos",))
    for api in ("n1.5", "n1.6"):
        with Gr00tServer(expert, "127.0.0.1", 0, api=api) as server:
            client = Gr00tClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
            meta = client.metadata
            assert not meta.needs_images and meta.privileged_keys == ("<object>_pos",)
            obs = {k: v for k, v in libero_obs().items() if not k.endswith("_image")}
            flat = client.build_observation(obs, "pick up the milk")
            assert not any(k.startswith("video.") for k in flat)
            assert np.array_equal(flat["privileged.milk_pos"], obs["milk_pos"])
            assert client.infer(obs, "pick up the milk").shape == (1, 7)
            assert np.array_equal(expert.last_obs["milk_pos"], obs["milk_pos"])
            client.close()
