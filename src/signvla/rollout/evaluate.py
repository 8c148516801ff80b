"""The evaluation harness: LIBERO's loop (:mod:`signvla.rollout.episode`) over fixed init
states, per-task and per-suite tables (the paper's Table III layout), JSON, videos, workers.

Episodes run in worker processes (``spawn``, one environment per task per worker). With an
output folder every finished episode is appended to ``episodes.jsonl`` and ``results.json`` is
rewritten atomically, so an interrupted evaluation resumes where it stopped.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from signvla.errors import InputError, SignVLAError
from signvla.files import atomic_write_json, atomic_write_text
from signvla.rollout.episode import run_episode, sim_config_for
from signvla.rollout.policies import check_policy_name, check_policy_suite, make_policy
from signvla.rollout.workers import PoolSpec, run_jobs
from signvla.sim.base import MAX_STEPS, NUM_WAIT_STEPS, RENDER_QUALITIES
from signvla.sim.envs import make_env, suite_tasks
from signvla.sim.suites import SUITES

POOL_JOB_EPISODES = 10  # episodes per worker job at most (an episode is logged when its job ends)


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run."""

    suites: tuple[str, ...] = ("object",)  # suites to evaluate, in table order
    policy: str = "scripted"  # policy name (signvla.rollout.policies.make_policy)
    episodes: int = 20  # per task: init states 0..episodes-1
    tasks: tuple[int, ...] | None = None  # task ids (None: all tasks of each suite)
    workers: int = 1  # parallel worker processes (with ray "local": the instance's CPUs)
    ray: str | None = None  # shard episodes over Ray: "auto", "local" or a cluster address
    num_wait_steps: int = NUM_WAIT_STEPS  # no-op steps before the policy acts (LIBERO: 10)
    max_steps: int | None = None  # policy steps per episode (None: MAX_STEPS[suite])
    image_size: int | None = None  # camera size (None: the policy's own, e.g. 64 for local; else 128)
    replan_steps: int | None = None  # actions executed per chunk (None: the policy's advice)
    video_dir: str | None = None  # write one MP4 per episode here (upright agent view)
    out_dir: str | None = None  # episodes.jsonl + results.json here; resumes
    # camera render settings: "fast" or "full" (None: the simulator's default; tabletop fast,
    # real LIBERO full = LIBERO's own renderer, the pictures LIBERO-trained policies saw)
    render_quality: str | None = None
    policy_options: dict[str, Any] = field(default_factory=dict)  # make_policy(**options)

    def __post_init__(self) -> None:
        for s in self.suites:
            if s not in SUITES and not s.startswith("libero_"):
                raise InputError(f"unknown suite {s!r}; choose one of: {', '.join(SUITES)} "
                                 "(or a real LIBERO suite libero_object, ... with the libero package)")
        if self.episodes < 1:
            raise InputError(f"episodes must be >= 1, got {self.episodes!r}")
        PoolSpec(self.workers, self.ray)  # names a bad workers or ray value
        if self.num_wait_steps < 0:
            raise InputError(f"num_wait_steps must be >= 0, got {self.num_wait_steps!r}")
        if self.render_quality is not None and self.render_quality not in RENDER_QUALITIES:
            raise InputError(f"unknown render quality {self.render_quality!r}; choose one of: "
                             f"{', '.join(RENDER_QUALITIES)}")
        if self.max_steps is not None and self.max_steps < 1:
            raise InputError(f"max_steps must be >= 1, got {self.max_steps!r}")
        check_policy_name(self.policy)
        for s in self.suites:
            check_policy_suite(self.policy, s)

    @property
    def pool(self) -> PoolSpec:
        return PoolSpec(self.workers, self.ray)

    def steps_for(self, suite: str) -> int:
        if self.max_steps is not None:
            return self.max_steps
        try:
            return MAX_STEPS[suite]
        except KeyError:
            raise InputError(f"no LIBERO max_steps for suite {suite!r}; pass max_steps") from None


# -- workers --------------------------------------------------------------------------------
def _work(cfg: EvalConfig, suite: str, task_id: int, init_states: list[int]) -> list[dict]:
    """One worker job: several episodes of one task, one environment, one policy."""
    policy = make_policy(cfg.policy, **cfg.policy_options)
    meta = policy.metadata
    env = make_env(suite, task_id, sim_config_for(meta, cfg.image_size, cfg.render_quality))
    out = []
    try:
        for k in init_states:
            vid = None
            if cfg.video_dir:
                vid = Path(cfg.video_dir) / suite / f"task{task_id:02d}_ep{k:03d}.mp4"
            r = run_episode(env, policy, k, max_steps=cfg.steps_for(suite),
                            num_wait_steps=cfg.num_wait_steps, replan_steps=cfg.replan_steps,
                            video_path=vid)
            out.append(r.to_dict())
    finally:
        env.close()
        close = getattr(policy, "close", None)
        if callable(close):
            close()
    return out


def _jobs(cfg: EvalConfig, done: set[tuple[str, int, int]]) -> list[tuple[EvalConfig, str, int, list[int]]]:
    jobs = []
    for suite in cfg.suites:
        ids = cfg.tasks if cfg.tasks is not None else range(len(suite_tasks(suite)))
        for tid in ids:
            todo = [k for k in range(cfg.episodes) if (suite, int(tid), k) not in done]
            # in this process: one episode a job, so every episode is logged as it ends; in a
            # pool: jobs of at most POOL_JOB_EPISODES, at least one per worker, so workers stay
            # busy, each job amortises its environment, and a resume loses little
            if not cfg.pool.parallel:
                step = 1
            else:
                n_split = max(cfg.workers, -(-len(todo) // POOL_JOB_EPISODES))
                step = max(1, -(-len(todo) // max(1, min(len(todo), n_split))))
            for i in range(0, len(todo), step):
                jobs.append((cfg, suite, int(tid), todo[i:i + step]))
    return jobs


def _load_done(path: Path, cfg: EvalConfig) -> list[dict]:
    """The episodes a previous run finished. A last line cut off by a kill is removed from the
    file (its episode runs again, and the next row must not be glued onto it); an episode
    recorded twice (two runs on one folder) counts once."""
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.splitlines()
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                cut = text.rfind("\n", 0, len(text) - 1 if text.endswith("\n") else len(text))
                text = text[:cut + 1] if cut >= 0 else ""
                atomic_write_text(path, text)
                continue
            raise SignVLAError(f"{path} line {i + 1} is not JSON; delete it to start over") from None
    if text and not text.endswith("\n"):
        atomic_write_text(path, text + "\n")  # a complete last row without its newline
    seen, unique = set(), []
    for r in rows:
        key = (r.get("suite"), r.get("task_id"), r.get("init_state"))
        if key not in seen:
            seen.add(key)
            unique.append(r)
    keep = [r for r in unique if r.get("suite") in cfg.suites
            and r.get("init_state", 10**9) < cfg.episodes
            and (cfg.tasks is None or r.get("task_id") in cfg.tasks)]
    return keep


def _unreached(rows) -> str | None:
    """The last error when every row's policy calls all failed, else None."""
    rows = list(rows)
    if rows and all(r.get("policy_errors", 0) and r["policy_errors"] >= r.get("steps", 0)
                    and not r.get("success") for r in rows):
        return str(rows[-1].get("error") or "every policy call failed")
    return None


def evaluate(cfg: EvalConfig, progress: Callable | None = None) -> EvalResult:
    """Run the evaluation (resuming from ``cfg.out_dir``); ``progress(total)`` makes a bar."""
    t0 = time.perf_counter()
    out_dir = Path(cfg.out_dir) if cfg.out_dir else None
    log = None
    gave_out: dict | None = None
    previous: list[dict] = []
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        config_path = out_dir / "config.json"
        mine = {"policy": cfg.policy, "num_wait_steps": cfg.num_wait_steps,
                "max_steps": cfg.max_steps, "image_size": cfg.image_size,
                "replan_steps": cfg.replan_steps, "render_quality": cfg.render_quality}
        if config_path.exists():
            theirs = json.loads(config_path.read_text())
            if {k: theirs.get(k) for k in mine} != mine:
                raise InputError(f"{out_dir} holds an evaluation with different settings "
                                 f"({theirs}); use another --out or delete it")
        else:
            atomic_write_json(config_path, mine)
        log = out_dir / "episodes.jsonl"
        previous = _load_done(log, cfg)
    done = {(r["suite"], r["task_id"], r["init_state"]) for r in previous}
    jobs = _jobs(cfg, done)
    results = list(previous)
    total = sum(len(j[3]) for j in jobs)

    def record(rows: list[dict]) -> None:
        results.extend(rows)
        if log is not None:
            with open(log, "a") as f:
                for r in rows:
                    f.write(json.dumps(r) + "\n")
        if bar is not None:
            bar.update(len(rows))

    bar = progress(total) if progress and total else None
    try:
        for rows in run_jobs(_work, jobs, cfg.pool, serial=_work_cached):
            # an episode the policy gave out on (its server died or stopped answering) measured
            # nothing: it is not recorded (a resume runs it again) and the evaluation stops
            record([r for r in rows if not r.get("policy_gave_out")])
            gave_out = next((r for r in rows if r.get("policy_gave_out")), None)
            if gave_out is not None:
                break
            fresh = results[len(previous):]
            if not cfg.pool.parallel and len(fresh) == 1 and _unreached(fresh):
                break  # the first episode never reached the policy: nor would the rest
    finally:
        if bar is not None:
            bar.close()
        _close_cached()
    summary = replace(summarize(results, cfg, wall_s=round(time.perf_counter() - t0, 2)),
                      gave_out=gave_out)
    if out_dir is not None:
        atomic_write_json(out_dir / "results.json", summary.to_dict())
    return summary


_CACHE: dict[str, Any] = {}


def _work_one(cfg: EvalConfig, suite: str, task_id: int, k: int) -> list[dict]:
    """In-process episodes, keeping one environment alive per task (cheap resets)."""
    if "policy" not in _CACHE:
        _CACHE["policy"] = make_policy(cfg.policy, **cfg.policy_options)
    policy = _CACHE["policy"]
    key = (suite, task_id)
    if _CACHE.get("env_key") != key:
        if "env" in _CACHE:
            _CACHE.pop("env").close()
        _CACHE["env"] = make_env(suite, task_id, sim_config_for(policy.metadata, cfg.image_size, cfg.render_quality))
        _CACHE["env_key"] = key
    vid = Path(cfg.video_dir) / suite / f"task{task_id:02d}_ep{k:03d}.mp4" if cfg.video_dir else None
    r = run_episode(_CACHE["env"], policy, k, max_steps=cfg.steps_for(suite),
                    num_wait_steps=cfg.num_wait_steps, replan_steps=cfg.replan_steps, video_path=vid)
    return [r.to_dict()]


def _work_cached(cfg: EvalConfig, suite: str, task_id: int, ks: list[int]) -> list[dict]:
    return [row for k in ks for row in _work_one(cfg, suite, task_id, k)]


def _close_cached() -> None:
    env = _CACHE.pop("env", None)
    _CACHE.pop("env_key", None)
    if env is not None:
        env.close()
    policy = _CACHE.pop("policy", None)
    close = getattr(policy, "close", None)
    if callable(close):
        close()


@dataclass(frozen=True)
class TaskResult:
    """One task's row of the per-task table."""

    task_id: int
    name: str
    instruction: str
    successes: int
    episodes: int
    success_rate: float
    mean_steps_success: float | None  # policy steps of the successful episodes, on average
    policy_errors: int  # failed policy calls over the task's episodes (each held the robot)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SuiteResult:
    """One suite's row of Table III, with its tasks."""

    suite: str
    successes: int
    episodes: int
    success_rate: float
    max_steps: int
    tasks: tuple[TaskResult, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"suite": self.suite, "successes": self.successes, "episodes": self.episodes,
                "success_rate": self.success_rate, "max_steps": self.max_steps,
                "tasks": [t.to_dict() for t in self.tasks]}


@dataclass(frozen=True)
class EvalResult:
    """What ``evaluate`` measured; ``to_dict()`` is the ``--json`` object and results.json."""

    policy: str
    episodes_per_task: int
    num_wait_steps: int
    suites: tuple[SuiteResult, ...]
    episodes: tuple[dict[str, Any], ...]  # EpisodeResult.to_dict() rows, sorted
    wall_s: float | None = None  # None for a summary of rows run elsewhere
    # the episode that stopped the run because the policy gave out on it (not in ``episodes``)
    gave_out: dict[str, Any] | None = None

    @property
    def successes(self) -> int:
        return sum(s.successes for s in self.suites)

    @property
    def total_episodes(self) -> int:
        return sum(s.episodes for s in self.suites)

    def unreached_policy(self) -> str | None:
        """The error, when not one episode got a single action from the policy (a server that
        refuses connections, times out, or is not there): such a run measured nothing."""
        return _unreached(self.episodes)

    def to_dict(self) -> dict[str, Any]:
        out = {"policy": self.policy, "episodes_per_task": self.episodes_per_task,
               "num_wait_steps": self.num_wait_steps, "suites": [s.to_dict() for s in self.suites],
               "episodes": list(self.episodes)}
        if self.wall_s is not None:
            out["wall_s"] = self.wall_s
        return out


def summarize(results: list[dict], cfg: EvalConfig, wall_s: float | None = None) -> EvalResult:
    """Per-task and per-suite success counts (the paper's Table III layout)."""
    suites = []
    for suite in cfg.suites:
        specs = suite_tasks(suite)
        rows = [r for r in results if r["suite"] == suite]
        tasks = []
        for tid in sorted({r["task_id"] for r in rows}):
            rs = [r for r in rows if r["task_id"] == tid]
            ok = sum(bool(r["success"]) for r in rs)
            steps = [r["steps"] for r in rs if r["success"]]
            tasks.append(TaskResult(tid, specs[tid].name, specs[tid].instruction, ok, len(rs),
                                    ok / len(rs), float(np.mean(steps)) if steps else None,
                                    sum(r.get("policy_errors", 0) for r in rs)))
        ok = sum(t.successes for t in tasks)
        n = sum(t.episodes for t in tasks)
        suites.append(SuiteResult(suite, ok, n, ok / n if n else 0.0, cfg.steps_for(suite), tuple(tasks)))
    episodes = sorted(results, key=lambda r: (r["suite"], r["task_id"], r["init_state"]))
    return EvalResult(cfg.policy, cfg.episodes, cfg.num_wait_steps, tuple(suites), tuple(episodes),
                      wall_s)


def format_tables(result: EvalResult) -> str:
    """Markdown: a per-task table per suite, then the suite table in Table III's layout."""
    lines = []
    for s in result.suites:
        lines.append(f"### {s.suite} (policy {result.policy}, max_steps {s.max_steps}, "
                     f"{result.num_wait_steps} wait steps)")
        lines.append("| id | task | successes | rate |")
        lines.append("|---:|---|---:|---:|")
        for t in s.tasks:
            lines.append(f"| {t.task_id} | {t.instruction} | {t.successes}/{t.episodes} "
                         f"| {100 * t.success_rate:.1f}% |")
        lines.append("")
    lines.append(f"### Success by suite (Table III layout), policy {result.policy}")
    lines.append("| suite | successes / episodes | success rate |")
    lines.append("|---|---:|---:|")
    for s in result.suites:
        lines.append(f"| {s.suite} | {s.successes}/{s.episodes} | {100 * s.success_rate:.1f}% |")
    return "\n".join(lines)
