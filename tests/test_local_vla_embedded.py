"""The local VLA shipped in the package (``--policy local``): its header, its suite, one episode.

The checkpoint is real (trained on scripted-expert demos in real LIBERO-Object; see its
header and docs/local_vla.md); these tests read it as a user's command does.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.policy.local_vla.embedded import HEADER_KEYS, describe, embedded_path, ship
from signvla.policy.local_vla.modeling import read_meta
from signvla.rollout.policies import check_policy_suite, make_policy, policy_suites
from signvla.sim.envs import make_env, suite_tasks

SUITE = "libero_object"  # the world the shipped policy was trained and measured in


@pytest.fixture(scope="module")
def policy():
    return make_policy("local")


def test_header_names_its_world_suite_cameras_and_measured_success():
    meta = read_meta(embedded_path())
    head = meta["shipped"]
    assert set(HEADER_KEYS) <= set(head)
    assert head["suite"] == SUITE and "real LIBERO" in head["world"]
    assert head["image_size"] == meta["config"]["image_size"] == 64
    assert head["render_quality"] == "fast"  # its demos' and its evaluation's render settings
    m = head["measured"]
    assert len(m["per_task"]) == len(suite_tasks(SUITE))
    assert sum(m["per_task"]) == m["successes"] <= m["episodes"]
    assert m["success_rate"] == pytest.approx(m["successes"] / m["episodes"])
    assert "sim eval" in m["command"] and "--policy" in m["command"]
    # it was trained on every instruction of its suite, so each one is encodable
    tasks = suite_tasks(SUITE)
    assert {t.instruction for t in tasks} <= set(meta["instructions"])
    assert str(m["successes"]) in describe(meta)


def test_policy_metadata_says_what_it_reads(policy):
    md = policy.metadata
    assert md.name == "local" and md.needs_images
    assert md.extra["image_size"] == 64 and md.extra["cameras"][0] == "agentview"
    assert md.extra["shipped"]["suite"] == SUITE
    from signvla.rollout.episode import sim_config_for

    cfg = sim_config_for(md)  # environments for it render as it was trained
    assert cfg.render_quality == "fast" and cfg.image_size == 64
    assert sim_config_for(md, render_quality="full").render_quality == "full"  # unless told


def test_suite_check_refuses_other_worlds_before_work():
    assert policy_suites("local") == (SUITE,)
    check_policy_suite("local", SUITE)
    with pytest.raises(InputError, match=f"'object'.*--suite {SUITE}"):
        check_policy_suite("local", "object")
    assert policy_suites("scripted") is None


def test_one_short_closed_loop_episode(policy):
    from signvla.rollout.episode import run_episode, sim_config_for

    env = make_env(SUITE, 0, sim_config_for(policy.metadata))
    seen: list[np.ndarray] = []
    try:
        r = run_episode(env, policy, 0, max_steps=24,
                        on_step=lambda obs, action, nxt, info: seen.append(np.array(action)))
    finally:
        env.close()
    assert r.error is None and r.policy_errors == 0 and r.steps == 24
    acts = np.stack(seen)
    assert acts.shape == (24, 7) and np.isfinite(acts).all()
    assert np.abs(acts[:, :3]).max() > 0.05  # it moves the arm (toward the object), not a no-op


def test_ship_copies_weights_and_header_and_refuses_a_short_header(tmp_path):
    src = embedded_path()
    head = read_meta(src)["shipped"]
    out = ship(src, head, tmp_path / "copy")
    assert (out / "model.pt").read_bytes() == (src / "model.pt").read_bytes()
    assert json.loads((out / "config.json").read_text())["shipped"] == head
    assert not (out / "train_state.pt").exists()
    short = {k: v for k, v in head.items() if k != "measured"}
    with pytest.raises(InputError, match="measured"):
        ship(src, short, tmp_path / "bad")
    with pytest.raises(InputError, match="image_size"):
        ship(src, {**head, "image_size": 128}, tmp_path / "bad2")


# openpi's and OpenVLA-OFT's LIBERO clients send 224 px images (openpi padded), which the
# policy shrinks back to 64 px: the server's policy does not see the camera's own picture, and
# a gripper decision on its edge may flip on it (seen on a LIBERO reset observation). The
# reference is therefore the direct policy on the observation the server decodes from the very
# request the client built (the wire codecs are lossless), which must agree to float precision.
SERVE_CASES = {"gr00t": ((), "gr00t"), "openpi": ((), "openpi"),
               "oft": (("--openvla-variant", "oft"), "openvla")}


@pytest.mark.network
@pytest.mark.slow
@pytest.mark.parametrize("case", list(SERVE_CASES))
def test_serve_policy_local_over_each_protocol(case, policy, tmp_path):
    """``serve-policy --policy local`` (a real subprocess on loopback): a client of each
    protocol gets the shipped policy's own first action for a real LIBERO observation, as
    the server decodes it from the client's request."""
    extra, protocol = SERVE_CASES[case]
    pytest.importorskip("zmq" if protocol == "gr00t" else "websockets", reason="remote extra missing")
    from serving import serve_policy_subprocess
    from signvla.policy import mapping as m
    from signvla.rollout.episode import sim_config_for

    env = make_env(SUITE, 7, sim_config_for(policy.metadata))
    try:
        obs = env.reset(0)
    finally:
        env.close()
    instruction = env.task.instruction
    proc, port = serve_policy_subprocess(tmp_path, protocol, "--policy", "local", *extra)
    try:
        client = make_policy(f"{protocol}://127.0.0.1:{port}?timeout=30"
                             + ("&variant=oft" if case == "oft" else ""))
        remote = client.infer(obs, instruction)
        if protocol == "openpi":  # what the server's policy sees: the decoded request
            seen, prompt = m.openpi_to_libero_obs(client.build_observation(obs, instruction))
        elif protocol == "openvla":
            body = client.build_body(obs, instruction)
            seen, prompt = m.openvla_to_libero_obs(body)
        else:  # GR00T's client sends the cameras as they are
            seen, prompt = obs, instruction
        getattr(client, "close", lambda: None)()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    direct = policy.infer(seen, prompt)
    assert prompt == instruction
    assert remote.shape[1] == 7 and np.isfinite(remote).all()
    np.testing.assert_allclose(remote[0], direct[0], atol=1e-4)
    if protocol != "gr00t":  # the degraded picture is the only difference from the camera's
        raw = policy.infer(obs, instruction)
        np.testing.assert_allclose(direct[0][:6], raw[0][:6], atol=0.15)


def test_plain_openvla_refuses_the_wrist_reading_policy_before_serving(capsys):
    from signvla import cli

    rc = cli.main(["serve-policy", "--json", "--protocol", "openvla", "--policy", "local",
                   "--port", "0", "--duration-s", "1"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc != 0 and out["ok"] is False
    assert "wrist camera" in out["error"] and "--openvla-variant oft" in out["error"]


@pytest.mark.sim
@pytest.mark.slow
def test_serve_runs_the_shipped_policy_on_its_control_thread():
    """``signvla serve --policy local``: the runtime is built on one thread and the robot is
    stepped on its control thread with the policy's cameras (this failed with EGL_BAD_ACCESS
    before renders released their GL context)."""
    import time

    pytest.importorskip("mediapipe", reason="the sign side needs mediapipe (extra 'vision')")
    from signvla.app.web import ServeConfig
    from signvla.app.web.state import WebApp

    app = WebApp(ServeConfig(port=0, policy="local", suite=SUITE, task=6, view_fps=1.0,
                             view_size=96))
    app.load()
    try:
        assert app.load_error is None, app.load_error
        end = time.monotonic() + 120
        while app.runtime.controller.index < 20 or app.runtime.latest_view is None:
            assert time.monotonic() < end, app.robot_state()
            assert app.runtime._control_thread.is_alive(), "the control thread died"
            time.sleep(0.2)
        assert app.robot_state()["faults"] == 0
    finally:
        app.close()


def test_demo_auto_picks_its_world_and_falls_back_without_libero(monkeypatch, capsys):
    """``demo --suite auto``: the shipped policy's own suite; where real LIBERO is missing it
    cannot run (it knows only LIBERO-Object's pictures), so the scripted expert runs in the
    tabletop suite instead, and the user is told why."""
    import signvla.sim.libero as libero
    from signvla.app.cli import resolve_demo_suite

    monkeypatch.setattr(libero, "libero_available", lambda: True)
    assert resolve_demo_suite("auto", "local") == (SUITE, "local")
    assert resolve_demo_suite("auto", "scripted") == ("libero_object", "scripted")
    assert resolve_demo_suite("object", "scripted") == ("object", "scripted")  # as asked
    monkeypatch.setattr(libero, "libero_available", lambda: False)
    assert resolve_demo_suite("auto", "local") == ("object", "scripted")
    err = capsys.readouterr().err
    assert "real LIBERO is not available" in err and "scripted expert" in err
    assert resolve_demo_suite("auto", "scripted") == ("object", "scripted")
