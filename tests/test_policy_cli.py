"""Policy names, remote addresses and ``signvla serve-policy``."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from signvla import cli
from signvla.errors import InputError
from signvla.policy.echo import EchoPolicy
from signvla.policy.remote import RemoteConfig, is_loopback, parse_address
from signvla.rollout.policies import make_policy, policy_names


def test_policy_names_and_bad_names():
    assert isinstance(make_policy("echo"), EchoPolicy)
    assert {"scripted", "echo", "gr00t://HOST:PORT", "openpi://HOST:PORT",
            "openvla://HOST:PORT"} <= set(policy_names())
    with pytest.raises(KeyError, match="unknown policy 'nope'; choose one of: scripted"):
        make_policy("nope")


def test_remote_names_build_clients_without_connecting():
    pytest.importorskip("zmq", reason="pyzmq not installed")
    g = make_policy("gr00t://127.0.0.1:5999?api=n1.6&timeout=2.5&replan=8")
    assert type(g).__name__ == "Gr00tClient" and g.config.api == "n1.6"
    assert g.config.timeout_s == 2.5 and g.config.replan_steps == 8
    g.close()
    o = make_policy("openvla://localhost?variant=oft&unnorm_key=libero_object")
    assert o.port == 8000 and o.oft and o.config.unnorm_key == "libero_object"
    p = make_policy("openpi://10.1.2.3:8001")
    assert p.url == "openpi://10.1.2.3:8001"


def test_address_parsing_errors_name_the_problem():
    with pytest.raises(InputError, match="unknown remote policy scheme"):
        parse_address("grpc://h:1")
    with pytest.raises(InputError, match="no host"):
        parse_address("gr00t://:5555")
    with pytest.raises(InputError, match="unknown option 'colour'"):
        parse_address("gr00t://h:1?colour=red")
    with pytest.raises(InputError, match="bad value 'soon'"):
        parse_address("gr00t://h:1?timeout=soon")
    with pytest.raises(InputError, match="unknown GR00T api 'n2'"):
        parse_address("gr00t://h:1?api=n2")
    with pytest.raises(InputError, match="timeout_s must be > 0"):
        RemoteConfig(timeout_s=0)
    a = parse_address("gr00t://[::1]:7000?token=abc")
    assert a.host == "::1" and a.port == 7000 and a.config.token == "abc"
    assert "abc" not in a.url  # tokens stay out of names that get logged


def test_token_from_environment(monkeypatch):
    monkeypatch.setenv("SIGNVLA_API_TOKEN", "from-env")
    assert RemoteConfig().token == "from-env"
    assert RemoteConfig(api_token="explicit").token == "explicit"


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("127.5.0.1") and is_loopback("localhost")
    assert is_loopback("::1") and not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


def test_non_loopback_bind_without_token_is_refused(capsys):
    rc = cli.main(["serve-policy", "--protocol", "openvla", "--policy", "echo", "--host",
                   "0.0.0.0", "--port", "0", "--duration-s", "0.1"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "refusing to serve" in err and "--api-token" in err


def test_unknown_policy_is_a_clean_cli_error(capsys):
    rc = cli.main(["serve-policy", "--protocol", "gr00t", "--policy", "nope", "--port", "0"])
    assert rc == 1 and "choose one of" in capsys.readouterr().err


@pytest.mark.network
@pytest.mark.parametrize("protocol", ["gr00t", "openpi", "openvla"])
def test_serve_policy_command_serves_and_reports(protocol, tmp_path, capsys):
    pytest.importorskip("zmq" if protocol == "gr00t" else "websockets", reason="remote extra missing")
    port_file = tmp_path / "port"
    result = {}

    def run():
        result["rc"] = cli.main(["serve-policy", "--json", "--protocol", protocol, "--policy",
                                 "echo", "--port", "0", "--port-file", str(port_file),
                                 "--duration-s", "1.5"])

    t = threading.Thread(target=run)
    t.start()
    for _ in range(300):
        if port_file.exists():
            break
        t.join(0.01)
    port = int(port_file.read_text())
    client = make_policy(f"{protocol}://127.0.0.1:{port}?timeout=5")
    obs = {"agentview_image": np.zeros((224, 224, 3), np.uint8),
           "robot0_eye_in_hand_image": np.zeros((224, 224, 3), np.uint8),
           "robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([1.0, 0, 0, 0]),
           "robot0_gripper_qpos": np.zeros(2)}
    assert client.infer(obs, "pick up the milk").shape[1] == 7
    getattr(client, "close", lambda: None)()
    t.join(10)
    assert result["rc"] == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["ok"] and out["protocol"] == protocol and out["port"] == port
    assert out["requests"] >= 1 and out["errors"] == 0


@pytest.mark.network
def test_servers_chain_into_a_protocol_bridge():
    """openpi client -> our openpi server serving a gr00t:// client -> our GR00T server (echo):
    any policy name can be served, remote ones too."""
    pytest.importorskip("zmq", reason="pyzmq not installed")
    pytest.importorskip("websockets", reason="websockets not installed")
    from signvla.policy.cli import make_server
    from signvla.policy.echo import expected_chunk

    echo = EchoPolicy(horizon=16)
    with make_server("gr00t", echo, port=0, gr00t_api="n1.6") as g:
        bridge_policy = make_policy(f"gr00t://127.0.0.1:{g.port}?timeout=5")
        with make_server("openpi", bridge_policy, port=0) as o:
            client = make_policy(f"openpi://127.0.0.1:{o.port}?timeout=10")
            obs = {"agentview_image": np.full((224, 224, 3), 7, np.uint8),
                   "robot0_eye_in_hand_image": np.zeros((224, 224, 3), np.uint8),
                   "robot0_eef_pos": np.array([0.2, -0.3, 0.9]),
                   "robot0_eef_quat": np.array([1.0, 0, 0, 0]),
                   "robot0_gripper_qpos": np.array([0.02, -0.02])}
            chunk = client.infer(obs, "pick up the milk")
            assert chunk.shape == (16, 7) and client.metadata.action_horizon == 16
            assert np.allclose(chunk, expected_chunk(obs, "pick up the milk"), atol=1e-5)
            assert np.array_equal(echo.last_obs["agentview_image"], obs["agentview_image"])
            client.close()
        bridge_policy.close()
