"""What the scripted expert would do for a recorded demo: training-time labels from the simulator.

A learned policy never gets these at run time. They are recomputed per demo episode from what
the episode records (suite, task, init state), by resetting the same layout and asking the
expert, so old demo folders gain targets without re-recording. Training code receives them
through hooks (:func:`signvla.policy.local_vla.data.load_demos` takes ``skip`` and
``grasp_rotation``), so the policy stage never imports the simulator.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy.base import NOOP_ACTION
from signvla.policy.lerobot import DemoEpisode
from signvla.sim.base import NUM_WAIT_STEPS
from signvla.sim.expert import R_DOWN, ExpertConfig, ScriptedPolicy, is_round
from signvla.sim.objects import get_object
from signvla.sim.suites import get_sim_task


def rotation_to_grasp(states: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 3) axis-angle of ``R_des R_cur^T`` with ``R_des = Rz(yaw) R_DOWN``: the rotation
    the scripted expert's orientation controller drives to zero (its rotation action is this,
    times a gain, clipped). ``states`` are LIBERO 8-d states (axis-angle at 3:6)."""
    # scipy comes with the 'sim' extra (robosuite needs it), as do the demos this serves
    Rotation = require("scipy.spatial.transform", extra="sim",
                       purpose="grasp-rotation targets").Rotation
    yaw = np.asarray(yaw, np.float64)
    r_cur = Rotation.from_rotvec(np.asarray(states, np.float64)[:, 3:6])
    r_des = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_matrix(R_DOWN)
    return (r_des * r_cur.inv()).as_rotvec().astype(np.float32)


def expert_grasp_yaws(episodes: Sequence[tuple[str, int, int]], progress: Callable | None = None
                      ) -> dict[tuple[str, int, int], float]:
    """The grasp yaw the scripted expert chooses for each ``(suite, task_id, init_state)``:
    the layout is reset, LIBERO's wait steps run, and the expert is asked once (it chooses the
    yaw at its first step, from the object's orientation and the room around it). (An expert
    retry after a failed grasp may choose another yaw; the first choice is what is returned.)"""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from signvla.sim.layout_states import layout_env
    from signvla.sim.tabletop import SimConfig

    keys = sorted(set(episodes))
    out: dict[tuple[str, int, int], float] = {}
    bar = progress(len(keys)) if progress else None
    env, env_key = None, None
    try:
        for suite, task_id, k in keys:
            if env_key != (suite, task_id):  # keys are sorted: one environment per task
                if env is not None:
                    env.close()
                top = max(kk for ss, tt, kk in keys if (ss, tt) == (suite, task_id))
                env, env_key = layout_env(suite, task_id, top, SimConfig(render=False)), (suite, task_id)
            obs = env.reset(k)
            for _ in range(NUM_WAIT_STEPS):
                obs, *_ = env.step(NOOP_ACTION)
            expert = ScriptedPolicy()
            expert.infer(obs, env.task.instruction)
            out[(suite, task_id, k)] = float(expert.debug_state()["yaw"])
            if bar is not None:
                bar.update(1)
    finally:
        if env is not None:
            env.close()
        if bar is not None:
            bar.close()
    return out


def grasp_yaws_at_close(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Grip-site yaw (radians, in [-pi, pi); 0 = the scripted expert's R_DOWN) at every
    step where the recorded gripper command switches to close: the grasp yaw the demo took,
    in the expert's convention (``R = Rz(yaw) R_DOWN``). Empty if the episode never closes."""
    states = np.asarray(states, np.float64)
    close = np.sign(np.asarray(actions)[:, 6]) > 0
    steps = np.flatnonzero(close & ~np.concatenate([[False], close[:-1]]))
    if len(steps) == 0:
        return np.zeros(0)
    Rotation = require("scipy.spatial.transform", extra="sim", purpose="grasp yaws").Rotation
    r = Rotation.from_rotvec(states[steps, 3:6]).as_matrix()
    close_dir = r[:, :2, 1]  # the fingers close along the grip site's y axis (world -y at yaw 0)
    yaw = np.arctan2(close_dir[:, 1], close_dir[:, 0]) + np.pi / 2
    return (yaw + np.pi) % (2 * np.pi) - np.pi


def outside_yaw_window(ep: DemoEpisode, window: float, slack: float = np.radians(10)) -> bool:
    """Does demo episode ``ep`` grasp a box at a yaw the scripted expert of ``window``
    (:attr:`ExpertConfig.yaw_window`) would not choose? Demos recorded before the window moved
    from -pi/2 to -pi/4 turn the hand the other way (yaw - pi) on box layouts whose side sat near
    +-90 degrees; mixed with new demos, the learner sees both turns for one picture. Round objects
    (all yaws equivalent) and episodes that do not name their task are never outside."""
    x = ep.extra or {}
    if "suite" not in x or "task_id" not in x:
        return False
    try:
        spec = get_object(get_sim_task(str(x["suite"]), int(x["task_id"])).goal.object)
    except (KeyError, InputError):
        return False
    if is_round(spec):
        return False
    yaws = grasp_yaws_at_close(ep.states, ep.actions)
    rel = (yaws - window + slack) % (2 * np.pi)  # 0 at window - slack
    return bool(np.any(rel >= np.pi + 2 * slack))


def skip_outside_yaw_window(window: float | None = None) -> Callable[[DemoEpisode], bool]:
    """A ``load_demos(skip=...)`` hook leaving out box grasps outside the expert's window."""
    w = ExpertConfig().yaw_window if window is None else float(window)
    return lambda ep: outside_yaw_window(ep, w)


def grasp_rotation_targets(where: Sequence[tuple[str, int, int, int]], states: np.ndarray,
                           actions: np.ndarray, progress: Callable | None = None) -> np.ndarray:
    """``load_demos(grasp_rotation=...)`` hook: (N, 3) rotation from each frame's gripper to the
    expert's grasp orientation. ``where`` lists each episode's (suite, task_id, init_state,
    length) in frame order. NaN where unknown: the expert's rotation action is clip(gain *
    rotation) for the grasp it is aiming at, so where the recorded action disagrees a retry
    chose another grasp."""
    yaws = expert_grasp_yaws([w[:3] for w in where], progress=progress)
    per_frame = np.concatenate([np.full(w[3], yaws[w[:3]]) for w in where])
    rot = rotation_to_grasp(states, per_frame)
    expected = np.clip(ExpertConfig().rot_gain * rot, -1.0, 1.0)
    rot[np.abs(expected - np.asarray(actions)[:, 3:6]).max(axis=1) > 1e-3] = np.nan
    return rot
