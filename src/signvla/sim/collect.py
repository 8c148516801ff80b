"""Record expert demonstrations into a LeRobot dataset (``signvla sim collect``).

Each (task, init state) runs LIBERO's loop with the scripted expert (or any policy); the policy
steps of successful episodes become one LeRobot episode whose task is the instruction. The wait
steps are not recorded (LIBERO's regenerated datasets also drop no-op steps). Episodes already
in the folder are skipped, so an interrupted collection resumes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.sim.base import NUM_WAIT_STEPS
from signvla.sim.lerobot import IMAGE_FEATURES, LeRobotWriter, libero_state
from signvla.sim.suites import SUITES, get_suite, max_steps


@dataclass(frozen=True)
class CollectConfig:
    """One demo-collection run."""

    suites: tuple[str, ...] = ("object",)  # suites to record
    out: str = "runs/demos"  # LeRobot dataset folder (created or resumed)
    episodes: int = 10  # per task: init states 0..episodes-1
    tasks: tuple[int, ...] | None = None  # task ids (None: all)
    policy: str = "scripted"  # the demonstrator (registry name)
    image_size: int = 128  # recorded camera resolution (LeRobot LIBERO sets use 256)
    workers: int = 1  # parallel worker processes
    keep_failures: bool = False  # also keep episodes that did not succeed

    def __post_init__(self) -> None:
        bad = [s for s in self.suites if s not in SUITES]
        if bad:
            raise InputError(f"unknown suite(s) {bad}; choose from: {', '.join(SUITES)}")
        if self.episodes < 1 or self.workers < 1:
            raise InputError(f"episodes and workers must be >= 1, got {self.episodes}, {self.workers}")
        if not 16 <= self.image_size <= 1024:
            raise InputError(f"image_size must be in 16..1024, got {self.image_size}")
        from signvla.sim.evaluate import check_policy_name

        check_policy_name(self.policy)


def task_positions(env, obs: dict) -> np.ndarray | None:
    """World positions of the task's object and of where it must go, (6,): LeRobot's
    ``observation.environment_state`` of our demos (auxiliary targets for learned policies; a
    policy never gets them at run time). None where the environment cannot tell (real LIBERO,
    or an observation without privileged keys)."""
    from signvla.sim.objects import object_key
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


def record_episode(env, policy, init_state: int, noise: float = 0.0, seed: int = 0,
                   perturb: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, Any]:
    """Run one episode and return its recorded arrays plus the outcome.

    ``noise`` > 0 injects Gaussian noise of that standard deviation into the executed
    position actions (DART, Laskey et al. 2017) while the recorded action stays the expert's
    clean one: the demos then show how the expert recovers from the small drifts a learned
    policy makes, the compounding error that plain behaviour cloning never sees. ``perturb``
    replaces the executed action by any other (DAgger: the learner's), the label staying the
    policy's."""
    if noise > 0 and perturb is not None:
        raise InputError("record_episode takes noise or perturb, not both")
    from signvla.sim.evaluate import run_episode
    from signvla.sim.tabletop import rotate_180

    states, actions, envs, frames = [], [], [], {k: [] for k in IMAGE_FEATURES}

    def on_step(obs: dict, action: np.ndarray, _next: dict, _info: dict) -> None:
        states.append(libero_state(obs))
        actions.append(np.asarray(action, dtype=np.float32))
        envs.append(task_positions(env, obs))
        for feat, key in IMAGE_FEATURES.items():
            frames[feat].append(rotate_180(obs[key]))

    if noise > 0:
        rng = np.random.default_rng([int(seed), int(env.task.task_id), int(init_state)])

        def perturb(a: np.ndarray) -> np.ndarray:
            a = np.array(a, dtype=np.float64)
            a[:3] = np.clip(a[:3] + rng.normal(0.0, noise, 3), -1.0, 1.0)
            return a

    r = run_episode(env, policy, init_state, max_steps=max_steps(env.task.suite),
                    num_wait_steps=NUM_WAIT_STEPS, on_step=on_step, perturb=perturb)
    env_state = np.stack(envs) if envs and all(e is not None for e in envs) else None
    return {"suite": env.task.suite, "task_id": env.task.task_id, "init_state": init_state,
            "instruction": env.task.instruction, "success": r.success, "steps": r.steps,
            "states": np.stack(states) if states else np.zeros((0, 8), np.float32),
            "actions": np.stack(actions) if actions else np.zeros((0, 7), np.float32),
            "env_state": env_state, "noise": float(noise),
            "frames": {k: np.stack(v) if v else None for k, v in frames.items()}}


def _work(cfg: CollectConfig, suite: str, task_id: int, ks: list[int]) -> list[dict]:
    from signvla.policy.registry import make_policy
    from signvla.sim.tabletop import SimConfig, make_env

    policy = make_policy(cfg.policy)
    env = make_env(suite, task_id, SimConfig(image_size=cfg.image_size, render=True))
    try:
        return [record_episode(env, policy, k) for k in ks]
    finally:
        env.close()


def collect(cfg: CollectConfig, progress: Callable | None = None) -> dict[str, Any]:
    """Record demos into ``cfg.out``; returns counts."""
    t0 = time.perf_counter()
    writer = LeRobotWriter(cfg.out, fps=20, image_size=cfg.image_size)
    done = writer.recorded()
    jobs = []
    for suite in cfg.suites:
        ids = cfg.tasks if cfg.tasks is not None else range(len(get_suite(suite)))
        for tid in ids:
            ks = [k for k in range(cfg.episodes) if (suite, int(tid), k) not in done]
            if ks:
                jobs.append((suite, int(tid), ks))
    total = sum(len(j[2]) for j in jobs)
    bar = progress(total) if progress and total else None
    kept = failed = 0

    def write(rec: dict) -> None:
        nonlocal kept, failed
        if bar is not None:
            bar.update(1)
        if not rec["success"]:
            failed += 1
            if not cfg.keep_failures:
                return
        if len(rec["actions"]) == 0:
            return
        writer.add_episode(rec["instruction"], rec["frames"], rec["states"], rec["actions"],
                           extra={"suite": rec["suite"], "task_id": rec["task_id"],
                                  "init_state": rec["init_state"], "success": rec["success"],
                                  "synthetic": True}, env_state=rec["env_state"])
        kept += 1

    try:
        if cfg.workers == 1:
            for suite, tid, ks in jobs:
                for rec in _work(cfg, suite, tid, ks):
                    write(rec)
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_work, cfg, s, t, ks[i:i + 5]) for s, t, ks in jobs
                        for i in range(0, len(ks), 5)]
                for f in as_completed(futs):
                    for rec in f.result():
                        write(rec)
    finally:
        if bar is not None:
            bar.close()
    return {"out": cfg.out, "recorded": kept, "failed": failed, "skipped_existing": len(done),
            "total_episodes": writer.num_episodes, "total_frames": writer.total_frames,
            "tasks": len(writer.tasks), "wall_s": round(time.perf_counter() - t0, 2)}
