"""The LIBERO-style tabletop environment on robosuite + MuJoCo.

Franka Panda, OSC_POSE (delta, base frame == world axes here), 20 Hz, 7-dim actions in
[-1, 1] (gripper -1 open / +1 close), LIBERO's observation keys, fixed init states per task,
success from :mod:`signvla.sim.predicates`.

Images. We render with ``mujoco.Renderer`` directly (robosuite's camera observables are not
used: they render every camera at every step whether a policy looks or not). ``mujoco.Renderer``
returns rows top-first; LIBERO's arrays (robosuite's OpenGL convention) are bottom-row-first,
i.e. vertically flipped. We return exactly that: ``obs["agentview_image"] == upright[::-1]``.
Clients then rotate 180 degrees (``img[::-1, ::-1]``) as they do for real LIBERO, which gives
them LIBERO's training orientation (the upright view mirrored left-right). ``upright_image``
undoes the flip for people.

Privileged state for scripted experts: ``<object>_pos`` (world, metres) and ``<object>_quat``
(x, y, z, w) for every object on the table, e.g. ``cream_cheese_pos``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError, SignVLAError
from signvla.policy.orientation import from_upright, to_policy, to_upright
from signvla.sim.base import CAMERAS, CONTROL_HZ, TaskSpec, check_camera_config
from signvla.sim.gl import release_gl_context
from signvla.sim.init_states import load_init_states
from signvla.sim.objects import ObjectSpec, get_object, object_key
from signvla.sim.predicates import goal_met
from signvla.sim.suites import SimTask, get_sim_task

IMAGE_KEYS = {c: f"{c}_image" for c in CAMERAS}  # camera -> observation key
TABLE_TOP_Z = 0.8  # world height of the table top (robosuite's Lift table)
TABLE_SIZE = (0.8, 1.0, 0.05)  # full table size (x, y, thickness)
# The agent-view camera: further back and higher than robosuite's default so the whole
# workspace (and the gripper above it) is in view, looking down 46 degrees at the table.
AGENTVIEW_POS = (0.55, 0.0, 1.45)
AGENTVIEW_PITCH_DEG = 46.0
TABLE_RGBA = (0.62, 0.50, 0.38, 1.0)  # light wood: white cartons and plates stand out
ROBOT_KEYS = ("robot0_joint_pos", "robot0_joint_pos_cos", "robot0_joint_pos_sin",
              "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos",
              "robot0_gripper_qvel")


@dataclass(frozen=True)
class SimConfig:
    """How an environment is built."""

    image_size: int = 128  # square render size of every camera (LIBERO 128; GR00T/openpi 256)
    cameras: tuple[str, ...] = CAMERAS  # which cameras to render
    render: bool = True  # False: no images (policies with needs_images=False run ~20x faster)
    control_freq: int = CONTROL_HZ  # policy steps per second (LIBERO: 20)
    privileged: bool = True  # add <object>_pos/_quat keys (scripted expert, recording)
    # "fast": no reflections, shadows or multisampling (~4x faster on CPU); "full": all of them.
    # None: each simulator's default (tabletop "fast"; real LIBERO "full", LIBERO's own renderer)
    render_quality: str | None = None

    def __post_init__(self) -> None:
        check_camera_config(self)


def _import_robosuite_quietly():
    """robosuite nags at import (private macro file, optional robot models) and logs every
    controller load at INFO; keep its errors, drop the rest."""
    logger = logging.getLogger("robosuite_logs")
    logger.disabled = True
    try:
        mod = require("robosuite", purpose="the tabletop simulation")
    finally:
        logger.disabled = False
    logger.setLevel(logging.ERROR)
    for h in logger.handlers:
        h.setLevel(logging.ERROR)
    return mod


def _quat_wxyz_from_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _mat_to_quat_wxyz(r: np.ndarray) -> np.ndarray:
    mujoco = require("mujoco")
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=np.float64).reshape(-1))
    return q


def _make_object(spec: ObjectSpec):
    """A robosuite CompositeObject from our primitive spec."""
    from robosuite.models.objects import CompositeObject

    sizes, types, locs, quats, rgbas, frictions, condims = [], [], [], [], [], [], []
    for g in spec.geoms:
        types.append(g.kind)
        sizes.append(np.array(g.size, dtype=float))
        locs.append(np.array(g.pos, dtype=float))
        quats.append(tuple(_quat_wxyz_from_yaw(g.yaw)))
        rgbas.append(tuple(g.rgba))
        frictions.append(tuple(spec.friction))
        condims.append(6 if spec.rolls else 4)
    return CompositeObject(
        name=spec.key, total_size=np.array(spec.half_size), geom_types=types, geom_sizes=sizes,
        geom_locations=locs, geom_quats=quats, geom_rgbas=rgbas, geom_frictions=frictions,
        geom_condims=condims, density=spec.density, solref=(0.01, 1.0), solimp=(0.95, 0.99, 0.001),
        locations_relative_to_center=True, joints="default")


@lru_cache(maxsize=1)
def _env_class():
    """The robosuite environment class, built on first use (robosuite imports lazily)."""
    _import_robosuite_quietly()
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.arenas import TableArena
    from robosuite.models.tasks import ManipulationTask

    class SignVLATabletop(ManipulationEnv):
        """A table, a Panda and the task's objects; placement comes from fixed init states."""

        def __init__(self, sim_task: SimTask, **kw: Any) -> None:
            self.sim_task = sim_task
            self.specs = {n: get_object(n) for n in sim_task.spec.objects}
            self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
            super().__init__(**kw)

        def _load_model(self) -> None:
            super()._load_model()
            xpos = self.robots[0].robot_model.base_xpos_offset["table"](TABLE_SIZE[0])
            self.robots[0].robot_model.set_base_xpos(xpos)
            arena = TableArena(table_full_size=TABLE_SIZE, table_friction=(1.0, 5e-3, 1e-4),
                               table_offset=self.table_offset)
            arena.set_origin([0, 0, 0])
            self.objects = {n: _make_object(s) for n, s in self.specs.items()}
            self.model = ManipulationTask(mujoco_arena=arena,
                                          mujoco_robots=[r.robot_model for r in self.robots],
                                          mujoco_objects=list(self.objects.values()))

        def _setup_references(self) -> None:
            super()._setup_references()
            self.obj_body_ids = {n: self.sim.model.body_name2id(o.root_body)
                                 for n, o in self.objects.items()}

        def reward(self, action=None) -> float:
            return 0.0

    return SignVLATabletop


def _controller_config() -> dict:
    from robosuite.controllers import load_composite_controller_config

    cfg = load_composite_controller_config(controller="BASIC", robot="Panda")
    cfg["body_parts"] = {"right": cfg["body_parts"]["right"]}  # the Panda has one arm, no base
    return cfg


# the orientations are decided in signvla.policy.orientation; these are their tabletop names
upright_image = to_upright
rotate_180 = to_policy


class TabletopEnv:
    """One task of a suite; implements :class:`signvla.sim.base.Environment`."""

    def __init__(self, suite: str, task_id: int, config: SimConfig = SimConfig(),
                 init_states: np.ndarray | None = None) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        self.sim_task = get_sim_task(suite, task_id)
        self.config = config
        cls = _env_class()
        self._env = cls(
            self.sim_task, robots="Panda", controller_configs=_controller_config(),
            gripper_types="default", initialization_noise=None, use_camera_obs=False,
            has_renderer=False, has_offscreen_renderer=False, control_freq=config.control_freq,
            horizon=100000, ignore_done=True, hard_reset=False, lite_physics=True)
        self._env.reset()
        self._sim = self._env.sim
        self._model = self._sim.model._model
        self._data = self._sim.data._data
        self._renderers: dict[int, Any] = {}  # size -> mujoco.Renderer (policy view, video view)
        self._init_states = init_states
        self._gripper = self._env.robots[0].gripper
        if isinstance(self._gripper, dict):
            self._gripper = next(iter(self._gripper.values()))
        self._start_pos: dict[str, np.ndarray] = {}
        self._steps = 0
        self._style_scene()

    def _style_scene(self) -> None:
        """Camera pose and table colour (visual only: physics and init states are unaffected)."""
        m = self._model
        cid = m.camera("agentview").id
        p = np.radians(AGENTVIEW_PITCH_DEG)
        z = np.array([np.cos(p), 0.0, np.sin(p)])  # MuJoCo cameras look along -z
        y = np.array([-np.sin(p), 0.0, np.cos(p)])  # image up
        rot = np.stack([np.cross(y, z), y, z], axis=1)
        m.cam_pos[cid] = AGENTVIEW_POS
        m.cam_quat[cid] = _mat_to_quat_wxyz(rot)
        gid = m.geom("table_visual").id
        m.geom_matid[gid] = -1
        m.geom_rgba[gid] = TABLE_RGBA

    # -- Environment protocol ---------------------------------------------------------------
    @property
    def task(self) -> TaskSpec:
        return self.sim_task.spec

    @property
    def num_init_states(self) -> int:
        return len(self.init_states)

    @property
    def init_states(self) -> np.ndarray:
        if self._init_states is None:
            self._init_states = load_init_states(self.task.suite, self.task.task_id)
        return self._init_states

    def reset(self, init_state: int = 0) -> dict[str, Any]:
        states = self.init_states
        if not 0 <= int(init_state) < len(states):
            raise InputError(f"init_state {init_state!r} out of range: task {self.task.name!r} "
                             f"has {len(states)} fixed init states (0..{len(states) - 1})")
        self._env.reset()
        self.set_flat_state(states[int(init_state)])
        self._steps = 0
        self._start_pos = {n: p.copy() for n, (p, _) in self.object_poses().items()}
        return self.observation()

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,) or not np.isfinite(a).all():
            raise InputError(f"action must be 7 finite floats, got shape {a.shape}: {a!r}")
        raw = self._env.step(np.clip(a, -1.0, 1.0))[0]
        self._steps += 1
        ok = self.success()
        return self.observation(raw=raw), float(ok), ok, {"success": ok, "step": self._steps}

    def success(self) -> bool:
        goal = self.sim_task.goal
        return goal_met(goal, self.object_poses(), self._env.specs, self._start_pos,
                        TABLE_TOP_Z, released=not self.grasping(goal.object))

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
        self._env.close()

    # -- state -------------------------------------------------------------------------------
    def flat_state(self) -> np.ndarray:
        """MuJoCo state (time, qpos, qvel) like LIBERO's init files."""
        return np.asarray(self._sim.get_state().flatten(), dtype=np.float64)

    def set_flat_state(self, state: np.ndarray) -> None:
        want = 1 + self._model.nq + self._model.nv
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (want,):
            raise SignVLAError(
                f"init state has {state.shape} values, the model of task {self.task.name!r} "
                f"needs ({want},): the stored init states are stale; regenerate them with "
                f"'signvla sim init-states --suite {self.task.suite}'")
        self._sim.set_state_from_flattened(state)
        self._sim.forward()
        robot = self._env.robots[0]
        robot.composite_controller.update_state()
        robot.composite_controller.reset()
        self._env._update_observables(force=True)

    def place_objects(self, layout: dict[str, tuple[float, float, float]]) -> None:
        """Put each object upright at table coordinates (x, y, yaw), resting on the table."""
        for name, (x, y, yaw) in layout.items():
            obj = self._env.objects[name]
            z = TABLE_TOP_Z + self._env.specs[name].half_size[2] + 0.002
            qpos = np.concatenate([[x, y, z], _quat_wxyz_from_yaw(yaw)])
            self._sim.data.set_joint_qpos(obj.joints[0], qpos)
        self._sim.forward()

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """name -> (world position, quaternion w, x, y, z)."""
        d = self._data
        return {n: (d.xpos[i].copy(), d.xquat[i].copy()) for n, i in self._env.obj_body_ids.items()}

    def grasping(self, name: str) -> bool:
        """True while either finger pad touches object ``name``."""
        return bool(self._env.check_contact(self._gripper, self._env.objects[name]))

    @property
    def start_positions(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self._start_pos.items()}

    # -- observations ------------------------------------------------------------------------
    def observation(self, render: bool | None = None, raw: dict | None = None) -> dict[str, Any]:
        """LIBERO-keyed observation; ``raw`` reuses robosuite's observables from a step."""
        if raw is None:
            raw = self._env._get_observations(force_update=True)
        obs: dict[str, Any] = {k: np.asarray(raw[k], dtype=np.float64) for k in ROBOT_KEYS}
        if self.config.privileged:
            for n, (p, q) in self.object_poses().items():
                k = object_key(n)
                obs[f"{k}_pos"] = p
                obs[f"{k}_quat"] = np.array([q[1], q[2], q[3], q[0]])  # xyzw like robosuite
        if self.config.render if render is None else render:
            obs.update(self.render())
        return obs

    def render(self, cameras: tuple[str, ...] | None = None, size: int | None = None) -> dict[str, np.ndarray]:
        """LIBERO-orientation uint8 images (H, W, 3) keyed like LIBERO (``agentview_image``)."""
        mujoco = require("mujoco")
        size = int(size or self.config.image_size)
        renderer = self._renderers.get(size)
        if renderer is None:  # one per size: the policy's 64 px and the demo's 256 px view
            # alternate every step, and re-creating a GL context each time cost more than a render
            self._model.vis.global_.offwidth = max(self._model.vis.global_.offwidth, size)
            self._model.vis.global_.offheight = max(self._model.vis.global_.offheight, size)
            fast = self.config.render_quality != "full"
            self._model.vis.quality.offsamples = 0 if fast else 4
            renderer = self._renderers[size] = mujoco.Renderer(self._model, height=size, width=size)
            self._scene_opt = mujoco.MjvOption()
            self._scene_opt.geomgroup[:] = 0
            self._scene_opt.geomgroup[1] = 1  # robosuite's visual geoms; group 0 is collision
        out = {}
        for cam in cameras or self.config.cameras:
            renderer.update_scene(self._data, camera=cam, scene_option=self._scene_opt)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = (
                self.config.render_quality == "full")
            out[IMAGE_KEYS[cam]] = from_upright(renderer.render())
        release_gl_context()  # another thread (a server's control loop) may render next
        return out

    def __enter__(self) -> TabletopEnv:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def task_positions(env, obs: dict) -> np.ndarray | None:
    """World positions of the task's object and of where it must go, (6,): LeRobot's
    ``observation.environment_state`` of our demos (auxiliary targets for learned policies; a
    policy never gets them at run time). None where the environment cannot tell (an observation
    without privileged keys); :func:`signvla.sim.envs.task_positions` also serves real LIBERO."""
    from signvla.sim.suites import DIRECTIONS, MOVE_DISTANCE

    sim_task = getattr(env, "sim_task", None)
    if sim_task is None:
        return None
    goal = sim_task.goal
    key = f"{object_key(goal.object)}_pos"
    if key not in obs:
        return None
    here = np.asarray(obs[key], dtype=np.float64)
    if goal.relation == "move":
        dx, dy = DIRECTIONS[str(goal.direction)]
        start = env.start_positions.get(goal.object, here)
        there = np.asarray(start, dtype=np.float64) + np.array([dx, dy, 0.0]) * MOVE_DISTANCE
    else:
        there = np.asarray(obs[f"{object_key(str(goal.target))}_pos"], dtype=np.float64)
    return np.concatenate([here, there]).astype(np.float32)
