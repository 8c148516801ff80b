"""openpi conformance over real WebSockets on loopback: our client and the official
openpi-client against our server; frames and close codes checked against the spec."""

from __future__ import annotations

import http.client
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

pytest.importorskip("websockets", reason="websockets (signvla[remote]) not installed")
from websockets.exceptions import ConnectionClosed  # noqa: E402
from websockets.sync.client import connect  # noqa: E402
from websockets.sync.server import serve  # noqa: E402

from signvla.policy import codec_openpi  # noqa: E402
from signvla.policy.base import PolicyError, hold_action  # noqa: E402
from signvla.policy.echo import EchoPolicy, expected_chunk  # noqa: E402
from signvla.policy.openpi import OpenpiClient, OpenpiServer  # noqa: E402
from signvla.policy.remote import RemoteConfig, RemoteServerError  # noqa: E402
from signvla.policy.wrappers import ChunkBroker, SafePolicy, SafetyConfig  # noqa: E402

pytestmark = [pytest.mark.network,
              # openpi-client 0.1.2 calls websockets' connect() the pre-17.1 way (upstream's)
              pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")]
REPO = Path(__file__).resolve().parents[1]


def libero_obs(seed=0, size=224):
    rng = np.random.default_rng(seed)
    return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
            "robot0_gripper_qpos": np.array([0.039, -0.039])}


@pytest.fixture
def served():
    echo = EchoPolicy(horizon=10)
    with OpenpiServer(echo, "127.0.0.1", 0) as server:
        client = OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        yield echo, server, client
        client.close()


def test_our_client_end_to_end(served):
    echo, server, client = served
    assert client.healthz()
    meta = client.metadata
    assert meta.extra["replan_steps"] == 5 and meta.action_horizon == 10 and meta.needs_images
    obs = libero_obs()
    chunk = client.infer(obs, "pick up the milk")
    assert chunk.shape == (10, 7)
    assert np.allclose(chunk, expected_chunk(obs, "pick up the milk", 10), atol=1e-6)
    assert np.array_equal(echo.last_obs["agentview_image"], obs["agentview_image"])  # 224: no resize
    client.reset()
    assert echo.resets == 1
    broker = ChunkBroker(client)
    for _ in range(7):
        broker.act(obs, "pick up the milk")
    assert broker.queries == 2  # replan_steps = 5


def test_frames_on_the_wire(served):
    echo, server, client = served
    with connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None) as ws:
        first = ws.recv(timeout=5)
        assert isinstance(first, bytes)  # metadata: one binary frame, first
        meta = msgpack.unpackb(first, strict_map_key=False)
        assert meta["signvla"]["action_horizon"] == 10
        element = client.build_observation(libero_obs(), "pick up the milk")
        ws.send(codec_openpi.packb(element))
        reply = ws.recv(timeout=5)
        assert isinstance(reply, bytes)
        raw = msgpack.unpackb(reply, strict_map_key=False)
        assert set(raw) == {"actions", "policy_timing", "server_timing"}
        assert set(raw["actions"]) == {b"__ndarray__", b"data", b"dtype", b"shape"}
        assert raw["actions"][b"dtype"] == "<f4" and tuple(raw["actions"][b"shape"]) == (10, 7)
        assert set(raw["server_timing"]) == {"infer_ms"}
        ws.send(codec_openpi.packb(element))
        second = msgpack.unpackb(ws.recv(timeout=5), strict_map_key=False)
        assert set(second["server_timing"]) == {"infer_ms", "prev_total_ms"}
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    conn.request("GET", "/healthz")
    r = conn.getresponse()
    assert r.status == 200 and r.read() == b"OK\n"
    conn.close()


def test_official_openpi_client_drives_our_server(served):
    wcp = pytest.importorskip("openpi_client.websocket_client_policy",
                              reason="openpi-client (PyPI) not installed")
    tools = pytest.importorskip("openpi_client.image_tools", reason="openpi-client not installed")
    echo, server, client = served
    official = wcp.WebsocketClientPolicy("127.0.0.1", server.port)
    assert official.get_server_metadata()["signvla"]["policy"] == "echo"
    obs = libero_obs(size=256)
    # exactly what openpi's examples/libero/main.py sends
    img = np.ascontiguousarray(obs["agentview_image"][::-1, ::-1])
    wrist = np.ascontiguousarray(obs["robot0_eye_in_hand_image"][::-1, ::-1])
    element = {
        "observation/image": tools.convert_to_uint8(tools.resize_with_pad(img, 224, 224)),
        "observation/wrist_image": tools.convert_to_uint8(tools.resize_with_pad(wrist, 224, 224)),
        "observation/state": np.concatenate([obs["robot0_eef_pos"], [np.pi, 0, 0],
                                             obs["robot0_gripper_qpos"]]),
        "prompt": "pick up the milk"}
    assert set(element) == set(client.build_observation(obs, "pick up the milk"))
    assert np.array_equal(element["observation/image"],
                          client.build_observation(obs, "x")["observation/image"])
    result = official.infer(element)
    assert result["actions"].shape == (10, 7) and len(result["actions"]) >= 5  # replan_steps
    assert result["actions"][0, 6] == 1.0
    with pytest.raises(RuntimeError, match="Error in inference server"):
        official.infer({"prompt": "no state"})  # TEXT traceback frame -> upstream's error


def test_error_reply_is_text_traceback_then_close_1011(served):
    echo, server, client = served
    for bad in (b"\xc1 garbage", codec_openpi.packb({"prompt": "no state"}),
                msgpack.packb({b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]})):
        with connect(f"ws://127.0.0.1:{server.port}", compression=None) as ws:
            ws.recv(timeout=5)
            ws.send(bad)
            text = ws.recv(timeout=5)
            assert isinstance(text, str) and text.startswith("Traceback")
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=5)
            assert ws.close_code == 1011
    with pytest.raises(RemoteServerError, match="lacks 'observation/state'"):
        client.call({"prompt": "x"})
    assert client.infer(libero_obs(), "pick").shape == (10, 7)  # reconnected, server alive
    assert server.errors == 4


def test_oversized_frame_gets_the_error_reply_and_server_lives():
    with OpenpiServer(EchoPolicy(horizon=10), "127.0.0.1", 0, max_message_bytes=128 * 1024) as server:
        client = OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        with pytest.raises(RemoteServerError, match="exceeds the server's limit"):
            client.infer(libero_obs(), "pick")  # two 224x224 images > 128 KiB
        state_only = {"observation/state": np.zeros(8), "prompt": "p"}
        assert client.call(state_only)["actions"].shape == (10, 7)  # fresh connection, alive
        # beyond 4x the limit the WebSocket layer refuses the frame unread (close 1009)
        with pytest.raises(PolicyError, match="1009"):
            client.call({**state_only, "pad": b"x" * 600_000})
        assert client.call(state_only)["actions"].shape == (10, 7)
        client.close()


def test_api_token():
    with OpenpiServer(EchoPolicy(horizon=10), "127.0.0.1", 0, api_token="tok") as server:
        with pytest.raises(PolicyError, match="cannot connect.*401"):
            OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5)).connect()
        good = OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5, api_token="tok"))
        assert good.infer(libero_obs(), "x").shape == (10, 7)
        good.close()
        wcp = pytest.importorskip("openpi_client.websocket_client_policy",
                                  reason="openpi-client (PyPI) not installed")
        official = wcp.WebsocketClientPolicy("127.0.0.1", server.port, api_key="tok")
        assert "signvla" in official.get_server_metadata()


def test_receive_timeout_against_a_hung_server():
    stop = threading.Event()

    def handler(ws):  # sends metadata, then never answers (a wedged GPU server)
        ws.send(msgpack.packb({}))
        stop.wait(10)

    with serve(handler, "127.0.0.1", 0) as hung:
        port = hung.socket.getsockname()[1]
        t = threading.Thread(target=hung.serve_forever, daemon=True)
        t.start()
        client = OpenpiClient("127.0.0.1", port, RemoteConfig(timeout_s=0.5))
        t0 = time.monotonic()
        with pytest.raises(PolicyError, match="no reply within 0.5s"):
            client.infer(libero_obs(), "x")
        assert time.monotonic() - t0 < 5 and client._ws is None  # next call reconnects
        stop.set()
        hung.shutdown()


@pytest.mark.slow
def test_server_killed_mid_episode_client_holds_and_reports(tmp_path):
    port_file = tmp_path / "port"
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    proc = subprocess.Popen([sys.executable, "-m", "signvla.cli", "serve-policy", "--protocol",
                             "openpi", "--policy", "echo", "--port", "0", "--port-file",
                             str(port_file)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not port_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)
        client = OpenpiClient("127.0.0.1", int(port_file.read_text()), RemoteConfig(timeout_s=1))
        faults = []
        robot = ChunkBroker(SafePolicy(client, SafetyConfig(retry_interval_s=0),
                                       on_error=faults.append))
        obs = libero_obs()
        assert all(robot.act(obs, "pick up the milk")[6] == 1.0 for _ in range(6))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        held = [robot.act(obs, "pick up the milk") for _ in range(5)]
        # the first 4 still come from the chunk already received; then the robot holds still
        assert np.array_equal(held[-1], hold_action(1.0)) and faults  # gripper kept closed
        assert "connection" in faults[0].error or "cannot connect" in faults[0].error
        client.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


def test_a_client_that_never_sends_frees_its_slot_after_the_idle_timeout():
    """Five silent (authenticated) clients held --max-connections forever: the server now
    closes a connection idle past ServerLimits.idle_timeout_s, as its HTTP peers do."""
    from signvla.policy.serving import ServerLimits

    with OpenpiServer(EchoPolicy(horizon=10), "127.0.0.1", 0,
                      limits=ServerLimits(idle_timeout_s=1.0, max_connections=1)) as server:
        with connect(f"ws://127.0.0.1:{server.port}", open_timeout=10) as ws:
            ws.recv(timeout=10)  # the metadata frame
            t0 = time.monotonic()
            with pytest.raises(ConnectionClosed) as ei:
                ws.recv(timeout=10)
            assert time.monotonic() - t0 < 5 and ei.value.rcvd.code == 1001
        client = OpenpiClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        assert client.infer(libero_obs(), "pick").shape == (10, 7)  # the slot is free again
        # The client itself left idle past the timeout (a user between two commands): its next
        # call reconnects at once instead of failing the first step of the new instruction.
        time.sleep(2.5)
        assert client.infer(libero_obs(), "pick").shape == (10, 7)
        assert client.connects == 2
        client.close()
