"""Our clients against upstream servers: openpi's own WebsocketPolicyServer (packaged on PyPI
as ``openpi-server``) and an OpenVLA server in ``vla-scripts/deploy.py``'s exact serving layout
(FastAPI + uvicorn + ``json_numpy.patch()`` + ``JSONResponse``, no model). Skipped, with the
reason, when those packages are absent."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from signvla.policy.base import PolicyError
from signvla.policy.remote import RemoteConfig, free_port

pytestmark = [pytest.mark.network,
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def libero_obs(size=256):
    rng = np.random.default_rng(0)
    return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
            "robot0_gripper_qpos": np.array([0.039, -0.039])}


class LiberoLikePolicy:
    """An openpi BasePolicy (``infer(obs) -> dict``) checking the LIBERO inputs it is sent."""

    def __init__(self):
        self.seen = []

    def infer(self, obs):
        self.seen.append(obs)
        assert obs["observation/image"].shape == (224, 224, 3)
        assert obs["observation/state"].shape == (8,)
        actions = np.zeros((10, 7), np.float32)
        actions[:, 0] = np.arange(10) / 10
        actions[:, 6] = 1.0 if "pick" in obs["prompt"] else -1.0
        return {"actions": actions}

    def reset(self):
        pass


def test_our_openpi_client_against_upstream_websocket_policy_server():
    ops = pytest.importorskip("openpi_server", reason="openpi-server (PyPI) not installed")
    from signvla.policy.openpi import OpenpiClient
    from signvla.policy.remote import RemoteServerError

    policy = LiberoLikePolicy()
    port = free_port()
    server = ops.WebsocketPolicyServer(policy, host="127.0.0.1", port=port,
                                       metadata={"robot": "libero"})
    loop_box = {}

    def run():
        import asyncio

        loop = asyncio.new_event_loop()
        loop_box["loop"] = loop
        loop_box["task"] = loop.create_task(server.run())
        # The server task is cancelled at teardown; whatever it raises then is expected.
        with contextlib.suppress(BaseException):
            loop.run_until_complete(loop_box["task"])

    t = threading.Thread(target=run, daemon=True)
    t.start()
    client = OpenpiClient("127.0.0.1", port, RemoteConfig(timeout_s=5, connect_timeout_s=5))
    for _ in range(100):  # until the upstream server listens
        if client.healthz():
            break
        time.sleep(0.05)
    try:
        meta = client.metadata
        assert meta.extra["server_metadata"] == {"robot": "libero"} and meta.needs_images
        chunk = client.infer(libero_obs(), "pick up the milk")
        assert chunk.shape == (10, 7) and np.allclose(chunk[:, 0], np.arange(10) / 10)
        assert chunk[0, 6] == 1.0
        sent = policy.seen[-1]
        assert set(sent) == {"observation/image", "observation/wrist_image", "observation/state",
                             "prompt"}
        client.reset()  # upstream announces no ctrl: nothing is sent
        assert len(policy.seen) == 1
        bad = {k: v for k, v in libero_obs(224).items() if k != "robot0_eef_quat"}
        with pytest.raises(PolicyError, match="robot0_eef_quat"):
            client.infer(bad, "x")  # caught on our side before sending
        with pytest.raises(RemoteServerError, match="Traceback|AssertionError"):
            client.call({"prompt": "x"})  # upstream's TEXT traceback + close 1011
        assert client.infer(libero_obs(), "put it down")[0, 6] == -1.0  # reconnected
    finally:
        client.close()
        loop = loop_box.get("loop")
        if loop is not None:
            loop.call_soon_threadsafe(loop_box["task"].cancel)
        t.join(5)


DEPLOY_LAYOUT = r'''
# vla-scripts/deploy.py's serving path with the model replaced by a fixed function.
import json_numpy
json_numpy.patch()
import json, sys, logging, traceback
from typing import Any, Dict
import numpy as np
import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse

OFT = sys.argv[2] == "oft"

def predict_action(payload: Dict[str, Any]):
    try:
        if double_encode := "encoded" in payload:
            assert len(payload.keys()) == 1, "Only uses encoded payload!"
            payload = json.loads(payload["encoded"])
        instruction = payload["instruction"]
        image = payload["full_image" if OFT else "image"]
        assert image.dtype == np.uint8 and image.shape == (224, 224, 3), image.shape
        action = np.array([0.1, 0, 0, 0, 0, 0, 0.0 if "pick" in instruction else 1.0],
                          dtype=np.float32)
        if OFT:
            assert payload["state"].shape == (8,) and payload["wrist_image"].shape == (224, 224, 3)
            action = [action.copy() for _ in range(8)]
        if double_encode:
            return JSONResponse(json_numpy.dumps(action))
        return JSONResponse(action)
    except:  # noqa: E722  (upstream's behaviour: log, reply the string "error")
        logging.error(traceback.format_exc())
        return "error"

app = FastAPI()
app.post("/act")(predict_action)
uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
'''


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["openvla", "oft"])
def test_our_openvla_client_against_the_deploy_py_layout(variant, tmp_path):
    pytest.importorskip("fastapi", reason="fastapi not installed")
    pytest.importorskip("uvicorn", reason="uvicorn not installed")
    pytest.importorskip("json_numpy", reason="json-numpy not installed")
    from signvla.policy.openvla import OpenvlaClient
    from signvla.policy.remote import RemoteServerError

    script = tmp_path / "deploy_layout.py"
    script.write_text(DEPLOY_LAYOUT)
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(script), str(port), variant],
                            env=dict(os.environ), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        client = OpenvlaClient("127.0.0.1", port, RemoteConfig(timeout_s=5, variant=variant))
        deadline = time.monotonic() + 60
        while True:  # until uvicorn listens
            try:
                chunk = client.infer(libero_obs(), "pick up the milk")
                break
            except PolicyError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
                time.sleep(0.1)
        assert chunk.shape == ((8, 7) if variant == "oft" else (1, 7))
        assert np.all(chunk[:, 6] == 1.0) and np.allclose(chunk[:, 0], 0.1)  # 0 -> close
        assert client.infer(libero_obs(), "put it down")[0, 6] == -1.0  # 1 -> open
        assert client.metadata.action_horizon == (8 if variant == "oft" else 1)  # /metadata 404
        body = client.build_body(libero_obs(), "x")
        if variant == "oft":
            del body["state"]
        else:
            body["image"] = body["image"][:100]
        with pytest.raises(RemoteServerError, match='replied "error"'):
            client.act_raw(body)  # upstream's failure reply: status 200, the string "error"
        client.reset()  # upstream has no /reset: nothing sent (no metadata says so)
        client.close()
    finally:
        proc.terminate()
        proc.wait(10)
