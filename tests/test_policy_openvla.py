"""OpenVLA REST conformance over real HTTP on loopback: json-numpy bodies, upstream-style
clients (json-numpy + POST /act), proper HTTP errors from our server, upstream's "error"."""

from __future__ import annotations

import base64
import http.client
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from signvla.policy import codec_jsonnumpy
from signvla.policy.base import PolicyError, PolicyMetadata
from signvla.policy.echo import EchoPolicy, expected_chunk
from signvla.policy.openvla import OpenvlaClient, OpenvlaServer
from signvla.policy.remote import RemoteConfig, RemoteServerError

pytestmark = pytest.mark.network


def libero_obs(seed=0, size=224):
    rng = np.random.default_rng(seed)
    return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
            "robot0_gripper_qpos": np.array([0.039, -0.039])}


class ImageOnly:
    """What a plain OpenVLA model sees: image + instruction; gripper closes on a bright image."""

    metadata = PolicyMetadata(name="image-only", action_horizon=8)

    def reset(self):
        pass

    def infer(self, obs, instruction):
        bright = float(np.asarray(obs["agentview_image"]).mean()) > 127
        chunk = np.zeros((8, 7), np.float32)
        chunk[:, 0] = len(instruction) / 100
        chunk[:, 6] = 1.0 if bright else -1.0
        return chunk


def post(port, path, body: bytes, headers=None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request("POST", path, body=body, headers={"Content-Type": "application/json",
                                                       **(headers or {})})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


@pytest.fixture(params=["openvla", "oft"])
def served(request):
    echo = EchoPolicy(horizon=8)
    with OpenvlaServer(echo, "127.0.0.1", 0, variant=request.param) as server:
        client = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5,
                                                                      variant=request.param))
        yield request.param, echo, server, client
        client.close()


def test_end_to_end(served):
    variant, echo, server, client = served
    obs = libero_obs()
    chunk = client.infer(obs, "pick up the milk")
    want = expected_chunk(obs, "pick up the milk", 8)
    assert chunk.shape == ((8, 7) if variant == "oft" else (1, 7))
    assert np.allclose(chunk, want[: len(chunk)], atol=1e-6)
    assert np.array_equal(echo.last_obs["agentview_image"], obs["agentview_image"])
    if variant == "oft":
        assert np.allclose(echo.last_obs["robot0_eef_pos"], obs["robot0_eef_pos"])
    meta = client.metadata
    assert meta.action_horizon == (8 if variant == "oft" else 1)
    assert meta.extra["replan_steps"] == meta.action_horizon
    client.reset()
    assert echo.resets == 1


@pytest.mark.parametrize("variant", ["openvla", "oft"])
def test_upstream_style_request_and_reply_bytes(variant):
    server = OpenvlaServer(ImageOnly(), "127.0.0.1", 0, variant=variant).start()
    img = np.full((224, 224, 3), 200, np.uint8)
    body = {"image": img, "instruction": "do something", "unnorm_key": "libero_object"}
    if variant == "oft":
        body = {"full_image": img, "wrist_image": img, "state": np.zeros(8), "instruction": "x"}
    status, data = post(server.port, "/act", codec_jsonnumpy.dumps(body).encode())
    assert status == 200
    reply = json.loads(data)
    if variant == "oft":  # a list of 8 encoded (7,) arrays, like OFT's get_vla_action
        assert isinstance(reply, list) and len(reply) == 8
        one = reply[0]
    else:  # the bare encoded array
        one = reply
    assert set(one) == {"__numpy__", "dtype", "shape"} and one["shape"] == [7]
    assert one["dtype"] == "<f4"
    action = np.frombuffer(base64.b64decode(one["__numpy__"]), "<f4")
    assert action[6] == 0.0  # LIBERO +1 (close) is OpenVLA's 0 on the wire
    # the "encoded" (double-encoded) form gets a double-encoded reply
    status, data = post(server.port, "/act",
                        json.dumps({"encoded": codec_jsonnumpy.dumps(body)}).encode())
    assert status == 200 and isinstance(json.loads(data), str)
    again = np.asarray(codec_jsonnumpy.loads(json.loads(data)), np.float32).reshape(-1, 7)[0]
    assert np.array_equal(again, action)
    server.stop()


def test_with_the_json_numpy_package_as_upstream_clients_do():
    jn = pytest.importorskip("json_numpy", reason="json-numpy (PyPI) not installed")
    with OpenvlaServer(ImageOnly(), "127.0.0.1", 0) as server:
        # deploy.py's documented client: json={"image": np.zeros((256,256,3)), "instruction": ...}
        body = {"image": np.zeros((256, 256, 3), np.uint8), "instruction": "do something"}
        status, data = post(server.port, "/act", jn.dumps(body).encode())
        assert status == 200
        action = np.asarray(jn.loads(data))
        assert action.shape == (7,) and action[6] == 1.0  # dark image -> LIBERO -1 -> 1 on wire


def test_http_errors_and_server_keeps_serving(served):
    variant, echo, server, client = served
    cases = [
        (b"{not json", 400, "not valid JSON"),
        (b"[1, 2]", 400, "JSON object"),
        (json.dumps({"__numpy__": "AAAA", "dtype": "|O", "shape": [1]}).encode(), 400, "refusing"),
        (json.dumps({"image": 1}).encode(), 422, "instruction"),
        (codec_jsonnumpy.dumps({"image": np.zeros((4, 4), np.uint8), "instruction": "x"}).encode(),
         422, "uint8 HxWx3"),
        (codec_jsonnumpy.dumps({"instruction": "x"}).encode(), 500, "echo policy needs"),
    ]
    for body, status, msg in cases:
        got, data = post(server.port, "/act", body)
        assert got == status, (body[:40], data)
        assert msg in json.loads(data)["error"]
    got, data = post(server.port, "/nope", b"{}")
    assert got == 404 and "POST /act" in json.loads(data)["error"]
    assert client.infer(libero_obs(), "pick").shape[1] == 7  # still serving
    with pytest.raises(RemoteServerError, match="HTTP 500"):
        client.act_raw({"instruction": "x"})


def test_oversized_body_gets_413():
    with OpenvlaServer(EchoPolicy(), "127.0.0.1", 0, max_message_bytes=64 * 1024) as server:
        got, data = post(server.port, "/act", b" " * 100_000)
        assert got == 413 and "exceeds the server's limit" in json.loads(data)["error"]
        client = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5))
        with pytest.raises(RemoteServerError, match="413"):
            client.infer(libero_obs(), "pick")  # a 224x224 image in base64 > 64 KiB
        assert client.metadata.name.startswith("openvla://")


def test_api_token():
    with OpenvlaServer(EchoPolicy(), "127.0.0.1", 0, api_token="tok") as server:
        body = codec_jsonnumpy.dumps({"image": np.zeros((8, 8, 3), np.uint8), "instruction": "x"})
        got, data = post(server.port, "/act", body.encode())
        assert got == 401 and json.loads(data) == {"error": "Unauthorized: Invalid API token"}
        got, _ = post(server.port, "/act", body.encode(), {"Authorization": "Bearer wrong"})
        assert got == 401
        with pytest.raises(RemoteServerError, match="401"):
            OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5)).infer(libero_obs(), "x")
        good = OpenvlaClient("127.0.0.1", server.port, RemoteConfig(timeout_s=5, api_token="tok"))
        assert good.infer(libero_obs(), "x").shape == (1, 7)


class _UpstreamFailure(BaseHTTPRequestHandler):
    """Stands in for upstream deploy.py on failure: status 200, body the JSON string "error"."""

    def log_message(self, *a):
        pass

    def do_POST(self):
        self.rfile.read(int(self.headers["Content-Length"]))
        body = b'"error"'
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        self.send_response(404)
        self.send_header("Content-Length", "0")
        self.end_headers()


def test_upstream_error_string_is_an_error():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _UpstreamFailure)
    t = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    t.start()
    try:
        client = OpenvlaClient("127.0.0.1", httpd.server_address[1], RemoteConfig(timeout_s=5))
        assert client.metadata.action_horizon == 1  # no /metadata upstream: defaults
        with pytest.raises(RemoteServerError, match='replied "error"'):
            client.infer(libero_obs(), "pick up the milk")
    finally:
        httpd.shutdown()
        httpd.server_close()


@pytest.mark.slow
def test_server_killed_mid_episode_client_holds_and_reports(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from signvla.policy.base import hold_action
    from signvla.policy.wrappers import ChunkBroker, SafePolicy, SafetyConfig

    port_file = tmp_path / "port"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    proc = subprocess.Popen([sys.executable, "-m", "signvla.cli", "serve-policy", "--protocol",
                             "openvla", "--openvla-variant", "oft", "--policy", "echo", "--port",
                             "0", "--port-file", str(port_file)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not port_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)
        client = OpenvlaClient("127.0.0.1", int(port_file.read_text()),
                               RemoteConfig(timeout_s=1, variant="oft"))
        faults = []
        robot = ChunkBroker(SafePolicy(client, SafetyConfig(retry_interval_s=0),
                                       on_error=faults.append))
        obs = libero_obs()
        assert all(robot.act(obs, "pick up the milk")[6] == 1.0 for _ in range(16))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        held = [robot.act(obs, "pick up the milk") for _ in range(3)]
        # held still with the gripper as the last chunk left it (closed): nothing is dropped
        assert all(np.array_equal(a, hold_action(1.0)) for a in held) and len(faults) == 3
        assert "openvla://" in faults[0].error
        client.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


def test_dead_server_is_a_policy_error():
    with OpenvlaServer(EchoPolicy(), "127.0.0.1", 0) as server:
        port = server.port
    client = OpenvlaClient("127.0.0.1", port, RemoteConfig(timeout_s=1))
    with pytest.raises(PolicyError, match="failed|lost"):
        client.infer(libero_obs(), "x")
