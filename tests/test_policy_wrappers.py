"""ChunkBroker, SafePolicy and Recorder around real (in-process) policies."""

from __future__ import annotations

import json

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.policy.base import NOOP_ACTION, PolicyError, PolicyMetadata, hold_action
from signvla.policy.echo import EchoPolicy
from signvla.policy.wrappers import ChunkBroker, Recorder, SafePolicy, SafetyConfig

OBS = {"robot0_eef_pos": np.array([0.1, -0.2, 0.9]), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
       "robot0_gripper_qpos": np.zeros(2)}


class Flaky:
    """Fails on the calls listed in ``fail_on`` (1-based), else behaves like EchoPolicy."""

    def __init__(self, fail_on: set[int], exc: type[Exception] = PolicyError):
        self.inner, self.fail_on, self.exc, self.n = EchoPolicy(horizon=4), fail_on, exc, 0

    @property
    def metadata(self) -> PolicyMetadata:
        return self.inner.metadata

    def reset(self) -> None:
        self.inner.reset()

    def infer(self, obs, instruction):
        self.n += 1
        if self.n in self.fail_on:
            raise self.exc(f"call {self.n} failed on purpose")
        return self.inner.infer(obs, instruction)


def test_broker_executes_n_of_h_then_requeries():
    echo = EchoPolicy(horizon=16)
    broker = ChunkBroker(echo, n=5)
    steps = [broker.act(OBS, "pick up the milk") for _ in range(12)]
    assert echo.calls == 3 and broker.queries == 3  # steps 0-4, 5-9, 10-11
    assert [round(float(s[2]) * 16) for s in steps] == [0, 1, 2, 3, 4] * 2 + [0, 1]
    assert steps[0].shape == (7,)


def test_broker_default_n_is_the_policys_advice_and_instruction_change_requeries():
    echo = EchoPolicy(horizon=4)
    broker = ChunkBroker(echo)
    broker.act(OBS, "pick up the milk")
    broker.act(OBS, "pick up the milk")
    assert echo.calls == 1
    a = broker.act(OBS, "put the bowl on the plate")  # new command: drop the old chunk at once
    assert echo.calls == 2 and a[6] == -1.0 and a[2] == 0.0
    broker.reset()
    assert echo.resets == 1
    broker.act(OBS, "put the bowl on the plate")
    assert echo.calls == 3
    with pytest.raises(InputError):
        ChunkBroker(echo, n=0)


def test_safe_policy_holds_with_noop_reports_and_recovers():
    clock = [0.0]
    faults = []
    safe = SafePolicy(Flaky({2, 3}), SafetyConfig(retry_interval_s=1.0), on_error=faults.append,
                      clock=lambda: clock[0])
    first = safe.infer(OBS, "pick")
    assert first.shape == (4, 7)
    held = safe.infer(OBS, "pick")  # call 2 fails
    # a hold moves nothing and keeps the gripper as the last chunk left it (never drops)
    assert np.array_equal(held, hold_action(first[-1, 6])[None]) and not safe.healthy
    assert not held[0, :6].any()
    assert len(faults) == 1 and "call 2 failed" in faults[0].error
    safe.infer(OBS, "pick")  # within the retry interval: no call, still holding
    assert safe.policy.n == 2 and safe.holds == 2
    clock[0] = 1.5
    safe.infer(OBS, "pick")  # retried: call 3 fails again
    assert safe.consecutive_failures == 2 and safe.policy.n == 3
    clock[0] = 3.0
    assert safe.infer(OBS, "pick").shape == (4, 7) and safe.healthy  # call 4 works
    assert safe.last_error.startswith("PolicyError: call 3")


def test_safe_policy_gives_up_after_limit_and_can_refuse_unexpected_errors():
    safe = SafePolicy(Flaky({1, 2, 3}), SafetyConfig(retry_interval_s=0, max_consecutive_failures=2),
                      on_error=lambda f: None)
    safe.infer(OBS, "x")
    with pytest.raises(PolicyError, match="giving up after 2"):
        safe.infer(OBS, "x")
    strict = SafePolicy(Flaky({1}, exc=KeyError), SafetyConfig(hold_on_any_error=False),
                        on_error=lambda f: None)
    with pytest.raises(KeyError):
        strict.infer(OBS, "x")
    lenient = SafePolicy(Flaky({1}, exc=KeyError), on_error=lambda f: None)
    assert np.array_equal(lenient.infer(OBS, "x"), NOOP_ACTION[None])
    with pytest.raises(InputError):
        SafetyConfig(retry_interval_s=-1)


def test_safe_policy_rejects_bad_chunks_as_failures():
    class Bad(EchoPolicy):
        def infer(self, obs, instruction):
            return np.full((2, 7), np.nan)

    safe = SafePolicy(Bad(), on_error=lambda f: None)
    assert np.array_equal(safe.infer(OBS, "x"), NOOP_ACTION[None])
    assert "NaN" in safe.last_error


def test_recorder_writes_one_json_line_per_call(tmp_path):
    path = tmp_path / "rec" / "calls.jsonl"
    obs = dict(OBS, agentview_image=np.zeros((8, 8, 3), np.uint8))
    with Recorder(Flaky({2}), path) as rec:
        rec.infer(obs, "pick up the milk")
        with pytest.raises(PolicyError):
            rec.infer(obs, "pick up the milk")
        rec.reset()
        rec.infer(obs, "pick up the milk")
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert len(lines) == 3 == len(rec.records)
    assert lines[0]["obs"]["agentview_image"] == {"image_shape": [8, 8, 3]}
    assert lines[0]["obs"]["robot0_eef_pos"] == [0.1, -0.2, 0.9]
    assert np.asarray(lines[0]["chunk"]).shape == (4, 7) and lines[0]["error"] is None
    assert lines[1]["chunk"] is None and "call 2 failed" in lines[1]["error"]
    assert (lines[2]["episode"], lines[2]["step"]) == (1, 0)
    assert all(r["latency_ms"] >= 0 for r in lines)


def test_safe_policy_call_timeout_holds_without_piling_up_calls():
    import threading

    release = threading.Event()

    class Slow(EchoPolicy):
        def __init__(self):
            super().__init__(horizon=2)
            self.started = 0

        def infer(self, obs, instruction):
            self.started += 1
            if self.started == 1:
                release.wait(10)  # the first call hangs until released
            return super().infer(obs, instruction)

    slow = Slow()
    faults = []
    safe = SafePolicy(slow, SafetyConfig(call_timeout_s=0.05, retry_interval_s=0),
                      on_error=faults.append)
    assert np.array_equal(safe.infer(OBS, "pick"), NOOP_ACTION[None])
    assert "call_timeout_s" in faults[0].error
    for _ in range(3):  # still running: hold, start nothing new, count nothing new
        assert np.array_equal(safe.infer(OBS, "pick"), NOOP_ACTION[None])
    assert slow.started == 1 and len(faults) == 1
    release.set()
    safe._pending.result(10)  # let the hung call finish (its answer is dropped)
    chunk = safe.infer(OBS, "pick")
    assert chunk.shape == (2, 7) and slow.started == 2 and safe.healthy
    safe.close()
    with pytest.raises(InputError):
        SafetyConfig(call_timeout_s=0)


@pytest.mark.parametrize("reply,said", [
    ("abc", "not an array of numbers"), ([[0.5] * 7, [0.5] * 3], "not an array of numbers"),
    ({"a": 1}, "not an array of numbers"), (np.full((2000, 7), 0.1), "at most 1024"),
    (np.full((4, 7), 1e6), "far outside"), (np.zeros((4, 5)), "shape"),
    (np.full((4, 7), np.nan), "NaN"),
])
def test_a_reply_that_is_not_actions_is_a_policy_error(reply, said):
    """What a remote server may send back: each is a PolicyError naming the source (the robot
    holds), never a raw ValueError / TypeError that ends the run, and never executed."""
    from signvla.policy.base import check_chunk

    with pytest.raises(PolicyError, match=said):
        check_chunk(reply, "openpi://127.0.0.1:1")


def test_overshoot_is_clipped_but_normalised_range_kept():
    from signvla.policy.base import check_chunk

    a = check_chunk(np.array([[1.2, -1.1, 0, 0, 0, 0, 1]]), "p")
    assert a.max() == 1.0 and a.min() == -1.0
