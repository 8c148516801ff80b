"""The local VLA: shapes, range, instruction grounding, checkpoints, resume, overfit, registry.

The fixture is a tiny *synthetic* LeRobot demo set written with the real LeRobotWriter (MP4s
and parquet): two coloured squares at random places, "pick up the red block" / "pick up the
blue block", and the expert's action points at the named square. Solving it needs both the
image and the instruction, like grounding an object among distractors in the tabletop suites.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the local VLA needs torch (extra 'torch')")
pytest.importorskip("av", reason="LeRobot demo videos need PyAV (extra 'sim')")

from signvla.errors import InputError  # noqa: E402
from signvla.policy import local_vla as lv  # noqa: E402
from signvla.policy.base import Policy, PolicyError, check_chunk  # noqa: E402
from signvla.policy.local_vla import configuration as lvc  # noqa: E402
from signvla.policy.local_vla import modeling  # noqa: E402

SIZE = 32
COLOURS = {"red": (230, 30, 30), "blue": (30, 60, 230)}
INSTR = {c: f"pick up the {c} block" for c in COLOURS}
# tests train at 32 px with no augmentation so a few hundred steps overfit
CFG = replace(lv.get_preset("tiny"), image_size=SIZE, shift_pad=0, epochs=40, batch_size=16, lr=3e-3)


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A 32 px image (sim orientation) with both squares; returns square centres in [-1, 1]
    of the *model's* view (the image rotated 180 degrees, as LIBERO clients send it)."""
    img = np.full((SIZE, SIZE, 3), 120, np.uint8)
    centres = {}
    cells = rng.choice(16, size=2, replace=False)
    for (name, rgb), cell in zip(COLOURS.items(), cells, strict=True):
        r, c = divmod(int(cell), 4)
        y0, x0 = 8 * r + 1, 8 * c + 1
        img[y0:y0 + 6, x0:x0 + 6] = rgb
        rot_y, rot_x = SIZE - 1 - (y0 + 2.5), SIZE - 1 - (x0 + 2.5)
        centres[name] = np.array([rot_x, rot_y]) / (SIZE - 1) * 2 - 1
    return img, centres


def _obs(img: np.ndarray, state: np.ndarray) -> dict:
    """A LIBERO-keyed observation whose libero_state is ``state`` (axis-angle zero)."""
    return {"agentview_image": img, "robot0_eef_pos": state[:3].astype(np.float64),
            "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
            "robot0_gripper_qpos": state[6:8].astype(np.float64)}


def _expert(centres: dict[str, np.ndarray], colour: str) -> np.ndarray:
    a = np.zeros(7, np.float32)
    a[:2] = 0.8 * centres[colour]
    a[6] = 1.0 if colour == "red" else -1.0
    return a


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    from signvla.policy.lerobot import IMAGE_FEATURES, LeRobotWriter

    root = tmp_path_factory.mktemp("demos") / "toy"
    w = LeRobotWriter(root, fps=20, image_size=SIZE)
    rng = np.random.default_rng(0)
    for ep in range(12):
        colour = ("red", "blue")[ep % 2]
        frames, states, actions, env = [], [], [], []
        for _t in range(6):
            img, centres = _scene(rng)
            frames.append(img[::-1, ::-1])  # stored as clients send it (rotated 180)
            states.append(np.zeros(8, np.float32))
            actions.append(_expert(centres, colour))
            # "object" = the named square, "goal" = the other one; /AUX_SCALE so that the
            # auxiliary targets (decimetres from the gripper at 0) are the centres themselves
            other = "blue" if colour == "red" else "red"
            env.append(np.r_[centres[colour], 0.0, centres[other], 0.0] / lvc.AUX_SCALE)
        f = np.stack(frames)
        w.add_episode(INSTR[colour], {k: f for k in IMAGE_FEATURES}, np.stack(states),
                      np.stack(actions), extra={"synthetic": True, "toy": True},
                      env_state=np.stack(env))
    return root


def labels():
    """The simulator-side label hooks (they need the sim extra: scipy, MuJoCo)."""
    from signvla.sim import expert_labels

    return expert_labels


def collect_demos(out, suite, init_states, tasks=None, image_size=SIZE, learner=None, beta=0.0,
                  replan_steps=None, noise=0.0) -> dict:
    """``signvla sim collect`` over consecutive init states, as the local VLA's recipes use it."""
    from signvla.rollout.collect import CollectConfig, collect, learner_name

    ks = list(init_states)
    assert ks == list(range(ks[0], ks[0] + len(ks)))
    cfg = CollectConfig(suites=(suite,), out=str(out), first=ks[0], episodes=len(ks),
                        tasks=tuple(tasks) if tasks is not None else None, image_size=image_size,
                        learner=learner_name(learner) if learner else None, beta=beta,
                        replan_steps=replan_steps, noise=noise)
    return collect(cfg).to_dict()


@pytest.fixture(scope="module")
def data(demos) -> lv.DemoSet:
    return lv.load_demos([demos], SIZE, use_wrist=False)


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ckpt") / "toy"
    lv.train(data, out, CFG, sources=["toy"])
    return out


def test_config_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="replan_steps"):
        lv.LocalVLAConfig(horizon=4, replan_steps=5)
    with pytest.raises(ValueError, match="image_size"):
        lv.LocalVLAConfig(image_size=8)
    with pytest.raises(ValueError, match="aux_weight"):
        lv.LocalVLAConfig(aux_weight=-1)
    with pytest.raises(ValueError, match="gripper_dropout"):
        lv.LocalVLAConfig(gripper_dropout=1.5)
    with pytest.raises(ValueError, match="gripper_switch_weight"):
        lv.LocalVLAConfig(gripper_switch_weight=0.0)
    with pytest.raises(KeyError, match="choose one of: small, wrist, grounded, grounded-ema, grounded-rot, grounded-grasp, tiny"):
        lv.get_preset("huge")
    with pytest.raises(InputError, match="unknown local VLA config field"):
        lv.LocalVLAConfig.from_dict({"bogus": 1})
    assert lv.LocalVLAConfig.from_dict(CFG.to_dict()) == CFG


def test_shapes_and_range_untrained():
    for cfg in (CFG, replace(CFG, use_wrist=True)):
        m = lv.build_model(cfg, 10)
        b = 5
        img = torch.randint(0, 256, (b, SIZE, SIZE, 3), dtype=torch.uint8)
        tok = torch.tensor([[2, 3, 4] + [0] * (cfg.max_tokens - 3)] * b)
        # large state values: tanh keeps every action inside [-1, 1]
        with torch.no_grad():
            out = m(img, 100 * torch.randn(b, 8), tok, img if cfg.use_wrist else None)
        assert out.shape == (b, cfg.horizon, 7)
        assert float(out.abs().max()) <= 1.0
    with pytest.raises(ValueError, match="wrist"):
        lv.build_model(replace(CFG, use_wrist=True), 10)(img, torch.zeros(b, 8), tok)


def test_gripper_switches_table():
    # two episodes, gripper commands -1 -1 -1 +1 +1 | -1 -1 +1 +1 +1; a chunk "switches" if
    # any of its commands differs from the frame before it (the episode's first frame at a start)
    actions = np.zeros((10, 7), np.float32)
    actions[:, 6] = [-1, -1, -1, 1, 1, -1, -1, 1, 1, 1]
    d = lv.DemoSet(agent=np.zeros((10, 1, 1, 3), np.uint8), wrist=None,
                   states=np.zeros((10, 8), np.float32), actions=actions,
                   episode_end=np.array([5] * 5 + [10] * 5), text_ids=np.zeros(10, np.int64))
    got = d.gripper_switches(np.arange(10), 2)
    assert got.tolist() == [False, False, True, True, False, False, True, True, False, False]
    # horizon 1: only the frame where the command changes; an episode start never switches
    assert np.flatnonzero(d.gripper_switches(np.arange(10), 1)).tolist() == [3, 7]
    # chunks do not look past their episode's end (frame 4's chunk would reach frame 5's -1)
    assert not d.gripper_switches(np.array([4]), 4)[0]


def test_gripper_dropout_one_never_reads_the_opening():
    m = lv.build_model(replace(CFG, gripper_dropout=1.0), 10).eval()
    plain = lv.build_model(CFG, 10).eval()
    img = torch.randint(0, 256, (3, SIZE, SIZE, 3), dtype=torch.uint8)
    tok = torch.tensor([[2, 3, 4] + [0] * (CFG.max_tokens - 3)] * 3)
    a, b = torch.zeros(3, 8), torch.zeros(3, 8)
    b[:, 6:8] = torch.tensor([0.04, -0.04])
    with torch.no_grad():
        assert torch.equal(m(img, a, tok), m(img, b, tok))
        assert not torch.equal(plain(img, a, tok), plain(img, b, tok))


def test_demo_chunks_hold_and_mask_past_episode_end(data):
    assert data.episodes == 12 and len(data) == 72 and len(data.instructions) == 2
    last = np.array([5, 6])  # the last frame of episode 0, the first of episode 1
    target, valid = data.chunks(last, 4)
    assert valid[0].tolist() == [1, 0, 0, 0] and valid[1].tolist() == [1, 1, 1, 1]
    assert np.array_equal(target[0, 1], data.actions[5])  # held, not episode 1's actions
    assert np.array_equal(target[1], data.actions[6:10])
    with pytest.raises(InputError, match="not a LeRobot dataset"):
        lv.load_demos([Path("/nonexistent/demos")], SIZE, False)


def test_overfits_a_tiny_demo_set_and_grounds_the_instruction(trained, data):
    model, meta = lv.load_model(trained)
    hist = meta["train"]["history"]
    assert hist[-1]["loss"] < 0.5 * hist[0]["loss"], hist
    policy = lv.LocalVLAPolicy(trained)
    rng = np.random.default_rng(123)  # fresh scenes, not the training frames
    right = wrong = 0
    for _ in range(20):
        img, centres = _scene(rng)
        for colour in COLOURS:
            chunk = check_chunk(policy.infer(_obs(img, np.zeros(8)), INSTR[colour]))
            assert chunk.shape == (CFG.horizon, 7)
            other = "blue" if colour == "red" else "red"
            d_named = np.linalg.norm(chunk[0, :2] - 0.8 * centres[colour])
            d_other = np.linalg.norm(chunk[0, :2] - 0.8 * centres[other])
            right += d_named < d_other
            wrong += d_named >= d_other
            assert np.sign(chunk[0, 6]) == (1 if colour == "red" else -1)
    assert right >= 30, (right, wrong)  # of 40; chance is ~20


def test_auxiliary_loss_learns_where_the_named_object_is(data, tmp_path):
    """The ``grounded`` recipe's auxiliary head: trained on the demos' environment_state, it
    says where the *named* square is on fresh scenes (and the other one is its "goal")."""
    cfg = replace(CFG, aux_weight=1.0)
    lv.train(data, tmp_path / "aux", cfg)
    model, meta = lv.load_model(tmp_path / "aux")
    assert "aux_loss" in meta["train"]["history"][-1]
    assert meta["train"]["history"][-1]["aux_loss"] < 0.5 * meta["train"]["history"][0]["aux_loss"]
    rng = np.random.default_rng(321)
    right = 0
    for _ in range(20):
        img, centres = _scene(rng)
        for colour in COLOURS:
            tok = torch.from_numpy(lv.encode_text(INSTR[colour], meta["vocab"], cfg.max_tokens)[None])
            x = torch.from_numpy(np.ascontiguousarray(img[::-1, ::-1])[None])
            with torch.inference_mode():
                chunk, aux = model(x, torch.zeros(1, 8), tok, return_aux=True)
            assert chunk.shape == (1, cfg.horizon, 7) and aux.shape == (1, lvc.AUX_DIM)
            other = "blue" if colour == "red" else "red"
            est = aux[0, :2].numpy()
            right += np.linalg.norm(est - centres[colour]) < np.linalg.norm(est - centres[other])
    assert right >= 30, right  # of 40; chance is ~20
    # demos without environment_state: the auxiliary loss is refused up front, by name
    bare = replace(data, env_state=None)
    with pytest.raises(InputError, match="environment_state"):
        lv.train(bare, tmp_path / "bare", cfg)


def test_rotation_to_grasp_table():
    """The rotation from a gripper pointing down at yaw c to the grasp at yaw d is a turn of
    wrap(d - c) about the vertical, for every pair on a grid (and zero when they agree)."""
    from scipy.spatial.transform import Rotation

    from signvla.sim.expert import R_DOWN

    grid = np.linspace(-3.0, 3.0, 13)
    cur, des = (a.ravel() for a in np.meshgrid(grid, grid))
    r_cur = Rotation.from_euler("z", cur[:, None]) * Rotation.from_matrix(R_DOWN)
    states = np.zeros((len(cur), 8), np.float32)
    states[:, 3:6] = r_cur.as_rotvec()
    got = labels().rotation_to_grasp(states, des)
    want = (des - cur + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(got[:, :2], 0.0, atol=1e-5)
    np.testing.assert_allclose(got[:, 2], want, atol=1e-5)


def _turned(yaws_deg, close_at) -> tuple[np.ndarray, np.ndarray]:
    """States pointing down at each yaw (expert convention) and a gripper command that closes
    at the steps ``close_at`` (open elsewhere)."""
    from scipy.spatial.transform import Rotation

    from signvla.sim.expert import R_DOWN

    yaws = np.radians(np.asarray(yaws_deg, float))
    states = np.zeros((len(yaws), 8), np.float32)
    states[:, 3:6] = (Rotation.from_euler("z", yaws[:, None]) * Rotation.from_matrix(R_DOWN)).as_rotvec()
    actions = np.zeros((len(yaws), 7), np.float32)
    actions[:, 6] = -1.0
    for a, b in close_at:
        actions[a:b, 6] = 1.0
    return states, actions


def test_grasp_yaws_at_close_table():
    """The yaw read back from a demo's state at each close is the one the hand was turned to,
    for a grid of yaws round the circle; one value per close (a retry closes twice)."""
    grid = np.arange(-175, 180, 5)
    for yaw in grid:
        states, actions = _turned([0, yaw, yaw, yaw, 0, yaw - 30, yaw - 30], [(1, 3), (5, 7)])
        got = np.degrees(labels().grasp_yaws_at_close(states, actions))
        want = (np.array([yaw, yaw - 30]) + 180) % 360 - 180
        np.testing.assert_allclose((got - want + 180) % 360 - 180, 0.0, atol=1e-3)
    states, actions = _turned([10, 20], [])
    assert labels().grasp_yaws_at_close(states, actions).shape == (0,)


def test_demos_outside_the_expert_yaw_window_are_left_out(tmp_path):
    """A butter grasp at -80 degrees is the old expert's (window -pi/2) turn: outside the new
    window -pi/4 (whose expert turns +100 for it), inside the old one; round objects and demos
    that do not name their task are never left out; load_demos drops exactly those."""
    from signvla.policy.lerobot import IMAGE_FEATURES, DemoEpisode, LeRobotWriter

    def ep(task_id, yaw, extra=True):
        states, actions = _turned([0, yaw, yaw], [(2, 3)])
        x = {"suite": "object", "task_id": task_id, "init_state": 10} if extra else {}
        return DemoEpisode(0, "pick", states, actions, {}, x)

    new, old = -np.pi / 4, -np.pi / 2
    butter, soup = 6, 0  # a box and a can in the object suite
    assert labels().outside_yaw_window(ep(butter, -80), new)
    assert not labels().outside_yaw_window(ep(butter, -80), old)
    assert not labels().outside_yaw_window(ep(butter, 100), new)
    assert labels().outside_yaw_window(ep(butter, 100), old)
    for yaw in (-40, 0, 60, 125):  # inside [-45, 135) give or take the 10 degree slack
        assert not labels().outside_yaw_window(ep(butter, yaw), new)
    assert not labels().outside_yaw_window(ep(soup, -80), new)
    assert not labels().outside_yaw_window(ep(butter, -80, extra=False), new)

    w = LeRobotWriter(tmp_path / "d", fps=20, image_size=SIZE)
    frames = {k: np.zeros((3, SIZE, SIZE, 3), np.uint8) for k in IMAGE_FEATURES}
    for yaw in (-80, 10, 100, -85):
        e = ep(butter, yaw)
        w.add_episode("pick up the butter and place it in the basket", frames, e.states, e.actions,
                      extra=e.extra)
    kept = lv.load_demos([tmp_path / "d"], SIZE, use_wrist=False, skip=labels().skip_outside_yaw_window(new))
    assert (kept.episodes, kept.dropped, len(kept)) == (2, 2, 6)
    np.testing.assert_allclose(np.degrees(labels().grasp_yaws_at_close(kept.states, kept.actions)), [10, 100],
                               atol=1e-3)
    assert lv.load_demos([tmp_path / "d"], SIZE, use_wrist=False).dropped == 0
    w = LeRobotWriter(tmp_path / "old", fps=20, image_size=SIZE)
    e = ep(butter, -80)
    w.add_episode("pick up the butter and place it in the basket", frames, e.states, e.actions, extra=e.extra)
    with pytest.raises(InputError, match="no demo episodes left"):
        lv.load_demos([tmp_path / "old"], SIZE, use_wrist=False, skip=labels().skip_outside_yaw_window(new))


def test_auxiliary_rotation_head(data, demos, tmp_path):
    """aux_rotation adds 3 targets (the turn to the grasp) to the auxiliary head; demos that
    do not say which layout they are are refused by name; configs check the combination."""
    rng = np.random.default_rng(0)
    rot = rng.uniform(-1, 1, (len(data), 3)).astype(np.float32)
    rot[::5] = np.nan  # unknown frames (after an expert retry) stay out of the loss
    rdata = replace(data, grasp_rotation=rot)
    cfg = replace(CFG, aux_weight=1.0, aux_rotation=True, epochs=2)
    assert rdata.aux_targets(np.arange(4), rotation=True).shape == (4, lvc.AUX_DIM + lvc.AUX_ROT_DIM)
    res = lv.train(rdata, tmp_path / "rot", cfg)
    assert all(np.isfinite(h["aux_loss"]) for h in res["history"])
    model, meta = lv.load_model(tmp_path / "rot")
    tok = torch.from_numpy(lv.encode_text(INSTR["red"], meta["vocab"], cfg.max_tokens)[None])
    with torch.inference_mode():
        _, aux = model(torch.zeros(1, SIZE, SIZE, 3, dtype=torch.uint8), torch.zeros(1, 8), tok,
                       return_aux=True)
    assert aux.shape == (1, lvc.AUX_DIM + lvc.AUX_ROT_DIM)
    with pytest.raises(InputError, match="grasp rotation"):
        lv.train(data, tmp_path / "norot", cfg)  # loaded without the rotation targets
    with pytest.raises(InputError, match="architecture differs.*aux_rotation"):
        lv.train(rdata, tmp_path / "mix", replace(cfg, aux_rotation=False), init=tmp_path / "rot")
    with pytest.raises(ValueError, match="aux_rotation needs aux_weight > 0"):
        replace(CFG, aux_rotation=True)
    # the toy demos do not record a suite, task and init state: no expert to ask
    with pytest.raises(InputError, match="suite, task_id and init_state"):
        lv.load_demos([demos], SIZE, use_wrist=False, grasp_rotation=labels().grasp_rotation_targets)


def test_instruction_changes_the_actions(trained):
    policy = lv.LocalVLAPolicy(trained)
    img, _ = _scene(np.random.default_rng(5))
    obs = _obs(img, np.zeros(8))
    a = policy.infer(obs, INSTR["red"])
    b = policy.infer(obs, INSTR["blue"])
    assert np.abs(a - b).max() > 0.2
    assert np.array_equal(a, policy.infer(obs, INSTR["red"]))  # deterministic
    with pytest.raises(PolicyError, match="no word this policy was trained on"):
        policy.infer(obs, "zzz qqq")
    with pytest.raises(PolicyError, match="agentview_image"):
        policy.infer({k: v for k, v in obs.items() if k != "agentview_image"}, INSTR["red"])


def test_checkpoint_round_trip_without_pickle(trained, tmp_path):
    model, meta = lv.load_model(trained)
    assert meta["format"] == lvc.CHECKPOINT_FORMAT and meta["train"]["synthetic_demos"] is True
    json.loads((trained / lvc.CONFIG_FILE).read_text())  # plain JSON config
    sd = torch.load(trained / lvc.WEIGHTS_FILE, weights_only=True)  # tensors only
    assert all(isinstance(v, torch.Tensor) for v in sd.values())
    copy = tmp_path / "copy"
    modeling.save_checkpoint(copy, model, None, meta)
    again, _ = lv.load_model(copy)
    x = torch.randint(0, 256, (2, SIZE, SIZE, 3), dtype=torch.uint8)
    tok = torch.from_numpy(np.stack([lv.encode_text(INSTR["red"], meta["vocab"], CFG.max_tokens)] * 2))
    with torch.inference_mode():
        assert torch.equal(model(x, torch.zeros(2, 8), tok), again(x, torch.zeros(2, 8), tok))
    # bad checkpoints are named
    with pytest.raises(InputError, match="config.json is missing"):
        lv.load_model(tmp_path / "nothing")
    (copy / lvc.CONFIG_FILE).write_text("{not json")
    with pytest.raises(InputError, match="not JSON"):
        lv.load_model(copy)
    meta2 = dict(meta, config=dict(meta["config"], hidden=CFG.hidden * 2))
    (copy / lvc.CONFIG_FILE).write_text(json.dumps(meta2))
    with pytest.raises(InputError, match="does not fit"):
        lv.load_model(copy)
    (copy / lvc.CONFIG_FILE).write_text(json.dumps(dict(meta, format="other/9")))
    with pytest.raises(InputError, match="format"):
        lv.load_model(copy)


@pytest.mark.parametrize("ema_decay,gripper", [(0.0, False), (0.9, False), (0.0, True)],
                         ids=["plain", "ema", "gripper"])
def test_interrupted_then_resumed_equals_uninterrupted(data, tmp_path, ema_decay, gripper):
    # augmentation on: its randomness must resume too; with an EMA, both the averaged weights
    # (the policy) and the trained ones (in the training state) must resume; so must the
    # gripper-opening dropout's draws
    cfg = replace(CFG, epochs=3, shift_pad=2, ema_decay=ema_decay)
    if gripper:
        cfg = replace(cfg, gripper_dropout=0.5, gripper_switch_weight=5.0)
        # give the toy frames gripper openings to hide and commands that switch mid-episode
        rng = np.random.default_rng(3)
        states, actions = data.states.copy(), data.actions.copy()
        states[:, 6] = rng.uniform(0.0, 0.04, len(states))
        states[:, 7] = -states[:, 6]
        actions[3::6, 6] *= -1
        data = replace(data, states=states, actions=actions)
        assert data.gripper_switches(np.arange(len(data)), cfg.horizon).any()
    full = lv.train(data, tmp_path / "full", cfg)
    part = lv.train(data, tmp_path / "cut", cfg, stop_after_steps=5, save_every_steps=2)
    assert part["step"] == 5 < full["step"]
    # a kill between the two renames of a save leaves only <name>.old: that one is used
    (tmp_path / "cut").rename(tmp_path / "cut.old")
    res = lv.train(data, tmp_path / "cut", cfg)
    assert res["resumed_from_step"] == 5 and res["step"] == full["step"]
    a = torch.load(tmp_path / "full" / lvc.WEIGHTS_FILE, weights_only=True)
    b = torch.load(tmp_path / "cut" / lvc.WEIGHTS_FILE, weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert lv.train(data, tmp_path / "cut", cfg)["already_done"] is True
    with pytest.raises(InputError, match="another config or data set"):
        lv.train(data, tmp_path / "cut", replace(cfg, seed=1))


def test_ema_policy_is_the_average_of_the_trained_weights(data, tmp_path):
    cfg = replace(CFG, ema_decay=0.95)
    lv.train(data, tmp_path / "ema", cfg)
    lv.train(data, tmp_path / "plain", replace(cfg, ema_decay=0.0))
    policy = torch.load(tmp_path / "ema" / lvc.WEIGHTS_FILE, weights_only=True)
    raw = torch.load(tmp_path / "ema" / lvc.TRAIN_STATE_FILE, weights_only=True)["raw_model"]
    plain = torch.load(tmp_path / "plain" / lvc.WEIGHTS_FILE, weights_only=True)
    # the averaging does not touch training: the trained weights are the plain run's ...
    assert all(torch.equal(raw[k], plain[k]) for k in plain)
    # ... but the policy runs their average: near the last weights, not equal to them
    floats = [k for k in raw if raw[k].is_floating_point()]
    diff = max(float((policy[k] - raw[k]).abs().max()) for k in floats)
    assert 1e-4 < diff < max(float(raw[k].abs().max()) for k in floats)
    # and the averaged policy works: it points at the named square on fresh scenes
    pol = lv.LocalVLAPolicy(tmp_path / "ema")
    rng = np.random.default_rng(7)
    right = 0
    for _ in range(10):
        img, centres = _scene(rng)
        for colour in COLOURS:
            other = "blue" if colour == "red" else "red"
            a = pol.infer(_obs(img, np.zeros(8)), INSTR[colour])[0, :2]
            right += np.linalg.norm(a - 0.8 * centres[colour]) < np.linalg.norm(a - 0.8 * centres[other])
    assert right >= 15, right  # of 20; chance is ~10
    with pytest.raises(ValueError, match=r"ema_decay must be in \[0, 1\), got 1.0"):
        replace(cfg, ema_decay=1.0)


def test_fine_tuning_starts_from_the_init_checkpoint(trained, data, tmp_path):
    cfg = replace(CFG, epochs=1)
    scratch = lv.train(data, tmp_path / "scratch", cfg)
    tuned = lv.train(data, tmp_path / "tuned", cfg, init=trained)
    assert tuned["history"][0]["loss"] < 0.5 * scratch["history"][0]["loss"]
    assert lv.read_meta(tmp_path / "tuned")["train"]["init"] == str(trained)
    with pytest.raises(InputError, match="architecture differs"):
        lv.train(data, tmp_path / "other", replace(cfg, hidden=CFG.hidden * 2), init=trained)


def test_same_seed_same_weights_other_seed_differs(data, tmp_path):
    cfg = replace(CFG, epochs=1)
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        lv.train(data, tmp_path / name, replace(cfg, seed=seed))
    w = {n: torch.load(tmp_path / n / lvc.WEIGHTS_FILE, weights_only=True) for n in "abc"}
    assert all(torch.equal(w["a"][k], w["b"][k]) for k in w["a"])
    assert not all(torch.equal(w["a"][k], w["c"][k]) for k in w["a"])


def test_registry_resolves_local_path(trained):
    from signvla.rollout.episode import policy_cameras
    from signvla.rollout.policies import make_policy, policy_names

    assert "local:PATH" in policy_names()
    for name in (f"local:{trained}", f"local://{trained}"):
        p = make_policy(name)
        assert isinstance(p, lv.LocalVLAPolicy) and isinstance(p, Policy)
        m = p.metadata
        assert m.name == f"local:{trained}" and m.action_horizon == CFG.horizon and m.needs_images
        assert m.extra["replan_steps"] == CFG.replan_steps and m.extra["image_size"] == SIZE
        assert policy_cameras(m) == ("agentview",)  # the harness renders only what it reads
    with pytest.raises(InputError, match="not a local VLA checkpoint"):
        make_policy("local:/nonexistent/ckpt")
    with pytest.raises(KeyError, match="names no checkpoint"):
        make_policy("local:")


def test_train_policy_cli(demos, tmp_path, capsys):
    from signvla import cli

    out = tmp_path / "cli_ckpt"
    args = ["train-policy", "--data", str(demos), "--out", str(out), "--preset", "tiny",
            "--epochs", "1", "--max-episodes", "4", "--json"]
    assert cli.main(args) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["step"] == res["total_steps"] == 1 and res["data"]["episodes"] == 4
    assert (out / lvc.CONFIG_FILE).exists()
    assert cli.main(["train-policy", "--data", str(demos), "--out", str(out), "--preset", "nope"]) == 1
    assert "unknown local VLA preset 'nope'" in capsys.readouterr().err
    assert cli.main(["train-policy", "--data", str(tmp_path / "none"), "--out", str(out)]) == 1
    assert "is not a LeRobot dataset" in capsys.readouterr().err
    # --out naming a folder of something else (a data set) is refused, and the folder kept
    other = tmp_path / "my_dataset"
    (other / "landmarks").mkdir(parents=True)
    (other / "splits.csv").write_text("Participant ID,Gloss\n")
    assert cli.main(["train-policy", "--data", str(demos), "--out", str(other), "--preset", "tiny",
                     "--epochs", "1", "--max-episodes", "4"]) == 1
    assert "not a local VLA checkpoint" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["landmarks", "splits.csv"]
    with pytest.raises(InputError, match="not a local VLA checkpoint"):
        modeling.save_checkpoint(other, None, None, {})  # the save itself refuses too
    assert (other / "splits.csv").exists()


@pytest.mark.sim
@pytest.mark.slow
def test_runs_in_the_real_tabletop_env_through_the_harness(trained):
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    from signvla.rollout.episode import policy_cameras, run_episode
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig

    policy = make_policy(f"local:{trained}")
    env = make_env("object", 0, SimConfig(image_size=SIZE, cameras=policy_cameras(policy.metadata)))
    try:
        seen = []
        r = run_episode(env, policy, 0, max_steps=6, num_wait_steps=1,
                        on_step=lambda o, a, n, i: seen.append((o, a)))
    finally:
        env.close()
    assert r.policy_errors == 0 and r.steps == 6
    assert "robot0_eye_in_hand_image" not in seen[0][0]  # only the agent view was rendered
    assert seen[0][0]["agentview_image"].shape == (SIZE, SIZE, 3)
    assert all(np.abs(a).max() <= 1.0 for _, a in seen)


@pytest.mark.sim
@pytest.mark.slow
def test_dagger_round_the_learner_drives_the_expert_labels(trained, tmp_path):
    """A DAgger round on the real tabletop env: the (toy) learner drives, every frame is
    labelled by the scripted expert, failed episodes are kept, the folder resumes."""
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    from signvla.policy.lerobot import LeRobotReader

    out = tmp_path / "dagger"
    res = collect_demos(out, "object", init_states=[10], tasks=[6], image_size=SIZE,
                           learner=str(trained), beta=0.5, replan_steps=1)
    assert res["recorded"] == 1  # kept whether or not the toy learner succeeded
    ep = LeRobotReader(out).read(0)
    assert ep.extra["dagger"] == {"learner": f"local:{trained}", "beta": 0.5, "replan_steps": 1}
    assert ep.env_state is not None and ep.env_state.shape == (len(ep.actions), 6)
    assert set(np.unique(ep.actions[:, 6])) <= {-1.0, 1.0}  # the expert's binary gripper labels
    expert = collect_demos(tmp_path / "expert", "object", init_states=[10], tasks=[6],
                              image_size=SIZE)
    e = LeRobotReader(tmp_path / "expert").read(0)
    n = min(len(e.states), len(ep.states))
    assert expert["recorded"] == 1 and np.abs(e.states[:n, :3] - ep.states[:n, :3]).max() > 0.01
    again = collect_demos(out, "object", init_states=[10], tasks=[6], image_size=SIZE,
                             learner=str(trained), beta=0.5)
    assert again["recorded"] == 0 and again["skipped_existing"] == 1
    with pytest.raises(InputError, match="beta"):
        collect_demos(out, "object", init_states=[10], learner=str(trained), beta=2.0)
    with pytest.raises(InputError, match="no noise"):
        collect_demos(out, "object", init_states=[10], learner=str(trained), noise=0.3)
    with pytest.raises(InputError, match="replan_steps"):
        collect_demos(out, "object", init_states=[10], replan_steps=8)


@pytest.mark.slow
def test_grasp_rotation_targets_are_what_the_expert_turns_by(tmp_path):
    """On the real tabletop: the grasp yaw recomputed from a demo's (suite, task, init state)
    is the one the expert used in that demo, so the rotation target times the expert's gain
    is its recorded rotation action (wherever that is not clipped)."""
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    from signvla.sim.expert import ExpertConfig

    collect_demos(tmp_path / "d", "object", init_states=[10, 11], tasks=[1], image_size=SIZE)
    d = lv.load_demos([tmp_path / "d"], SIZE, use_wrist=False, grasp_rotation=labels().grasp_rotation_targets)
    assert d.grasp_rotation.shape == (len(d), 3)
    known = ~np.isnan(d.grasp_rotation[:, 0])
    assert known.mean() > 0.5  # unknown only after an expert retry
    recorded = d.actions[known, 3:6]
    predicted = np.clip(ExpertConfig().rot_gain * d.grasp_rotation[known], -1.0, 1.0)
    np.testing.assert_allclose(predicted, recorded, atol=1e-3)
    assert np.abs(recorded).max() > 0.5  # the expert did turn (the check is not vacuous)
    yaws = labels().expert_grasp_yaws([("object", 1, 10), ("object", 1, 11)])
    assert len(set(np.round(list(yaws.values()), 3))) == 2  # layouts differ, so do the grasps
