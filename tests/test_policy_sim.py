"""Issue 7's acceptance check: the scripted expert served over each protocol drives the
simulation like the expert run directly (it asks for privileged object poses through the
protocol's config/metadata; our clients send them; no images are rendered)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.sim, pytest.mark.slow, pytest.mark.network]

CASES = [("gr00t", {"api": "n1.5"}, "api=n1.5"), ("gr00t", {"api": "n1.6"}, "api=n1.6"),
         ("openpi", {}, ""), ("openvla", {}, "")]


@pytest.fixture(scope="module")
def sim():
    ev = pytest.importorskip("signvla.rollout.episode", reason="simulation suites not available")
    from signvla.errors import SignVLAError
    from signvla.sim.base import MAX_STEPS
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig

    try:
        env = make_env("object", 0, SimConfig(render=False))
        env.reset(0)
    except SignVLAError as exc:  # e.g. init states not generated in this checkout
        pytest.skip(f"object suite not ready: {exc}")
    yield ev, env, MAX_STEPS["object"]
    env.close()


def _episode(ev, env, policy, max_steps):
    actions = []
    r = ev.run_episode(env, policy, 0, max_steps=max_steps,
                       on_step=lambda o, a, n, i: actions.append(a))
    return r, np.asarray(actions)


@pytest.fixture(scope="module")
def direct(sim):
    from signvla.rollout.policies import make_policy

    ev, env, max_steps = sim
    return _episode(ev, env, make_policy("scripted"), max_steps)


@pytest.mark.parametrize("protocol,server_kw,query", CASES,
                         ids=["gr00t-n1.5", "gr00t-n1.6", "openpi", "openvla"])
def test_served_scripted_expert_succeeds_like_the_direct_one(sim, direct, protocol, server_kw, query):
    from signvla.policy.cli import make_server
    from signvla.rollout.policies import make_policy

    ev, env, max_steps = sim
    ref, ref_actions = direct
    kw = {"gr00t_api": server_kw["api"]} if protocol == "gr00t" else {}
    with make_server(protocol, make_policy("scripted"), port=0, **kw) as server:
        client = make_policy(f"{protocol}://127.0.0.1:{server.port}?timeout=10"
                             + (f"&{query}" if query else ""))
        meta = client.metadata
        assert not meta.needs_images and any("<object>" in k for k in meta.privileged_keys)
        r, actions = _episode(ev, env, client, max_steps)
        getattr(client, "close", lambda: None)()
    assert r.policy_errors == 0
    assert ref.success and r.success and r.steps == ref.steps
    # same actions up to the float32 / quaternion round trip of the wire
    assert actions.shape == ref_actions.shape
    assert np.abs(actions - ref_actions).max() < 1e-3


@pytest.mark.slow
@pytest.mark.network
def test_served_expert_on_real_libero_over_gr00t():
    """The remote path on real LIBERO: the expert served over GR00T gets the privileged
    LIBERO geometry it needs (optional keys) and carries out LIBERO-Object's butter task as
    the direct expert does."""
    libero = pytest.importorskip("signvla.sim.libero", reason="needs the sim stage")
    if not libero.libero_available():
        pytest.skip("real LIBERO is not installed (extra 'libero')")
    from signvla.policy.cli import make_server
    from signvla.rollout.episode import run_episode
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig

    env = make_env("libero_object", 6, SimConfig(render=False))
    try:
        direct = run_episode(env, make_policy("scripted"), 0, max_steps=280)
        with make_server("gr00t", make_policy("scripted"), port=0) as server:
            client = make_policy(f"gr00t://127.0.0.1:{server.port}?timeout=20")
            assert "<object>_bbox?" in client.metadata.privileged_keys
            served = run_episode(env, client, 0, max_steps=280)
            client.close()
    finally:
        env.close()
    assert direct.success and served.success and served.policy_errors == 0
    assert served.steps == direct.steps


def test_optional_privileged_keys_are_sent_where_present():
    from signvla.policy.mapping import privileged_values

    obs = {"butter_1_pos": [0, 0, 1], "butter_1_bbox": np.zeros(6), "plate_size": np.ones(3)}
    got = privileged_values(obs, ["<object>_pos", "<object>_bbox?", "<object>_qpos?", "plate_size?"])
    assert sorted(got) == ["butter_1_bbox", "butter_1_pos", "plate_size"]
    assert privileged_values({"a_pos": 1}, ["<object>_bbox?"]) == {}
    with pytest.raises(Exception, match="no observation key matches"):
        privileged_values({"a_pos": 1}, ["<object>_bbox"])


class _FailsAfter:
    """A served policy that answers ``n`` calls, then fails every one (a server going down)."""

    def __init__(self, n: int):
        from signvla.policy.echo import EchoPolicy

        self.inner, self.n, self.calls = EchoPolicy(horizon=10), n, 0

    @property
    def metadata(self):
        return self.inner.metadata

    def reset(self) -> None:
        self.inner.reset()

    def infer(self, obs, instruction):
        from signvla.policy.base import PolicyError

        self.calls += 1
        if self.calls > self.n:
            raise PolicyError("the policy process went away")
        return self.inner.infer(obs, instruction)


def test_an_evaluation_whose_server_gives_out_stops_and_keeps_what_it_finished(tmp_path):
    """The server answers the first episode, then fails: the evaluation stops with the error,
    the finished episode is kept, the one it died in is not counted as a policy failure, and a
    rerun against a healthy server goes on from there."""
    from signvla.policy.echo import EchoPolicy
    from signvla.policy.openpi import OpenpiServer
    from signvla.rollout.evaluate import EvalConfig, evaluate

    def cfg(port):
        return EvalConfig(suites=("object",), tasks=(0,), episodes=2, max_steps=30,
                          policy=f"openpi://127.0.0.1:{port}", out_dir=str(tmp_path / "ev"),
                          image_size=64)

    with OpenpiServer(_FailsAfter(3), "127.0.0.1", 0) as server:  # 30 steps / 10 = 3 calls
        res = evaluate(cfg(server.port))
    assert res.gave_out is not None and res.gave_out["init_state"] == 1
    assert "went away" in res.gave_out["error"]
    assert [e["init_state"] for e in res.episodes] == [0]
    rows = (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()
    assert len(rows) == 1
    port = server.port  # the same server name: the same evaluation, resumed
    with OpenpiServer(EchoPolicy(horizon=10), "127.0.0.1", port) as server:
        again = evaluate(cfg(port))
    assert again.gave_out is None and sorted(e["init_state"] for e in again.episodes) == [0, 1]
