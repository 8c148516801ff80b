"""Suite name -> environment: the one place that knows which simulator serves which suite."""

from __future__ import annotations

from typing import Any

from signvla.errors import InputError
from signvla.sim.base import TaskSpec
from signvla.sim.suites import get_suite
from signvla.sim.tabletop import SimConfig, TabletopEnv


def make_env(suite: str, task_id: int, config: SimConfig = SimConfig(), **kw: Any):
    """An environment for ``suite``/``task_id``: the project's tabletop suites, or the real
    LIBERO suites (``libero_object``, ...) through :mod:`signvla.sim.libero`."""
    if suite.startswith("libero_"):
        from signvla.sim.libero import LiberoEnv

        return LiberoEnv(suite, task_id, config, **kw)
    return TabletopEnv(suite, task_id, config, **kw)


def suite_tasks(suite: str) -> list[TaskSpec]:
    """The task specs of ``suite``, in task-id order, from whichever simulator serves it."""
    if suite.startswith("libero_"):
        from signvla.sim.libero import libero_task_specs

        return libero_task_specs(suite)
    return get_suite(suite)


def task_positions(env: Any, obs: dict) -> Any:
    """The task's object and goal positions, (6,) float32, for either simulator (auxiliary
    targets recorded with demos), or None where the environment cannot tell."""
    task = getattr(env, "task", None)
    suite = getattr(task, "suite", "")
    if isinstance(suite, str) and suite.startswith("libero_"):
        from signvla.sim.libero.expert import task_positions as libero_positions

        return libero_positions(suite, int(task.task_id), obs)
    from signvla.sim.tabletop import task_positions as tabletop_positions

    return tabletop_positions(env, obs)


def suite_names() -> tuple[str, ...]:
    """Every suite name a command takes: the project's tabletop suites, then real LIBERO's
    (listed whether or not LIBERO is installed: building one says how to install it)."""
    from signvla.sim.libero.adapter import LIBERO_SUITES
    from signvla.sim.suites import SUITES

    return (*SUITES, *LIBERO_SUITES)


def check_suite(name: str) -> str:
    """``name`` if it is a suite, else an ``InputError`` naming it and the choices (before any
    work starts)."""
    if name not in suite_names():
        raise InputError(f"unknown suite {name!r}; choose one of: {', '.join(suite_names())}")
    return name


def check_init_state(suite: str, task_id: int, init_state: int | None) -> None:
    """An init state the task has (LIBERO's are fixed files: 50 per task), before an
    environment is built; ``None`` (the default one) passes."""
    if init_state is None:
        return
    n = suite_tasks(suite)[int(task_id)].num_init_states
    if not 0 <= int(init_state) < n:
        raise InputError(f"--init-state {init_state}: task {task_id} of {suite!r} has {n} init "
                         f"states (0..{n - 1})")


def check_tasks(suite: str, task_ids) -> tuple[int, ...]:
    """``task_ids`` if every one is a task of ``suite``, else an ``InputError`` naming the bad id
    and the valid range (before an environment is built: a wrong id used to end in a KeyError
    from deep inside the simulator)."""
    check_suite(suite)
    n = len(suite_tasks(suite))
    ids = tuple(int(t) for t in task_ids)
    for t in ids:
        if not 0 <= t < n:
            raise InputError(f"suite {suite!r} has no task {t}; choose one of: 0..{n - 1} "
                             f"('signvla sim list --suite {suite}' lists them)")
    return ids
