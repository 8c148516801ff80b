"""The simulation's pure-data parts: catalog, layout, predicates, LeRobot files, adapters.

None of these start MuJoCo; they run in well under a second each.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.sim import predicates as P
from signvla.sim.layout import LayoutConfig, _radius, sample_layout, state_rng
from signvla.sim.objects import OBJECTS, get_object, object_key
from signvla.sim.suites import (
    MOVE_DISTANCE,
    SUITES,
    find_task,
    get_sim_task,
    get_suite,
    max_steps,
)

LIBERO_OBJECT = [
    "alphabet soup", "cream cheese", "salad dressing", "bbq sauce", "ketchup", "tomato sauce",
    "butter", "milk", "chocolate pudding", "orange juice",
]
GOAL = [
    "put the bowl on the plate", "put the cup in the box", "move the apple to the left",
    "put the ball in the basket", "put the apple in the bowl", "move the bottle to the right",
    "put the phone on the book", "put the cup on the plate", "put the book in the basket",
    "move the ball to the right",
]


def test_catalog_imports_without_mujoco():
    code = ("import sys, signvla.sim.suites, signvla.sim.objects, signvla.sim.predicates, "
            "signvla.sim.layout, signvla.sim.expert, signvla.sim.cli, signvla.rollout.cli; "
            "bad = [m for m in ('robosuite', 'mujoco') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_object_suite_matches_libero_strings_and_order():
    specs = get_suite("object")
    assert [s.task_id for s in specs] == list(range(10))
    assert [s.instruction for s in specs] == [
        f"pick up the {x} and place it in the basket" for x in LIBERO_OBJECT]
    for s, item in zip(specs, LIBERO_OBJECT, strict=True):
        assert s.objects[0] == item and "basket" in s.objects
        distractors = [o for o in s.objects if o not in (item, "basket")]
        assert len(distractors) >= 3 and set(distractors) <= set(LIBERO_OBJECT)


def test_goal_suite_instructions_and_objects():
    specs = get_suite("goal")
    assert [s.instruction for s in specs] == GOAL
    used = {o for s in specs for o in s.objects}
    assert used == {"bowl", "plate", "cup", "box", "apple", "ball", "basket", "bottle", "phone", "book"}
    for s in specs:
        words = set(s.instruction.split())
        g = get_sim_task("goal", s.task_id).goal
        assert g.object.split()[-1] in words
        if g.target:
            assert g.target in words and g.target in s.objects
        else:
            assert g.direction in words


def test_bad_names_list_the_choices():
    with pytest.raises(KeyError, match="choose one of: object, goal"):
        get_suite("spatial")
    with pytest.raises(KeyError, match="0..9"):
        get_sim_task("object", 10)
    with pytest.raises(KeyError, match="choose one of"):
        get_object("banana")
    assert max_steps("object") == 280 and max_steps("goal") == 300


def test_find_task_normalises_case_and_spaces():
    assert find_task("Put the  cup in the box").task_id == 1
    assert find_task("pick up the milk and place it in the basket").suite == "object"
    assert find_task("put the milk in the box") is None


def test_objects_are_graspable_and_distinct():
    for name, spec in OBJECTS.items():
        assert object_key(name) == spec.key
        if spec.role != "container" and name not in ("plate",):
            # the Panda's fingers open to 8 cm
            assert 2 * spec.grasp_half_width < 0.07, name
    looks = {(s.geoms[0].kind, s.geoms[0].rgba, s.half_size) for s in OBJECTS.values()}
    assert len(looks) == len(OBJECTS)  # no two objects share shape, colour and size


@pytest.mark.parametrize("suite", list(SUITES))
def test_layouts_are_deterministic_and_collision_free(suite):
    cfg = LayoutConfig()
    for tid in range(len(SUITES[suite])):
        task = get_sim_task(suite, tid)
        a = sample_layout(task, state_rng(7, 0, tid, 3), cfg)
        b = sample_layout(task, state_rng(7, 0, tid, 3), cfg)
        c = sample_layout(task, state_rng(7, 0, tid, 4), cfg)
        assert a == b and a != c
        names = list(a)
        for i, n in enumerate(names):
            x, y, _ = a[n]
            assert cfg.x_range[0] <= x <= cfg.x_range[1] and cfg.y_range[0] <= y <= cfg.y_range[1]
            for m in names[i + 1:]:
                d = math.hypot(x - a[m][0], y - a[m][1])
                assert d >= _radius(get_object(n), cfg) + _radius(get_object(m), cfg)
        if task.goal.relation == "move":  # destination stays on the table
            x, y, _ = a[task.goal.object]
            dy = MOVE_DISTANCE if task.goal.direction == "right" else -MOVE_DISTANCE
            assert cfg.y_range[0] <= y + dy <= cfg.y_range[1]


def _q(yaw=0.0):
    return np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])


def test_inside_predicate():
    basket, milk = get_object("basket"), get_object("milk")
    bpos = np.array([0.1, 0.1, 0.84])
    floor = bpos[2] - basket.half_size[2] + 0.01
    placed = np.array([0.12, 0.08, floor + milk.half_size[2]])
    assert P.inside(placed, milk, bpos, _q(0.3), basket)
    beside = placed + np.array([0.2, 0, 0])
    assert not P.inside(beside, milk, bpos, _q(), basket)
    above = placed + np.array([0, 0, 0.2])
    assert not P.inside(above, milk, bpos, _q(), basket)


def test_on_and_moved_predicates():
    plate, bowl = get_object("plate"), get_object("bowl")
    ppos = np.array([0.0, 0.0, 0.8 + plate.half_size[2]])
    on = np.array([0.01, -0.02, ppos[2] + plate.half_size[2] + bowl.half_size[2]])
    assert P.on_top(on, bowl, ppos, _q(), plate)
    assert not P.on_top(on + [0.1, 0, 0], bowl, ppos, _q(), plate)  # off the plate
    assert not P.on_top(on + [0, 0, 0.1], bowl, ppos, _q(), plate)  # hovering
    bottle = get_object("bottle")
    start = np.array([0.0, 0.0, 0.8 + bottle.half_size[2]])
    right = start + [0.0, 0.12, 0.0]
    assert P.moved(right, _q(), bottle, start, "right", 0.8)
    assert not P.moved(right, _q(), bottle, start, "left", 0.8)
    assert not P.moved(start + [0, 0.05, 0], _q(), bottle, start, "right", 0.8)  # not far enough
    lying = np.array([0.0, 0.7071, 0.0, 0.7071])  # 90 degrees about y
    assert not P.moved(right, lying, bottle, start, "right", 0.8)  # fell over


def test_goal_met_needs_release():
    goal = get_sim_task("goal", 0).goal  # bowl on plate
    plate, bowl = get_object("plate"), get_object("bowl")
    ppos = np.array([0.0, 0.0, 0.8 + plate.half_size[2]])
    bpos = np.array([0.0, 0.0, ppos[2] + plate.half_size[2] + bowl.half_size[2]])
    poses = {"plate": (ppos, _q()), "bowl": (bpos, _q())}
    specs = {"plate": plate, "bowl": bowl}
    assert P.goal_met(goal, poses, specs, {}, 0.8, released=True)
    assert not P.goal_met(goal, poses, specs, {}, 0.8, released=False)


def test_scripted_policy_refuses_unknown_instruction():
    from signvla.policy.base import PolicyError
    from signvla.rollout.policies import make_policy

    pol = make_policy("scripted")
    assert pol.metadata.needs_images is False and "<object>_pos" in pol.metadata.privileged_keys
    with pytest.raises(PolicyError, match="no task with instruction"):
        pol.infer({"robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([0, 0, 0, 1.0])},
                  "juggle the milk")
    with pytest.raises(KeyError, match="scripted"):
        make_policy("scriptd")


def test_eval_config_validation():
    from signvla.rollout.evaluate import EvalConfig

    with pytest.raises(InputError, match="unknown suite 'spatial'"):
        EvalConfig(suites=("spatial",))
    with pytest.raises(InputError, match="episodes"):
        EvalConfig(episodes=0)
    with pytest.raises(InputError, match="unknown policy 'nope'; choose one of: scripted"):
        EvalConfig(policy="nope")
    assert EvalConfig(suites=("goal",)).steps_for("goal") == 300
    assert EvalConfig(suites=("libero_object",)).steps_for("libero_object") == 280


def test_sim_config_validation():
    from signvla.sim.tabletop import SimConfig

    with pytest.raises(ValueError, match="image_size"):
        SimConfig(image_size=8)
    with pytest.raises(ValueError, match="unknown camera"):
        SimConfig(cameras=("frontview",))
    with pytest.raises(ValueError, match="render_quality"):
        SimConfig(render_quality="ultra")


def test_table_iii_layout():
    from signvla.rollout.evaluate import EvalConfig, format_tables, summarize

    cfg = EvalConfig(suites=("goal",), episodes=2, tasks=(0, 1))
    rows = [{"suite": "goal", "task_id": t, "init_state": k, "success": (t, k) != (1, 1), "steps": 80}
            for t in (0, 1) for k in (0, 1)]
    s = summarize(rows, cfg)
    assert s.suites[0].successes == 3 and s.suites[0].episodes == 4
    text = format_tables(s)
    assert "| goal | 3/4 | 75.0% |" in text and "| 1 | put the cup in the box | 1/2 | 50.0% |" in text


# -- LeRobot format (synthetic arrays, real parquet + real MP4) ------------------------------
def test_lerobot_round_trip_and_resume(tmp_path):
    pytest.importorskip("av", reason="PyAV (the sim extra) writes the MP4s")
    from signvla.policy.lerobot import LeRobotReader, LeRobotWriter

    rng = np.random.default_rng(0)
    n, size = 12, 32
    frames = {"observation.images.image": np.zeros((n, size, size, 3), np.uint8),
              "observation.images.wrist_image": np.zeros((n, size, size, 3), np.uint8)}
    frames["observation.images.image"][:, :, : size // 2, 0] = 255  # synthetic: red left half
    states = rng.normal(size=(n, 8)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, 7)).astype(np.float32)
    w = LeRobotWriter(tmp_path, fps=20, image_size=size)
    w.add_episode("put the cup in the box", frames, states, actions,
                  extra={"suite": "goal", "task_id": 1, "init_state": 0})
    w2 = LeRobotWriter(tmp_path, fps=20, image_size=size)  # resume
    assert w2.recorded() == {("goal", 1, 0)}
    w2.add_episode("put the cup on the plate", {k: v[:5] for k, v in frames.items()}, states[:5],
                   actions[:5], extra={})
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["total_episodes"] == 2
    assert info["total_frames"] == n + 5 and info["total_tasks"] == 2 and info["fps"] == 20
    assert info["features"]["observation.state"]["shape"] == [8]
    assert (tmp_path / "data" / "chunk-000" / "episode_000001.parquet").exists()
    assert (tmp_path / "videos" / "chunk-000" / "observation.images.wrist_image" / "episode_000000.mp4").exists()
    tasks = [json.loads(x) for x in (tmp_path / "meta" / "tasks.jsonl").read_text().splitlines()]
    assert tasks == [{"task_index": 0, "task": "put the cup in the box"},
                     {"task_index": 1, "task": "put the cup on the plate"}]
    r = LeRobotReader(tmp_path)
    assert len(r) == 2
    ep = r.read(0)
    assert ep.instruction == "put the cup in the box"
    np.testing.assert_allclose(ep.states, states)
    np.testing.assert_allclose(ep.actions, actions)
    img = ep.frames["observation.images.image"]
    assert img.shape == (n, size, size, 3)
    assert img[:, :, : size // 2 - 2, 0].mean() > 200 and img[:, :, size // 2 + 2:, 0].mean() < 50
    import pyarrow.parquet as pq

    t = pq.read_table(tmp_path / "data" / "chunk-000" / "episode_000001.parquet")
    assert t.column("index").to_pylist() == list(range(n, n + 5))
    assert t.column("task_index").to_pylist() == [1] * 5
    stats = json.loads((tmp_path / "meta" / "stats.json").read_text())
    assert stats["action"]["count"] == [n + 5]
    assert np.array(stats["observation.images.image"]["mean"]).shape == (3, 1, 1)


def test_lerobot_bad_input_is_named(tmp_path):
    from signvla.policy.lerobot import LeRobotReader, LeRobotWriter

    w = LeRobotWriter(tmp_path, image_size=16)
    with pytest.raises(InputError, match="observation.images.image"):
        w.add_episode("x", {}, np.zeros((3, 8)), np.zeros((3, 7)))
    with pytest.raises(InputError, match="info.json is missing"):
        LeRobotReader(tmp_path / "nothing")


def test_lerobot_environment_state_round_trip_and_schema(tmp_path):
    """The privileged observation.environment_state (object and goal positions): written,
    declared in info.json, read back; a folder keeps one schema across resumes."""
    pytest.importorskip("av", reason="PyAV (the sim extra) writes the MP4s")
    from signvla.policy.lerobot import ENV_STATE_KEY, LeRobotReader, LeRobotWriter

    n, size = 4, 16
    frames = {k: np.zeros((n, size, size, 3), np.uint8)
              for k in ("observation.images.image", "observation.images.wrist_image")}
    env = np.arange(n * 6, dtype=np.float32).reshape(n, 6) / 10
    w = LeRobotWriter(tmp_path / "with", image_size=size)
    w.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)), env_state=env)
    with pytest.raises(InputError, match="environment_state"):
        w.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)))  # the folder has it
    with pytest.raises(InputError, match=r"\(4, 6\) finite"):
        w.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)), env_state=env[:, :3])
    bad = env.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        w.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)), env_state=bad)
    info = json.loads((tmp_path / "with" / "meta" / "info.json").read_text())
    assert info["features"][ENV_STATE_KEY]["shape"] == [6]
    stats = json.loads((tmp_path / "with" / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats[ENV_STATE_KEY]["mean"], env.mean(0), rtol=1e-5)
    np.testing.assert_allclose(LeRobotReader(tmp_path / "with").read(0).env_state, env)
    with pytest.raises(InputError, match="environment_state"):  # resumed: same schema
        LeRobotWriter(tmp_path / "with", image_size=size).add_episode(
            "a", frames, np.zeros((n, 8)), np.zeros((n, 7)))
    # a folder started without it stays without it (older demo folders resume unchanged)
    w = LeRobotWriter(tmp_path / "without", image_size=size)
    w.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)))
    w2 = LeRobotWriter(tmp_path / "without", image_size=size)
    w2.add_episode("a", frames, np.zeros((n, 8)), np.zeros((n, 7)), env_state=env)
    info = json.loads((tmp_path / "without" / "meta" / "info.json").read_text())
    assert ENV_STATE_KEY not in info["features"]
    r = LeRobotReader(tmp_path / "without")
    assert r.read(0).env_state is None and r.read(1).env_state is None


def test_libero_state_uses_axis_angle():
    from signvla.policy.lerobot import libero_state
    from signvla.policy.mapping import quat2axisangle as quat_xyzw_to_axis_angle

    q = np.array([0.0, 0.0, math.sin(0.25), math.cos(0.25)])  # 0.5 rad about z
    np.testing.assert_allclose(quat_xyzw_to_axis_angle(q), [0, 0, 0.5], atol=1e-9)
    s = libero_state({"robot0_eef_pos": [1, 2, 3], "robot0_eef_quat": q, "robot0_gripper_qpos": [0.04, -0.04]})
    assert s.dtype == np.float32 and s.shape == (8,)


def _xyzw(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


BOXES = [n for n, s in OBJECTS.items() if s.geoms[0].kind == "box" and s.role == "graspable"]


@pytest.mark.parametrize("name", BOXES)
def test_expert_grasp_yaw_is_continuous_in_the_box_orientation(name):
    """Every grasp the expert may choose for a box, at every orientation a layout can give it,
    lies >= 15 degrees inside the yaw window: the turn is a continuous function of the box's
    orientation (no layout where +1 degree turns the hand one way and -1 degree the other)."""
    from signvla.sim.expert import ExpertConfig, ScriptedPolicy

    spec = get_object(name)
    cfg = ExpertConfig()
    expert = ScriptedPolicy(cfg)
    edge = math.radians(15)
    prev = None
    for yaw in np.linspace(-spec.yaw_range, spec.yaw_range, 121):
        cands = expert._yaw_candidates(spec, _xyzw(yaw))
        assert cands, f"{name} at {yaw:.3f} rad: no side fits the fingers"
        for c in cands:
            assert cfg.yaw_window + edge <= c <= cfg.yaw_window + math.pi - edge, (name, yaw, c)
        if prev is not None:  # a small turn of the box is a small turn of every candidate
            assert np.abs(np.array(cands) - prev).max() < math.radians(1), (name, yaw)
        prev = np.array(cands)


def test_expert_old_yaw_window_was_discontinuous():
    """The check above can fail: with the window at -pi/2 (before 2026-12-13) the butter's
    long-side grasp jumps by ~180 degrees as the box turns through 0."""
    from signvla.sim.expert import ExpertConfig, ScriptedPolicy

    expert = ScriptedPolicy(ExpertConfig(yaw_window=-math.pi / 2))
    butter = get_object("butter")
    a = expert._yaw_candidates(butter, _xyzw(-0.01))
    b = expert._yaw_candidates(butter, _xyzw(0.01))
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) > math.radians(170)


def test_expert_config_rejects_a_bad_yaw_window():
    from signvla.sim.expert import ExpertConfig

    with pytest.raises(ValueError, match="yaw_window.*0.5"):
        ExpertConfig(yaw_window=0.5)
