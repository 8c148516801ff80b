"""Record demonstrations into a LeRobot dataset (``signvla sim collect``): expert demos, DART
noise, and DAgger rounds with a learner driving.

Each (task, init state) runs LIBERO's loop (:func:`signvla.rollout.episode.run_episode`) with the
demonstrator (the scripted expert, or any policy); the policy steps become one LeRobot episode
whose task is the instruction. The wait steps are not recorded (LIBERO's regenerated datasets
also drop no-op steps). Episodes already in the folder are skipped, so an interrupted collection
resumes; jobs go round-robin over tasks, so a partial run covers every task.

* ``noise`` > 0 (DART, Laskey et al. 2017): Gaussian noise on the executed position actions
  while the recorded label stays the expert's clean action, so demos show how the expert
  recovers from the small drifts a learned policy makes.
* ``learner`` (DAgger, Ross et al. 2011): the learner drives the robot (the expert's own action
  runs with probability ``beta``) while the expert labels every state the learner reaches;
  failed episodes are kept, since their labels are what the learner must learn.
* Init states past the 50 stored ones are further layouts drawn from the same seed
  (:func:`signvla.sim.layout_states.layout_env`): training data only, never evaluation.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.policy.base import NOOP_ACTION, Observation, PolicyError, PolicyMetadata
from signvla.policy.lerobot import IMAGE_FEATURES, LeRobotWriter, libero_state
from signvla.policy.wrappers import ChunkBroker
from signvla.rollout.episode import run_episode
from signvla.rollout.policies import check_policy_name, make_policy
from signvla.rollout.workers import PoolSpec, run_jobs
from signvla.sim.base import NUM_WAIT_STEPS, RENDER_QUALITIES
from signvla.sim.envs import suite_tasks, task_positions
from signvla.sim.suites import SUITES, max_steps
from signvla.sim.tabletop import SimConfig, rotate_180


@dataclass(frozen=True)
class CollectConfig:
    """One demo-collection run."""

    suites: tuple[str, ...] = ("object",)  # suites to record
    out: str = "runs/demos"  # LeRobot dataset folder (created or resumed)
    episodes: int = 10  # per task: init states first .. first + episodes - 1
    first: int = 0  # first init state (evaluation uses 0..9: start at 10 to hold them out)
    tasks: tuple[int, ...] | None = None  # task ids (None: all)
    policy: str = "scripted"  # the demonstrator, which labels every recorded step
    image_size: int = 128  # recorded camera resolution (LeRobot LIBERO sets use 256)
    workers: int = 1  # parallel worker processes (with ray "local": the instance's CPUs)
    ray: str | None = None  # shard episodes over Ray: "auto", "local" or a cluster address
    keep_failures: bool = False  # also keep episodes that did not succeed (always with a learner)
    noise: float = 0.0  # DART: std of the noise on executed position actions (labels stay clean)
    learner: str | None = None  # DAgger: this policy (local:PATH) drives, the demonstrator labels
    beta: float = 0.0  # DAgger: probability that the demonstrator's own action runs at a step
    replan_steps: int | None = None  # DAgger: learner actions per chunk (None: its own advice)
    per_job: int = 2  # init states per worker job (jobs go round-robin over tasks)
    # camera render settings: "fast" or "full" (None: the simulator's default; tabletop fast,
    # real LIBERO full = LIBERO's own renderer, the pictures LIBERO-trained policies saw)
    render_quality: str | None = None

    def __post_init__(self) -> None:
        bad = [s for s in self.suites if s not in SUITES and not s.startswith("libero_")]
        if bad:
            raise InputError(f"unknown suite(s) {bad}; choose from: {', '.join(SUITES)}")
        if self.episodes < 1 or self.workers < 1 or self.per_job < 1:
            raise InputError(f"episodes, workers and per_job must be >= 1, got {self.episodes}, "
                             f"{self.workers}, {self.per_job}")
        PoolSpec(self.workers, self.ray)  # names a bad workers or ray value
        if self.first < 0:
            raise InputError(f"first init state must be >= 0, got {self.first!r}")
        if not 16 <= self.image_size <= 1024:
            raise InputError(f"image_size must be in 16..1024, got {self.image_size}")
        if self.render_quality is not None and self.render_quality not in RENDER_QUALITIES:
            raise InputError(f"unknown render quality {self.render_quality!r}; choose one of: "
                             f"{', '.join(RENDER_QUALITIES)}")
        if not 0.0 <= self.noise <= 1.0:
            raise InputError(f"noise must be in 0..1 (action units), got {self.noise!r}")
        if not 0.0 <= self.beta <= 1.0:
            raise InputError(f"beta must be in 0..1, got {self.beta!r}")
        if self.replan_steps is not None and (self.learner is None or self.replan_steps < 1):
            raise InputError(f"replan_steps ({self.replan_steps!r}) needs a learner and must be >= 1")
        if self.learner is not None and self.noise > 0:
            raise InputError("a DAgger round (learner) takes no noise")
        check_policy_name(self.policy)
        if self.learner is not None:
            check_policy_name(self.learner)

    @property
    def init_states(self) -> range:
        return range(self.first, self.first + self.episodes)


@dataclass(frozen=True)
class CollectResult:
    """What a collection run recorded; ``to_dict()`` is the ``--json`` object."""

    out: str
    recorded: int  # episodes written by this run
    failed: int  # episodes that did not succeed (kept only with keep_failures or a learner)
    skipped_existing: int  # episodes already in the folder (resumed)
    total_episodes: int  # in the folder now
    total_frames: int
    tasks: int  # distinct instructions in the folder
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def learner_name(name: str) -> str:
    """``--learner`` takes a policy name; a bare path means the local VLA checkpoint there."""
    if ":" in name:
        return name
    from signvla.policy.local_vla import resolve_checkpoint

    return f"local:{resolve_checkpoint(name)}"


def record_episode(env, policy, init_state: int, noise: float = 0.0, seed: int = 0,
                   perturb: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, Any]:
    """Run one episode and return its recorded arrays plus the outcome.

    ``noise`` > 0 injects DART noise into the executed position actions; ``perturb`` replaces
    the executed action by any other (DAgger: the learner's), the label staying the policy's."""
    if noise > 0 and perturb is not None:
        raise InputError("record_episode takes noise or perturb, not both")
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


class Watch:
    """The demonstrator, remembering the observation it was last asked about (DAgger's learner
    acts on the same observation the demonstrator labels)."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.obs: Observation | None = None
        self.instruction = ""

    @property
    def metadata(self) -> PolicyMetadata:
        return self.policy.metadata

    def reset(self) -> None:
        self.policy.reset()

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        self.obs, self.instruction = obs, instruction
        return self.policy.infer(obs, instruction)


def _job(cfg: CollectConfig, suite: str, task_id: int, ks: list[int]) -> list[dict]:
    """One worker job: several init states of one task, one environment."""
    from signvla.sim.layout_states import layout_env

    os.environ.setdefault("MUJOCO_GL", "egl")
    expert = Watch(make_policy(cfg.policy))
    student = ChunkBroker(make_policy(cfg.learner), cfg.replan_steps) if cfg.learner else None
    env = layout_env(suite, task_id, max(ks), SimConfig(image_size=cfg.image_size, render=True,
                                                          render_quality=cfg.render_quality))
    out = []
    try:
        for k in ks:
            if student is None:
                out.append(record_episode(env, expert, k, noise=cfg.noise))
                continue
            student.reset()
            rng = np.random.default_rng([int(task_id), int(k), 7919])

            def run_student(a: np.ndarray, rng: np.random.Generator = rng) -> np.ndarray:
                # the student acts every step (its chunk timing stays its own); the expert's
                # label is recorded either way; with probability beta the expert's action runs
                try:
                    mine = student.act(expert.obs, expert.instruction)
                except PolicyError:
                    mine = NOOP_ACTION  # a failing learner holds still, as in evaluation
                return a if rng.random() < cfg.beta else mine

            rec = record_episode(env, expert, k, perturb=run_student)
            rec["dagger"] = {"learner": str(cfg.learner), "beta": float(cfg.beta),
                             "replan_steps": cfg.replan_steps}
            out.append(rec)
        return out
    finally:
        env.close()
        for p in (expert.policy, student.policy if student is not None else None):
            close = getattr(p, "close", None)
            if callable(close):
                close()


def collect(cfg: CollectConfig, progress: Callable | None = None) -> CollectResult:
    """Record demos into ``cfg.out`` (resuming); ``progress(total)`` makes a bar."""
    t0 = time.perf_counter()
    writer = LeRobotWriter(cfg.out, fps=20, image_size=cfg.image_size)
    done = writer.recorded()
    ks = list(cfg.init_states)
    jobs = []
    for suite in cfg.suites:
        ids = list(cfg.tasks) if cfg.tasks is not None else list(range(len(suite_tasks(suite))))
        for i in range(0, len(ks), cfg.per_job):
            for tid in ids:
                todo = [k for k in ks[i:i + cfg.per_job] if (suite, int(tid), k) not in done]
                if todo:
                    jobs.append((suite, int(tid), todo))
    bar = progress(sum(len(j[2]) for j in jobs)) if progress and jobs else None
    keep_failures = cfg.keep_failures or cfg.learner is not None
    kept = failed = 0

    def write(rec: dict) -> None:
        nonlocal kept, failed
        if bar is not None:
            bar.update(1)
        failed += not rec["success"]
        if len(rec["actions"]) == 0 or not (rec["success"] or keep_failures):
            return
        extra = {"suite": rec["suite"], "task_id": rec["task_id"], "init_state": rec["init_state"],
                 "success": bool(rec["success"]), "synthetic": True, "noise": rec["noise"]}
        if "dagger" in rec:
            extra["dagger"] = rec["dagger"]
        writer.add_episode(rec["instruction"], rec["frames"], rec["states"], rec["actions"],
                           extra=extra, env_state=rec["env_state"])
        kept += 1

    try:
        for recs in run_jobs(_job, [(cfg, *job) for job in jobs], PoolSpec(cfg.workers, cfg.ray)):
            for rec in recs:
                write(rec)
    finally:
        if bar is not None:
            bar.close()
    return CollectResult(str(cfg.out), kept, failed, len(done), writer.num_episodes,
                         writer.total_frames, len(writer.tasks), round(time.perf_counter() - t0, 2))
