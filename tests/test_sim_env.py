"""The tabletop environment on real robosuite/MuJoCo: observations, conventions, init states,
success predicates, the scripted expert, the evaluation harness, demo recording, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("robosuite", reason="the sim extra (robosuite + mujoco) is not installed")

from signvla.policy.base import NOOP_ACTION  # noqa: E402
from signvla.sim.base import Environment  # noqa: E402
from signvla.sim.tabletop import TABLE_TOP_Z, SimConfig, TabletopEnv, upright_image  # noqa: E402

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def milk_env():
    env = TabletopEnv("object", 7, SimConfig(image_size=128))
    yield env
    env.close()


@pytest.fixture(scope="module")
def goal_env():
    env = TabletopEnv("goal", 6, SimConfig(render=False))  # put the phone on the book
    yield env
    env.close()


ROBOT_KEYS = {"robot0_eef_pos": (3,), "robot0_eef_quat": (4,), "robot0_gripper_qpos": (2,),
              "robot0_joint_pos": (7,), "robot0_joint_vel": (7,)}


def test_observation_keys_shapes_dtypes(milk_env):
    assert isinstance(milk_env, Environment)
    obs = milk_env.reset(0)
    for k, shape in ROBOT_KEYS.items():
        assert obs[k].shape == shape and obs[k].dtype == np.float64, k
    q = obs["robot0_eef_quat"]
    assert abs(np.linalg.norm(q) - 1) < 1e-6 and abs(q[0]) > 0.9  # (x,y,z,w): pointing down = x~1
    for key in ("agentview_image", "robot0_eye_in_hand_image"):
        assert obs[key].shape == (128, 128, 3) and obs[key].dtype == np.uint8
        assert obs[key].std() > 5  # a real picture, not a blank buffer
    for name in milk_env.task.objects:
        k = name.replace(" ", "_")
        assert obs[f"{k}_pos"].shape == (3,) and obs[f"{k}_quat"].shape == (4,)
    big = milk_env.render(size=256)
    assert big["agentview_image"].shape == (256, 256, 3)


def test_goal_suite_env_and_no_render_mode(goal_env):
    obs = goal_env.reset(0)
    assert "agentview_image" not in obs  # render=False: the scripted expert needs no pixels
    assert {"phone_pos", "book_pos", "cup_pos"} <= set(obs)
    assert goal_env.task.instruction == "put the phone on the book"


def test_image_orientation_is_libero_and_right_is_plus_y(milk_env):
    """Raw arrays are bottom-row-first (LIBERO); the person's right at the camera is +y."""
    env = milk_env
    env.reset(0)

    def milk_pixels(y: float) -> tuple[float, float, np.ndarray]:
        env.place_objects({"milk": (3.0, 3.0, 0.0)})  # off the table: the background
        empty = env.render(("agentview",))["agentview_image"]
        env.place_objects({"milk": (0.05, y, 0.0)})
        raw = env.render(("agentview",))["agentview_image"]
        rows, cols = np.nonzero(np.abs(raw.astype(int) - empty.astype(int)).max(axis=2) > 40)
        assert len(cols) > 20  # the carton is in view
        return float(cols.mean()), float(rows.mean()), raw

    right_col, right_row_raw, raw = milk_pixels(0.27)
    left_col, _, _ = milk_pixels(-0.27)
    width = raw.shape[1]
    assert right_col > 0.6 * width and left_col < 0.4 * width  # +y right, -y left; no mirroring
    # the table lies in the lower part of the upright view, so in the upper rows of LIBERO's array
    np.testing.assert_array_equal(upright_image(raw), raw[::-1])
    assert right_row_raw < raw.shape[0] * 0.6


def test_action_convention_up_and_close(milk_env):
    obs = milk_env.reset(1)
    z0 = obs["robot0_eef_pos"][2]
    for _ in range(8):
        obs, *_ = milk_env.step(np.array([0, 0, 1, 0, 0, 0, -1.0]))
    assert obs["robot0_eef_pos"][2] > z0 + 0.05  # +z raises the gripper
    open_width = obs["robot0_gripper_qpos"][0] - obs["robot0_gripper_qpos"][1]
    for _ in range(10):
        obs, *_ = milk_env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    closed_width = obs["robot0_gripper_qpos"][0] - obs["robot0_gripper_qpos"][1]
    assert open_width > 0.06 and closed_width < 0.3 * open_width  # +1 closes the fingers
    with pytest.raises(Exception, match="7 finite floats"):
        milk_env.step(np.zeros(6))


def test_init_states_repeat_and_regenerate(milk_env):
    from signvla.sim.init_states import load_init_states
    from signvla.sim.layout_states import generate_task_states

    a = milk_env.reset(3)
    s3 = milk_env.flat_state()
    milk_env.step(np.array([0.5, 0.5, 0, 0, 0, 0, 1.0]))
    b = milk_env.reset(3)
    np.testing.assert_array_equal(s3, milk_env.flat_state())
    np.testing.assert_array_equal(a["milk_pos"], b["milk_pos"])
    milk_env.reset(4)
    assert not np.allclose(milk_env.flat_state(), s3)
    stored = load_init_states("object", 7)
    assert stored.shape[0] == 50
    again = generate_task_states("object", 7, n=2)  # from the seed, in a fresh environment
    np.testing.assert_allclose(again, stored[:2], atol=1e-9)
    with pytest.raises(Exception, match="out of range"):
        milk_env.reset(50)


def test_layouts_past_the_stored_init_states_extend_them_deterministically(milk_env):
    """Training layouts k >= 50 come from the same seed as the stored states, are the same
    whether generated in a used environment or a fresh one, and differ from each other;
    the stored states are served unchanged (evaluation never sees the extra ones)."""
    from signvla.sim.init_states import load_init_states
    from signvla.sim.layout_states import LayoutStates, generate_task_states
    from signvla.sim.layout_states import layout_env as _layout_env

    stored = load_init_states("object", 7)
    states = LayoutStates("object", 7, 53)
    assert len(states) == 53 and states.num_stored == 50
    np.testing.assert_array_equal(states[10], stored[10])
    states.env = milk_env  # generated inside an environment that has already run episodes
    milk_env.reset(2)
    milk_env.step(np.array([0.5, 0.5, 0, 0, 0, 0, 1.0]))
    fresh = generate_task_states("object", 7, n=2, start=51)
    np.testing.assert_array_equal(states[51], fresh[0])
    np.testing.assert_array_equal(states[52], fresh[1])
    assert not np.allclose(states[50], states[51])
    assert not any(np.allclose(states[51], s) for s in stored)
    with pytest.raises(IndexError, match="out of range 0..52"):
        states[53]
    env = _layout_env("object", 7, 51, SimConfig(render=False))
    try:
        obs = env.reset(51)
        np.testing.assert_allclose(env.flat_state()[1:], fresh[0][1:], atol=1e-9)
        assert "milk_pos" in obs
    finally:
        env.close()
    # real LIBERO past its 50: LIBERO's own sampler (tests/test_libero_expert.py)


def test_success_predicate_in_simulation(goal_env):
    goal_env.reset(2)
    assert not goal_env.success()
    book_pos = goal_env.object_poses()["book"][0]
    goal_env.place_objects({"phone": (book_pos[0], book_pos[1], 0.0)})
    # place_objects rests objects on the table; lift the phone onto the book's top face
    from signvla.sim.objects import get_object

    obj = goal_env._env.objects["phone"]
    z = book_pos[2] + get_object("book").half_size[2] + get_object("phone").half_size[2] + 0.003
    q = goal_env._sim.data.get_joint_qpos(obj.joints[0]).copy()
    q[2] = z
    goal_env._sim.data.set_joint_qpos(obj.joints[0], q)
    goal_env._sim.forward()
    for _ in range(5):
        goal_env.step(NOOP_ACTION)
    assert goal_env.success()
    goal_env.place_objects({"phone": (book_pos[0] + 0.0, book_pos[1] - 0.12, 0.0)})
    goal_env.step(NOOP_ACTION)
    assert not goal_env.success()  # beside the book, not on it
    assert goal_env.object_poses()["phone"][0][2] < TABLE_TOP_Z + 0.02


def test_scripted_expert_episode_succeeds(goal_env):
    from signvla.rollout.episode import run_episode
    from signvla.sim.expert import ScriptedPolicy

    r = run_episode(goal_env, ScriptedPolicy(), 0, max_steps=300)
    assert r.success and r.steps < 300 and r.policy_errors == 0


def test_eval_harness_resumes_and_writes_video(tmp_path):
    from signvla.rollout.evaluate import EvalConfig, evaluate

    cfg = EvalConfig(suites=("goal",), tasks=(2,), episodes=2, out_dir=str(tmp_path / "ev"),
                     video_dir=str(tmp_path / "vid"), image_size=64)
    res = evaluate(cfg)
    s = res.suites[0]
    assert s.successes == 2 and s.episodes == 2 and s.tasks[0].instruction == "move the apple to the left"
    saved = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert saved["suites"][0]["successes"] == 2
    vids = sorted((tmp_path / "vid" / "goal").glob("*.mp4"))
    assert [v.name for v in vids] == ["task02_ep000.mp4", "task02_ep001.mp4"]
    import imageio.v3 as iio

    frames = iio.imread(vids[0], plugin="pyav")
    ep0 = next(e for e in res.episodes if e["init_state"] == 0)
    assert frames.shape[1:] == (64, 64, 3) and len(frames) == 10 + ep0["steps"]
    # resume: a rerun finds both episodes done and runs none
    lines = (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()
    res2 = evaluate(cfg)
    assert (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines() == lines
    assert res2.suites[0].successes == 2
    # a kill that cut the last row: that episode runs again and the file stays readable; a row
    # recorded twice (two runs on one folder) counts once
    log = tmp_path / "ev" / "episodes.jsonl"
    log.write_text(lines[0] + "\n" + lines[0] + "\n" + lines[1][:40])
    res3 = evaluate(cfg)
    assert res3.suites[0].episodes == 2 and res3.suites[0].successes == 2
    rows = [json.loads(x) for x in log.read_text().splitlines()]  # every line is JSON again
    assert sorted(r["init_state"] for r in rows) == [0, 0, 1]
    assert evaluate(cfg).suites[0].episodes == 2
    bad = EvalConfig(suites=("goal",), tasks=(2,), episodes=2, out_dir=str(tmp_path / "ev"), max_steps=5)
    with pytest.raises(Exception, match="different settings"):
        evaluate(bad)


def test_collect_records_a_lerobot_dataset(tmp_path):
    from signvla.policy.lerobot import LeRobotReader
    from signvla.rollout.collect import CollectConfig, collect

    cfg = CollectConfig(suites=("goal",), tasks=(6,), episodes=1, out=str(tmp_path / "demos"), image_size=64)
    res = collect(cfg)
    assert res.recorded == 1 and res.failed == 0
    again = collect(cfg)
    assert again.recorded == 0 and again.total_episodes == 1  # resumed, nothing redone
    r = LeRobotReader(tmp_path / "demos")
    ep = r.read(0)
    assert ep.instruction == "put the phone on the book"
    assert ep.extra["suite"] == "goal" and ep.extra["init_state"] == 0
    n = len(ep.actions)
    assert ep.states.shape == (n, 8) and ep.frames["observation.images.image"].shape == (n, 64, 64, 3)
    assert (ep.actions[:, 6] == 1.0).any() and (ep.actions[:, 6] == -1.0).any()  # closes, opens


def test_perturb_changes_what_runs_not_what_on_step_records(goal_env):
    """DART's contract in the harness: the robot executes the perturbed action, on_step (the
    recorder) sees the policy's clean one."""
    from signvla.rollout.episode import run_episode
    from signvla.sim.expert import ScriptedPolicy

    executed, labels = [], []

    def perturb(a):
        b = np.array(a, dtype=np.float64)
        b[0] = np.clip(b[0] + 0.5, -1, 1)
        executed.append(b)
        return b

    run_episode(goal_env, ScriptedPolicy(), 0, max_steps=20, num_wait_steps=3,
                on_step=lambda o, a, n, i: labels.append(a), perturb=perturb)
    assert len(executed) == len(labels) == 20  # wait steps are not perturbed
    ex, lab = np.array(executed), np.array(labels)
    np.testing.assert_allclose(ex[:, 0], np.clip(lab[:, 0] + 0.5, -1, 1), atol=1e-6)
    assert (ex[:, 0] != lab[:, 0]).any() and np.allclose(ex[:, 1:], lab[:, 1:])


def test_dart_demo_records_clean_labels_and_task_positions():
    """record_episode with noise: still succeeds (the expert recovers), the trajectory differs
    from the noise-free one, it is reproducible, and observation.environment_state holds the
    named object's and the basket's positions."""
    from signvla.rollout.collect import record_episode
    from signvla.sim.expert import ScriptedPolicy
    from signvla.sim.tabletop import task_positions

    env = TabletopEnv("object", 6, SimConfig(image_size=32))  # the butter
    try:
        clean = record_episode(env, ScriptedPolicy(), 0)
        noisy = record_episode(env, ScriptedPolicy(), 0, noise=0.3, seed=1)
        again = record_episode(env, ScriptedPolicy(), 0, noise=0.3, seed=1)
        obs = env.reset(0)
        start = task_positions(env, obs)
    finally:
        env.close()
    assert clean["success"] and noisy["success"]
    assert noisy["noise"] == 0.3 and np.array_equal(noisy["states"], again["states"])
    n = min(len(clean["states"]), len(noisy["states"]))
    assert np.abs(noisy["states"][:n, :3] - clean["states"][:n, :3]).max() > 0.005
    env_state = noisy["env_state"]
    assert env_state.shape == (len(noisy["actions"]), 6)
    np.testing.assert_allclose(env_state[0], start, atol=1e-4)
    np.testing.assert_allclose(start[:3], obs["butter_pos"], atol=1e-6)
    np.testing.assert_allclose(start[3:], obs["basket_pos"], atol=1e-6)
    assert env_state[-1, 2] > start[2] or np.linalg.norm(env_state[-1, :2] - start[3:5]) < 0.1  # moved
    # the labels are the expert's clean saturated/bounded actions, never the noise's clip
    assert np.abs(noisy["actions"]).max() <= 1.0


def test_task_positions_of_a_move_task_point_where_the_object_must_go():
    from signvla.sim.suites import MOVE_DISTANCE
    from signvla.sim.tabletop import task_positions

    env = TabletopEnv("goal", 2, SimConfig(render=False))  # move the apple to the left
    try:
        obs = env.reset(0)
        pos = task_positions(env, obs)
    finally:
        env.close()
    np.testing.assert_allclose(pos[:3], obs["apple_pos"], atol=1e-6)
    np.testing.assert_allclose(pos[3:], obs["apple_pos"] + np.array([0.0, -MOVE_DISTANCE, 0.0]), atol=1e-6)
    assert task_positions(env, {k: v for k, v in obs.items() if not k.endswith("_pos")}) is None


def test_cli_list_and_render(tmp_path, capsys):
    from signvla.cli import main

    assert main(["sim", "list", "--suite", "object", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["suites"]["object"][6]["instruction"] == "pick up the butter and place it in the basket"
    png = tmp_path / "r.png"
    assert main(["sim", "render", "--suite", "goal", "--task", "3", "--size", "64", "--out", str(png), "-q"]) == 0
    import imageio.v3 as iio

    assert iio.imread(png).shape == (64, 128, 3)
    assert main(["sim", "render", "--out", str(tmp_path / "x.jpg"), "-q"]) == 1


@pytest.mark.slow
def test_every_task_builds_and_resets():
    from signvla.sim.suites import SUITES

    for suite, specs in SUITES.items():
        for spec in specs:
            env = TabletopEnv(suite, spec.task_id, SimConfig(render=False))
            try:
                env.reset(0)
                obs, _, done, info = env.step(NOOP_ACTION)
                assert not done and not info["success"], spec.name
            finally:
                env.close()


@pytest.mark.slow
def test_parallel_workers_match_serial(tmp_path):
    from signvla.rollout.evaluate import EvalConfig, evaluate

    cfg = EvalConfig(suites=("object",), tasks=(1,), episodes=2, workers=2)
    res = evaluate(cfg)
    serial = evaluate(EvalConfig(suites=("object",), tasks=(1,), episodes=2))
    key = [(e["init_state"], e["success"], e["steps"]) for e in res.episodes]
    assert key == [(e["init_state"], e["success"], e["steps"]) for e in serial.episodes]


def test_expert_replans_when_the_instruction_changes(goal_env):
    """The app switches instructions mid-episode when a new sign command is confirmed."""
    from signvla.sim.expert import ScriptedPolicy

    pol = ScriptedPolicy()
    obs = goal_env.reset(1)
    for _ in range(30):
        obs, *_ = goal_env.step(pol.infer(obs, "put the phone on the book")[0])
    assert pol.phase != "approach"
    pol.infer(obs, "put the cup on the plate")
    assert pol.phase == "approach" and pol._task.spec.instruction == "put the cup on the plate"


def test_cli_eval_prints_table_iii(capsys):
    from signvla.cli import main

    assert main(["sim", "eval", "--suite", "goal", "--tasks", "9", "--episodes", "1", "--json"]) == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    assert res["suites"][0]["successes"] == 1 and res["suites"][0]["max_steps"] == 300
    assert "| goal | 1/1 | 100.0% |" in captured.err
    assert "| 9 | move the ball to the right | 1/1 | 100.0% |" in captured.err


def test_an_env_reset_in_one_thread_renders_in_another():
    """A server builds and resets its environment on a loader thread and steps it on its
    control thread; an EGL context left current on the first made every render of the second
    fail with EGL_BAD_ACCESS (the web app with an image policy). Renders release it."""
    import threading

    env = TabletopEnv("object", 5, SimConfig(image_size=64, cameras=("agentview",)))
    try:
        env.reset(0)  # renders here
        out: dict = {}

        def control() -> None:
            try:
                out["obs"] = env.step(NOOP_ACTION)[0]
                out["view"] = env.render(("agentview",), 96)
            except Exception as exc:  # the failure this test is about
                out["error"] = repr(exc)

        t = threading.Thread(target=control)
        t.start()
        t.join(120)
        assert "error" not in out, out.get("error")
        assert out["obs"]["agentview_image"].shape == (64, 64, 3)
        assert out["view"]["agentview_image"].shape == (96, 96, 3)
        assert env.render(("agentview",))["agentview_image"].std() > 5  # and here again
    finally:
        env.close()
