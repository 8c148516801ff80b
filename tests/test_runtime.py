"""The sign-to-robot runtime's control side on the real simulator: instruction hold/replace,
STOP preemption timing in control steps, and a policy server dying mid-run."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from serving import serve_policy_subprocess
from signvla.app.runtime import (
    InstructionSlot,
    LiveRuntime,
    RobotController,
    RuntimeConfig,
    hold_action,
)

pytest.importorskip("robosuite", reason="the runtime tests drive the robosuite tabletop suite")
pytestmark = pytest.mark.sim

BUTTER = "pick up the butter and place it in the basket"
MILK = "pick up the milk and place it in the basket"


@pytest.fixture(scope="module")
def env():
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig

    e = make_env("object", 6, SimConfig(render=False))
    yield e
    e.close()


def _controller(env, policy=None, **cfg):
    from signvla.rollout.policies import make_policy

    c = RobotController(env, policy or make_policy("scripted"), InstructionSlot(),
                        RuntimeConfig(**cfg))
    c.reset(0)
    return c


def _eef(c) -> np.ndarray:
    return np.asarray(c.obs["robot0_eef_pos"], float).copy()


def test_waits_then_idles_until_an_instruction_is_confirmed(env):
    c = _controller(env)
    start = _eef(c)
    modes = [c.step().mode for _ in range(20)]
    assert modes == ["wait"] * 10 + ["idle"] * 10
    assert np.linalg.norm(_eef(c) - start) < 0.005  # nothing moves without an instruction


def test_instruction_holds_until_a_new_one_replaces_it(env):
    c = _controller(env, wait_steps=0)
    c.slot.set(BUTTER, 0.0)
    first = [c.step() for _ in range(25)]
    assert all(s.mode == "act" and s.instruction == BUTTER for s in first)
    c.slot.set(MILK, 1.0)
    nxt = c.step()
    assert nxt.mode == "act" and nxt.instruction == MILK  # replaced on the very next step
    assert c.steps_on_instruction == 1
    assert all(s.instruction == MILK for s in [c.step() for _ in range(5)])


def test_scripted_expert_completes_the_confirmed_instruction(env):
    c = _controller(env)
    for _ in range(12):
        c.step()
    c.slot.set(BUTTER, 0.6)
    for _ in range(280):
        if c.step().success:
            break
    assert c.steps[-1].success
    assert c.first_action_step[c.slot.get().version] == 12  # acts on the first step after


def test_stop_holds_the_arm_on_the_next_control_step(env):
    c = _controller(env, wait_steps=0)
    c.slot.set(BUTTER, 0.0)
    for _ in range(15):  # well into the reach: the arm is moving
        c.step()
    assert np.linalg.norm(c.steps[-1].action[:3]) > 0.05
    at_stop = _eef(c)
    last_gripper = c.steps[-1].action[6]
    stop_at = c.index
    c.slot.stop(1.0)
    after, pos = [], []
    for _ in range(12):
        after.append(c.step())
        pos.append(_eef(c))
    assert after[0].index == stop_at and after[0].mode == "stop-hold"  # 0 steps of delay
    assert all(s.mode == "stop-hold" for s in after)
    # no rotation, the gripper as it was (a held object stays held), translation only a brake
    assert all(np.allclose(s.action[3:6], 0) and s.action[6] == last_gripper for s in after)
    assert c.slot.get().instruction is None  # the instruction is discarded
    dist = np.linalg.norm(np.asarray(pos) - at_stop, axis=1)
    # Measured: passive zero-delta holding coasts 12 mm; the anchored brake peaks at ~6 mm
    # and settles back to ~3 mm of the point where STOP arrived.
    assert dist.max() < 0.010, dist
    assert dist[-1] < 0.005, dist


def test_stop_arriving_while_the_policy_thinks_wins(env):
    """STOP committed by the sign side during a (slow) policy call: the chunk it returns is
    not applied."""
    from signvla.rollout.policies import make_policy

    inner = make_policy("scripted")

    class StopsDuringInference:
        metadata = inner.metadata

        def __init__(self):
            self.slot = None
            self.calls = 0

        def reset(self):
            inner.reset()

        def infer(self, obs, instruction):
            self.calls += 1
            if self.calls == 3:
                self.slot.stop(2.0)  # what the perception thread does on a STOP commit
            return inner.infer(obs, instruction)

    p = StopsDuringInference()
    c = _controller(env, policy=p, wait_steps=0, replan_steps=1)
    p.slot = c.slot
    c.slot.set(BUTTER, 0.0)
    modes = [c.step().mode for _ in range(4)]
    assert modes == ["act", "act", "stop-hold", "stop-hold"]


def test_stop_preempts_a_policy_call_that_hangs(env):
    """A remote policy that stopped answering mid-call: STOP ends the control step at once
    (it used to wait for the client's timeout, up to 30 s), the arm holds, no second call is
    started on the hung client, and once it answers the robot acts on a new instruction."""
    import threading
    import time

    from signvla.rollout.policies import make_policy

    inner = make_policy("scripted")
    release = threading.Event()

    class HangsOnTheSecondCall:
        metadata = inner.metadata

        def __init__(self):
            self.calls = 0

        def reset(self):
            inner.reset()

        def infer(self, obs, instruction):
            self.calls += 1
            if self.calls == 2:
                release.wait(30)
            return inner.infer(obs, instruction)

    p = HangsOnTheSecondCall()
    c = _controller(env, policy=p, wait_steps=0, replan_steps=1)
    try:
        c.slot.set(BUTTER, 0.0)
        assert c.step().mode == "act"
        timer = threading.Timer(0.3, lambda: c.slot.stop(1.0))
        timer.start()
        t0 = time.monotonic()
        held = c.step()  # blocks in call 2 until STOP
        assert held.mode == "stop-hold" and time.monotonic() - t0 < 2.0
        assert c.step().mode == "stop-hold" and p.calls == 2
        c.slot.set(BUTTER, 2.0)  # a new command while the hung call is still out
        busy = c.step()
        assert busy.mode == "fault-hold" and "still answering" in busy.error and p.calls == 2
        release.set()
        time.sleep(0.3)
        modes = [c.step().mode for _ in range(3)]
        assert "act" in modes and p.calls >= 3
    finally:
        release.set()
        c.close()


def test_hold_action_keeps_the_gripper_and_brakes_to_the_anchor():
    assert hold_action(np.array([0.3, 0, 0, 0, 0, 0, 1.0]))[6] == 1.0
    assert hold_action(None)[6] == -1.0
    a = hold_action(None, eef=np.array([0.0, 0.0, 1.01]), anchor=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(a[:3], [0, 0, -0.2], atol=1e-9)  # 1 cm back = 0.2 of a 5 cm step
    assert hold_action(None, eef=np.zeros(3), anchor=np.ones(3))[:3].max() == 1.0  # clipped


@pytest.mark.slow
@pytest.mark.network
def test_policy_server_dying_mid_run_holds_the_robot_and_reports(env, tmp_path):
    from signvla.rollout.policies import make_policy

    proc, port = serve_policy_subprocess(tmp_path, "gr00t", "--policy", "scripted")
    try:
        policy = make_policy(f"gr00t://127.0.0.1:{port}?timeout=1")
        c = _controller(env, policy=policy, wait_steps=0)
        c.slot.set(BUTTER, 0.0)
        acted = [c.step() for _ in range(20)]
        assert all(s.mode == "act" for s in acted) and not c.faults
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        gripper = c.steps[-1].action[6]
        t0 = time.monotonic()
        held = [c.step() for _ in range(4)]
        assert time.monotonic() - t0 < 4 * 1.0 + 6  # each failed call ends within its timeout
        assert [s.mode for s in held] == ["act"] * sum(s.mode == "act" for s in held) + \
            ["fault-hold"] * sum(s.mode == "fault-hold" for s in held)
        faults = [s for s in held if s.mode == "fault-hold"]
        assert faults, "queued actions may finish, but the dead server must cause holds"
        assert all(np.allclose(s.action[3:6], 0) and s.action[6] == gripper for s in faults)
        assert all(np.abs(s.action[:3]).max() < 0.5 for s in faults)  # a brake, not a motion
        assert c.faults and all(s.error for s in faults)
        assert c.slot.get().instruction == BUTTER  # the instruction stays for when it returns
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


@pytest.mark.slow
def test_live_runtime_control_thread_is_not_blocked_by_perception(env):
    """Control keeps stepping at ~20 Hz while the sign side is busy (here: sleeping)."""
    from signvla.rollout.policies import make_policy

    c = RobotController(env, make_policy("scripted"), InstructionSlot(),
                        RuntimeConfig(wait_steps=0))

    class SlowPipeline:  # a sign side that takes 250 ms per frame (e.g. an overloaded CPU)
        events, commits, frames = [], [], 0
        timer = __import__("signvla.stream.timing", fromlist=["StageTimer"]).StageTimer()

        def process(self, rgb, t):
            time.sleep(0.25)
            return type("Out", (), {"events": [], "commit": None})()

    rt = LiveRuntime(SlowPipeline(), c, render_every=0)
    rt.start_control()
    c.slot.set(BUTTER, 0.0)
    t0 = time.monotonic()
    frame = np.zeros((48, 64, 3), np.uint8)
    while time.monotonic() - t0 < 1.0:
        rt.process(frame, time.monotonic() - t0)  # blocks this thread 250 ms each
    rt._stop.set()
    rt._control_thread.join(5)
    assert c.index >= 12  # ~20 steps in 1 s on an idle machine; generous for CI load
    assert any(s.mode == "act" for s in c.steps)


@pytest.mark.slow
@pytest.mark.mediapipe
def test_lockstep_driver_pipelined_gives_the_sequential_result(env):
    """The demo's lockstep driver with MediaPipe on its own thread (lossless) is still
    deterministic: on a rendered SYNTHETIC-signer clip read by the real MediaPipe, commits,
    session events and every control step equal the one-thread run's."""
    pytest.importorskip("mediapipe", reason="runs the real MediaPipe Hands (extra 'mediapipe')")
    from signvla.app.pipeline import build_pipeline
    from signvla.app.runtime import run_lockstep
    from signvla.data.synth import generate_stream
    from signvla.rollout.policies import make_policy
    from signvla.sources import Frame

    st = generate_stream("YES", signer=100, seed=0, render=True)
    fps = float(st.truth.fps)
    frames = [Frame(f, i / fps, i) for i, f in enumerate(st.frames)]
    h, w = st.frames.shape[1:3]
    runs = []
    for pipelined in (False, True):
        pipe = build_pipeline("signs", "object", "live", "yes", aspect=w / h)
        c = RobotController(env, make_policy("scripted"), InstructionSlot(), RuntimeConfig())
        try:
            r = run_lockstep(frames, pipe, c, fps, tail_steps=5, pipelined=pipelined)
        finally:
            pipe.extractor.close()
        assert pipe.last_run.stats()["pipelined"] is pipelined
        runs.append((r.commits, r.events, r.frames, [(s.index, s.mode, s.version)
                                                     for s in c.steps]))
    assert runs[0] == runs[1]
    assert [x["gloss"] for x in runs[0][0]] == ["YES"] and runs[0][2] == len(frames)
