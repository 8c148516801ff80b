"""LIBERO <-> GR00T / openpi / OpenVLA mappings: exact keys, shapes, rotations, conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from signvla.errors import InputError
from signvla.policy import mapping as m


def libero_obs(seed: int = 0, size: int = 256) -> dict:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    q *= np.sign(q[3]) or 1.0
    return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eef_pos": rng.uniform(-0.5, 1.2, 3), "robot0_eef_quat": q,
            "robot0_gripper_qpos": np.array([0.03, -0.03]), "milk_pos": np.array([0.1, 0.2, 0.9]),
            "milk_quat": np.array([0, 0, 0, 1.0])}


def test_quat2axisangle_matches_robosuite_reference_values():
    # 90 degrees about z: q = (0, 0, sin 45, cos 45)
    q = np.array([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    assert np.allclose(m.quat2axisangle(q), [0, 0, math.pi / 2])
    assert np.allclose(m.quat2axisangle([0, 0, 0, 1]), 0)
    assert np.allclose(m.quat2axisangle([1, 0, 0, 0]), [math.pi, 0, 0])  # w = 0: angle pi


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-3))
@example([0.0, 0.0, 7.94728597e-08, -1.0])  # the near-(w = -1) case hypothesis once found
def test_axisangle2quat_inverts_quat2axisangle(v):
    q = np.asarray(v) / np.linalg.norm(v)
    back = m.axisangle2quat(m.quat2axisangle(q))
    if np.allclose(m.quat2axisangle(q), 0):
        assert np.allclose(back, [0, 0, 0, 1])
    elif abs(q[3]) < 0.999:
        assert np.allclose(back, q, atol=1e-6)  # the same quaternion, not just up to sign
    else:  # near w = -1 upstream's formula itself loses digits: it takes sin(angle/2) from
        # sqrt(1 - w^2), whose relative error is ~1e-16 / (1 - w^2) (hypothesis found a
        # quaternion with x = y = 0, z = 8e-8 that comes back 0.025 away); within that, the
        # rotation survives
        tol = 1e-3 + 1e-15 / (1.0 - q[3] ** 2 + 1e-300)
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < tol


def test_rotate180_and_gripper_conventions():
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert np.array_equal(m.rotate180(img), img[::-1, ::-1]) and m.rotate180(img).flags.c_contiguous
    # GR00T: [0,1] -> sign(1 - 2x): 0 -> +1 close, 1 -> -1 open
    assert m.gripper01_to_libero(np.array([0.0, 0.2, 0.8, 1.0])).tolist() == [1, 1, -1, -1]
    # OpenVLA: 2x-1, sign, times -1
    assert m.openvla_gripper_to_libero(np.array([0.0, 0.3, 0.7, 1.0])).tolist() == [1, 1, -1, -1]
    # servers invert: LIBERO g -> (1-g)/2, which maps back to g for g = +-1
    for g in (-1.0, 1.0):
        assert m.gripper01_to_libero(m.libero_to_gripper01(g)) == g
        assert m.openvla_gripper_to_libero(m.libero_to_gripper01(g)) == g


def test_resize_with_pad_matches_openpi_image_tools():
    tools = pytest.importorskip("openpi_client.image_tools", reason="openpi-client not installed")
    rng = np.random.default_rng(1)
    for shape in ((256, 256, 3), (128, 200, 3), (300, 120, 3), (2, 64, 64, 3)):
        img = rng.integers(0, 255, shape, dtype=np.uint8)
        assert np.array_equal(m.resize_with_pad(img, 224, 224), tools.resize_with_pad(img, 224, 224))
    same = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    assert m.resize_with_pad(same, 224, 224) is same


def test_gr00t_n15_observation_layout_exactly():
    obs = libero_obs()
    g = m.libero_to_gr00t(obs, "pick up the milk", batched=False)
    assert set(g) == {"video.image", "video.wrist_image", "state.x", "state.y", "state.z",
                      "state.roll", "state.pitch", "state.yaw", "state.gripper",
                      "annotation.human.action.task_description"}
    assert g["video.image"].shape == (1, 256, 256, 3) and g["video.image"].dtype == np.uint8
    assert np.array_equal(g["video.image"][0], obs["agentview_image"][::-1, ::-1])
    assert np.array_equal(g["video.wrist_image"][0], obs["robot0_eye_in_hand_image"][::-1, ::-1])
    aa = m.quat2axisangle(obs["robot0_eef_quat"])
    for i, k in enumerate(("x", "y", "z")):
        assert g[f"state.{k}"].shape == (1, 1) and g[f"state.{k}"][0, 0] == obs["robot0_eef_pos"][i]
    for i, k in enumerate(("roll", "pitch", "yaw")):
        assert g[f"state.{k}"][0, 0] == pytest.approx(aa[i])
    assert g["state.gripper"].shape == (1, 2)
    assert g["annotation.human.action.task_description"] == ["pick up the milk"]


def test_gr00t_n16_observation_has_batch_dims_and_float32_state():
    g = m.libero_to_gr00t(libero_obs(), "x", batched=True)
    assert g["video.image"].shape == (1, 1, 256, 256, 3)
    assert g["state.x"].shape == (1, 1, 1) and g["state.x"].dtype == np.float32
    assert g["state.gripper"].shape == (1, 1, 2)


@pytest.mark.parametrize("batched", [False, True])
def test_gr00t_server_side_inverse_recovers_the_libero_observation(batched):
    obs = libero_obs(3)
    back, instr = m.gr00t_to_libero_obs(m.libero_to_gr00t(obs, "put the bowl on the plate",
                                                          batched=batched))
    assert instr == "put the bowl on the plate"
    assert np.array_equal(back["agentview_image"], obs["agentview_image"])
    assert np.allclose(back["robot0_eef_pos"], obs["robot0_eef_pos"], atol=1e-6)
    assert np.allclose(back["robot0_eef_quat"], obs["robot0_eef_quat"], atol=1e-6)
    assert np.allclose(back["robot0_gripper_qpos"], obs["robot0_gripper_qpos"], atol=1e-6)


def test_gr00t_actions_roundtrip_and_gripper():
    chunk = np.zeros((16, 7), np.float32)
    chunk[:, 0] = np.linspace(-1, 1, 16)
    chunk[:8, 6], chunk[8:, 6] = 1.0, -1.0
    for batched in (False, True):
        wire = m.libero_to_gr00t_actions(chunk, batched=batched)
        assert set(wire) == {f"action.{k}" for k in m.GR00T_ACTION_KEYS}
        assert wire["action.x"].shape == ((1, 16, 1) if batched else (16, 1))
        g = wire["action.gripper"].reshape(-1)
        assert g[:8].tolist() == [0.0] * 8 and g[8:].tolist() == [1.0] * 8  # GR00T's [0,1]
        assert np.allclose(m.gr00t_to_libero_actions(wire), chunk)
    with pytest.raises(InputError, match="action.roll"):
        m.gr00t_to_libero_actions({f"action.{k}": np.zeros((16, 1)) for k in "xyz"})


def test_openpi_observation_layout_exactly():
    obs = libero_obs(size=256)
    o = m.libero_to_openpi(obs, "pick up the ketchup")
    assert set(o) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    assert o["observation/image"].shape == (224, 224, 3) and o["observation/image"].dtype == np.uint8
    want = m.resize_with_pad(obs["agentview_image"][::-1, ::-1], 224, 224)
    assert np.array_equal(o["observation/image"], want)
    s = o["observation/state"]
    assert s.shape == (8,)
    assert np.allclose(s, np.concatenate([obs["robot0_eef_pos"],
                                          m.quat2axisangle(obs["robot0_eef_quat"]),
                                          obs["robot0_gripper_qpos"]]))
    assert o["prompt"] == "pick up the ketchup"
    back, prompt = m.openpi_to_libero_obs(m.libero_to_openpi(libero_obs(size=224), "p"))
    assert prompt == "p" and np.array_equal(back["agentview_image"], libero_obs(size=224)["agentview_image"])


def test_openvla_bodies_and_actions():
    obs = libero_obs()
    body = m.libero_to_openvla(obs, "Pick up the Milk", oft=False, unnorm_key="libero_object")
    assert set(body) == {"image", "instruction", "unnorm_key"} and body["image"].shape == (224, 224, 3)
    oft = m.libero_to_openvla(obs, "x", oft=True)
    assert set(oft) == {"full_image", "wrist_image", "state", "instruction"}
    assert oft["state"].shape == (8,)
    assert m.openvla_prompt("Pick up the Milk") == \
        "In: What action should the robot take to pick up the milk?\nOut:"
    one = np.array([0.1, 0, 0, 0, 0, 0, 0.9])
    assert m.openvla_to_libero_actions(one).shape == (1, 7)
    assert m.openvla_to_libero_actions(one)[0, 6] == -1  # 0.9 -> open
    lst = [np.array([0, 0, 0, 0, 0, 0, 0.1])] * 8  # OFT's list of (7,) arrays
    assert m.openvla_to_libero_actions(lst)[:, 6].tolist() == [1.0] * 8
    with pytest.raises(InputError):
        m.openvla_to_libero_actions(np.zeros((2, 6)))


def test_privileged_patterns_and_missing_keys():
    obs = libero_obs()
    got = m.privileged_values(obs, ["<object>_pos", "robot0_eef_quat"])
    assert {"milk_pos", "robot0_eef_pos", "robot0_eef_quat"} <= set(got)
    assert "agentview_image" not in got
    with pytest.raises(InputError, match="butter_pos"):
        m.privileged_values(obs, ["butter_pos"])
    with pytest.raises(InputError, match="pattern"):
        m.privileged_values({"a": 1}, ["<object>_pos"])


def test_missing_observation_keys_are_named():
    obs = libero_obs()
    del obs["robot0_eef_quat"]
    with pytest.raises(InputError, match="robot0_eef_quat"):
        m.libero_to_openpi(obs, "x")
    obs = libero_obs()
    del obs["agentview_image"]
    with pytest.raises(InputError, match="agentview_image"):
        m.libero_to_gr00t(obs, "x", batched=False)


def test_orientations_are_decided_in_one_place():
    """Observation arrays are bottom-row-first (OpenGL); policies get them rotated 180 degrees
    (LIBERO's training orientation); people get the upright view. An asymmetric image tells
    each apart, and the conversions compose."""
    from signvla.policy import orientation as o

    upright = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    obs = o.from_upright(upright)
    np.testing.assert_array_equal(obs, upright[::-1])
    np.testing.assert_array_equal(o.to_upright(obs), upright)
    np.testing.assert_array_equal(o.to_policy(obs), upright[:, ::-1])  # mirrored left-right
    np.testing.assert_array_equal(o.policy_to_upright(o.to_policy(obs)), upright)
    assert o.to_policy(obs).flags["C_CONTIGUOUS"] and o.to_upright(obs).flags["C_CONTIGUOUS"]


def test_demo_robot_panel_is_the_upright_view_not_the_policy_mirror():
    """The demo video's robot half shows what sim render and the web page show (it used to be
    the left-right mirror)."""
    pytest.importorskip("cv2", reason="the demo video needs OpenCV (extra 'vision')")
    from types import SimpleNamespace

    from signvla.app.demo import Compositor
    from signvla.policy.orientation import from_upright

    h = 96
    upright = np.zeros((h, h, 3), np.uint8)
    upright[:, : h // 2] = (255, 0, 0)  # left half red
    upright[:, h // 2:] = (0, 0, 255)  # right half blue
    upright[-8:] = (0, 255, 0)  # a green floor at the bottom
    frames = []
    env = SimpleNamespace(render=lambda cams, size: {"agentview_image": from_upright(upright)})
    comp = Compositor(SimpleNamespace(write=frames.append), env, None, "scripted", "task", h, True)
    comp.signer = np.zeros((h, h * 4 // 3, 3), np.uint8)
    comp.on_step(SimpleNamespace(mode="act", index=0, instruction="", success=False, version=1), {})
    robot = frames[0][:, h * 4 // 3:]
    row = int(h * 0.7)  # below the status lines drawn at the top
    assert tuple(robot[row, h // 8]) == (255, 0, 0) and tuple(robot[row, -h // 8]) == (0, 0, 255)
    assert tuple(robot[-3, h // 2]) == (0, 255, 0)
