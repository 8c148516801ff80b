"""The real runtime behind the web app: sign side, robot side, and the threads that join them.

:func:`build_robot_side` (``make_policy`` / ``make_env``) and :func:`task_spec` (the scene's
description) are the only places the web app reaches the policy and simulation stages;
everything else it needs from them comes through the :class:`signvla.app.runtime.LiveRuntime`
this module builds.
"""

from __future__ import annotations

from signvla.app.web.config import ServeConfig
from signvla.errors import InputError


def build_robot_side(config: ServeConfig):
    """(policy, environment) for the configured policy name and suite task; the environment
    renders camera images only when the policy looks at them."""
    from signvla.rollout.episode import sim_config_for
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env

    try:
        policy = make_policy(config.policy)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    env = make_env(config.suite, config.task, sim_config_for(policy.metadata))
    return policy, env


def task_spec(config: ServeConfig):
    """The configured suite task's spec (instruction, objects, name) for the page."""
    from signvla.sim.suites import get_sim_task

    return get_sim_task(config.suite, config.task).spec


def build_runtime(config: ServeConfig):
    """The real thing: MediaPipe + recognizer + buffer + session, the environment and the
    policy, wired by :class:`signvla.app.runtime.LiveRuntime`, control thread started."""
    from signvla.app.pipeline import build_pipeline
    from signvla.app.runtime import InstructionSlot, LiveRuntime, RobotController, RuntimeConfig

    try:  # the page's frames come at whatever rate the browser manages: on the grid
        adapter = build_pipeline(config.checkpoint, config.suite, config.preset, config.confirm,
                                 aspect=640 / 480, left_handed=config.left_handed,
                                 grid_fps=config.grid_fps, max_gap_s=config.max_gap_s)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    policy, env = build_robot_side(config)
    rcfg = RuntimeConfig(view_size=config.view_size)
    controller = RobotController(env, policy, InstructionSlot(), rcfg)
    render_every = max(1, int(round(rcfg.control_hz / config.view_fps)))
    rt = LiveRuntime(adapter, controller, render_every=render_every)
    rt.start_control(config.init_state)
    return rt


__all__ = ["build_robot_side", "build_runtime", "task_spec"]
