"""The evaluation harness: LIBERO's loop over fixed init states, tables, JSON, videos, workers.

Per episode (as LIBERO's own evaluation scripts do): reset to init state ``k``, then up to
``num_wait_steps + max_steps`` steps; the first ``num_wait_steps`` send the no-op
``[0,0,0,0,0,0,-1]`` while objects settle, the rest execute the policy's (H, 7) chunks one
action at a time (``ChunkBroker``); the episode ends at the first step whose ``done`` is true
(success). A policy failure holds the robot still for that step and is counted; too many in a
row end the episode as a failure with the error recorded.

Episodes run in worker processes (``spawn``, one environment per task per worker). With an
output folder every finished episode is appended to ``episodes.jsonl`` and ``results.json`` is
rewritten atomically, so an interrupted evaluation resumes where it stopped.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from signvla.errors import InputError, SignVLAError
from signvla.policy.base import NOOP_ACTION, PolicyError
from signvla.sim.base import MAX_STEPS, NUM_WAIT_STEPS
from signvla.sim.suites import SUITES, get_suite

MAX_CONSECUTIVE_POLICY_ERRORS = 20  # then the episode ends as a failure


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run."""

    suites: tuple[str, ...] = ("object",)  # suites to evaluate, in table order
    policy: str = "scripted"  # registry name (signvla.policy.registry.make_policy)
    episodes: int = 20  # per task: init states 0..episodes-1
    tasks: tuple[int, ...] | None = None  # task ids (None: all tasks of each suite)
    workers: int = 1  # parallel worker processes
    num_wait_steps: int = NUM_WAIT_STEPS  # no-op steps before the policy acts (LIBERO: 10)
    max_steps: int | None = None  # policy steps per episode (None: MAX_STEPS[suite])
    image_size: int = 128  # camera resolution when the policy needs images
    replan_steps: int | None = None  # actions executed per chunk (None: the policy's advice)
    video_dir: str | None = None  # write one MP4 per episode here (upright agent view)
    out_dir: str | None = None  # episodes.jsonl + results.json here; resumes
    policy_options: dict[str, Any] = field(default_factory=dict)  # make_policy(**options)

    def __post_init__(self) -> None:
        for s in self.suites:
            if s not in SUITES and not s.startswith("libero_"):
                raise InputError(f"unknown suite {s!r}; choose one of: {', '.join(SUITES)} "
                                 "(or a real LIBERO suite libero_object, ... with the libero package)")
        if self.episodes < 1:
            raise InputError(f"episodes must be >= 1, got {self.episodes!r}")
        if self.workers < 1:
            raise InputError(f"workers must be >= 1, got {self.workers!r}")
        if self.num_wait_steps < 0:
            raise InputError(f"num_wait_steps must be >= 0, got {self.num_wait_steps!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise InputError(f"max_steps must be >= 1, got {self.max_steps!r}")
        check_policy_name(self.policy)

    def steps_for(self, suite: str) -> int:
        if self.max_steps is not None:
            return self.max_steps
        key = suite
        if suite.startswith("libero_") and suite not in MAX_STEPS:
            key = suite.removeprefix("libero_")  # libero_object -> object, ...
        try:
            return MAX_STEPS[key]
        except KeyError:
            raise InputError(f"no LIBERO max_steps for suite {suite!r}; pass max_steps") from None


def check_policy_name(name: str) -> None:
    """Fail before any episode runs when the registry does not know ``name``."""
    from signvla.policy import registry

    scheme = name.split(":", 1)[0].lower() if ":" in name else None
    if name not in registry.POLICIES and scheme not in registry.SCHEMES:
        raise InputError(f"unknown policy {name!r}; choose one of: {', '.join(registry.policy_names())}")


@dataclass
class EpisodeResult:
    """What one episode did."""

    suite: str
    task_id: int
    init_state: int
    success: bool
    steps: int  # policy steps taken (after the wait steps)
    wall_s: float
    policy_errors: int = 0
    error: str | None = None
    video: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _write_video(path: Path, frames: list[np.ndarray], fps: int = 20) -> None:
    from signvla._optional import require

    iio = require("imageio.v3", extra="sim", purpose="episode videos")
    require("av", extra="sim", purpose="episode videos (imageio's pyav plugin)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.mp4")
    iio.imwrite(tmp, np.stack(frames), plugin="pyav", fps=fps, codec="libx264")
    os.replace(tmp, path)


def run_episode(env, policy, init_state: int, instruction: str | None = None, *,
                max_steps: int, num_wait_steps: int = NUM_WAIT_STEPS, replan_steps: int | None = None,
                video_path: Path | None = None,
                on_step: Callable[[dict, np.ndarray, dict, dict], None] | None = None,
                perturb: Callable[[np.ndarray], np.ndarray] | None = None) -> EpisodeResult:
    """LIBERO's episode loop on any Environment and Policy.

    ``on_step(obs, action, next_obs, info)`` sees every policy step (demo recording).
    ``perturb(action)`` changes the action the robot executes, not the one ``on_step`` sees:
    noise injection for demos (DART), where the label stays the expert's clean action."""
    from signvla.policy.wrappers import ChunkBroker

    t0 = time.perf_counter()
    task = env.task
    instruction = instruction or task.instruction
    broker = ChunkBroker(policy, replan_steps)
    broker.reset()
    obs = env.reset(init_state)
    frames: list[np.ndarray] = []
    want_video = video_path is not None
    success, steps, errors, streak, last_error = False, 0, 0, 0, None
    for t in range(num_wait_steps + max_steps):
        if t < num_wait_steps:
            action = NOOP_ACTION
        else:
            try:
                action = broker.act(obs, instruction)
                streak = 0
            except PolicyError as exc:
                errors += 1
                streak += 1
                last_error = str(exc)
                action = NOOP_ACTION
                if streak >= MAX_CONSECUTIVE_POLICY_ERRORS:
                    break
            steps += 1
        prev = obs
        executed = perturb(action) if perturb is not None and t >= num_wait_steps else action
        obs, _reward, done, info = env.step(executed)
        if want_video:
            frames.append(_agent_frame(env, obs))
        if on_step is not None and t >= num_wait_steps:
            on_step(prev, np.asarray(action, dtype=np.float32), obs, info)
        if done:
            success = bool(info.get("success", True))
            break
    video = None
    if want_video and frames:
        _write_video(video_path, frames)
        video = str(video_path)
    return EpisodeResult(task.suite, task.task_id, int(init_state), success, steps,
                         time.perf_counter() - t0, errors, last_error if not success else None, video)


def _agent_frame(env, obs: dict) -> np.ndarray:
    """The upright agent view (for people), rendering it if the policy did not need it."""
    img = obs.get("agentview_image")
    if img is None:
        img = env.render(("agentview",))["agentview_image"]
    return np.ascontiguousarray(img[::-1])


def policy_cameras(meta) -> tuple[str, ...]:
    """The cameras to render for a policy: those it lists in ``metadata.extra["cameras"]``
    (the local VLA reads only the agent view: one render per step instead of two), else both."""
    from signvla.sim.tabletop import CAMERAS

    want = meta.extra.get("cameras") if isinstance(meta.extra, dict) else None
    cams = tuple(c for c in (want or CAMERAS) if c in CAMERAS)
    return cams or CAMERAS


# -- workers --------------------------------------------------------------------------------
def _work(cfg: EvalConfig, suite: str, task_id: int, init_states: list[int]) -> list[dict]:
    """One worker job: several episodes of one task, one environment, one policy."""
    from signvla.policy.registry import make_policy
    from signvla.sim.tabletop import SimConfig, make_env

    policy = make_policy(cfg.policy, **cfg.policy_options)
    meta = policy.metadata
    want_images = bool(meta.needs_images)
    env = make_env(suite, task_id, SimConfig(image_size=cfg.image_size, render=want_images,
                                              cameras=policy_cameras(meta)))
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


def _jobs(cfg: EvalConfig, done: set[tuple[str, int, int]]) -> list[tuple[str, int, list[int]]]:
    jobs = []
    for suite in cfg.suites:
        ids = cfg.tasks if cfg.tasks is not None else range(len(_suite_tasks(suite)))
        for tid in ids:
            todo = [k for k in range(cfg.episodes) if (suite, int(tid), k) not in done]
            # split a task into a few jobs so workers stay busy, each job amortises its env
            n_split = max(1, min(len(todo), cfg.workers if cfg.workers > 1 else 1))
            step = max(1, -(-len(todo) // n_split))
            for i in range(0, len(todo), step):
                jobs.append((suite, int(tid), todo[i:i + step]))
    return jobs


def _suite_tasks(suite: str) -> list:
    if suite.startswith("libero_"):
        from signvla.sim.libero_adapter import libero_task_specs

        return libero_task_specs(suite)
    return get_suite(suite)


def _load_done(path: Path, cfg: EvalConfig) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for i, line in enumerate(path.read_text().splitlines()):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(path.read_text().splitlines()) - 1:
                continue  # a line cut off by an interruption: that episode runs again
            raise SignVLAError(f"{path} line {i + 1} is not JSON; delete it to start over") from None
    keep = [r for r in rows if r.get("suite") in cfg.suites and r.get("init_state", 10**9) < cfg.episodes
            and (cfg.tasks is None or r.get("task_id") in cfg.tasks)]
    return keep


def _atomic_json(path: Path, obj: Any) -> None:
    from signvla.console import to_json

    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(to_json(obj, indent=2) + "\n")
    os.replace(tmp, path)


def evaluate(cfg: EvalConfig, progress: Callable | None = None) -> dict[str, Any]:
    """Run the evaluation; returns the results dict (tables included)."""
    t0 = time.perf_counter()
    out_dir = Path(cfg.out_dir) if cfg.out_dir else None
    log = None
    previous: list[dict] = []
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        config_path = out_dir / "config.json"
        mine = {"policy": cfg.policy, "num_wait_steps": cfg.num_wait_steps,
                "max_steps": cfg.max_steps, "image_size": cfg.image_size,
                "replan_steps": cfg.replan_steps}
        if config_path.exists():
            theirs = json.loads(config_path.read_text())
            if {k: theirs.get(k) for k in mine} != mine:
                raise InputError(f"{out_dir} holds an evaluation with different settings "
                                 f"({theirs}); use another --out or delete it")
        else:
            _atomic_json(config_path, mine)
        log = out_dir / "episodes.jsonl"
        previous = _load_done(log, cfg)
    done = {(r["suite"], r["task_id"], r["init_state"]) for r in previous}
    jobs = _jobs(cfg, done)
    results = list(previous)
    total = sum(len(j[2]) for j in jobs)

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
        if cfg.workers == 1:
            for suite, tid, ks in jobs:
                for k in ks:
                    record(_work_one(cfg, suite, tid, k))
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_work, cfg, s, t, ks) for s, t, ks in jobs]
                for f in as_completed(futs):
                    record(f.result())
    finally:
        if bar is not None:
            bar.close()
        _close_cached()
    summary = summarize(results, cfg)
    summary["wall_s"] = round(time.perf_counter() - t0, 2)
    if out_dir is not None:
        _atomic_json(out_dir / "results.json", summary)
    return summary


_CACHE: dict[str, Any] = {}


def _work_one(cfg: EvalConfig, suite: str, task_id: int, k: int) -> list[dict]:
    """In-process episodes, keeping one environment alive per task (cheap resets)."""
    from signvla.policy.registry import make_policy
    from signvla.sim.tabletop import SimConfig, make_env

    if "policy" not in _CACHE:
        _CACHE["policy"] = make_policy(cfg.policy, **cfg.policy_options)
    policy = _CACHE["policy"]
    key = (suite, task_id)
    if _CACHE.get("env_key") != key:
        if "env" in _CACHE:
            _CACHE.pop("env").close()
        _CACHE["env"] = make_env(suite, task_id, SimConfig(image_size=cfg.image_size,
                                                            render=bool(policy.metadata.needs_images),
                                                            cameras=policy_cameras(policy.metadata)))
        _CACHE["env_key"] = key
    vid = Path(cfg.video_dir) / suite / f"task{task_id:02d}_ep{k:03d}.mp4" if cfg.video_dir else None
    r = run_episode(_CACHE["env"], policy, k, max_steps=cfg.steps_for(suite),
                    num_wait_steps=cfg.num_wait_steps, replan_steps=cfg.replan_steps, video_path=vid)
    return [r.to_dict()]


def _close_cached() -> None:
    env = _CACHE.pop("env", None)
    _CACHE.pop("env_key", None)
    if env is not None:
        env.close()
    policy = _CACHE.pop("policy", None)
    close = getattr(policy, "close", None)
    if callable(close):
        close()


def summarize(results: list[dict], cfg: EvalConfig) -> dict[str, Any]:
    """Per-task and per-suite success counts (the paper's Table III layout)."""
    suites = []
    for suite in cfg.suites:
        specs = _suite_tasks(suite)
        rows = [r for r in results if r["suite"] == suite]
        ids = sorted({r["task_id"] for r in rows})
        tasks = []
        for tid in ids:
            rs = [r for r in rows if r["task_id"] == tid]
            ok = sum(bool(r["success"]) for r in rs)
            steps = [r["steps"] for r in rs if r["success"]]
            tasks.append({"task_id": tid, "name": specs[tid].name, "instruction": specs[tid].instruction,
                          "successes": ok, "episodes": len(rs), "success_rate": ok / len(rs),
                          "mean_steps_success": float(np.mean(steps)) if steps else None,
                          "policy_errors": sum(r.get("policy_errors", 0) for r in rs)})
        ok = sum(t["successes"] for t in tasks)
        n = sum(t["episodes"] for t in tasks)
        suites.append({"suite": suite, "successes": ok, "episodes": n,
                       "success_rate": ok / n if n else 0.0, "max_steps": cfg.steps_for(suite),
                       "tasks": tasks})
    return {"policy": cfg.policy, "episodes_per_task": cfg.episodes,
            "num_wait_steps": cfg.num_wait_steps, "suites": suites,
            "episodes": sorted(results, key=lambda r: (r["suite"], r["task_id"], r["init_state"]))}


def format_tables(summary: dict[str, Any]) -> str:
    """Markdown: a per-task table per suite, then the suite table in Table III's layout."""
    lines = []
    for s in summary["suites"]:
        lines.append(f"### {s['suite']} (policy {summary['policy']}, max_steps {s['max_steps']}, "
                     f"{summary['num_wait_steps']} wait steps)")
        lines.append("| id | task | successes | rate |")
        lines.append("|---:|---|---:|---:|")
        for t in s["tasks"]:
            lines.append(f"| {t['task_id']} | {t['instruction']} | {t['successes']}/{t['episodes']} "
                         f"| {100 * t['success_rate']:.1f}% |")
        lines.append("")
    lines.append(f"### Success by suite (Table III layout), policy {summary['policy']}")
    lines.append("| suite | successes / episodes | success rate |")
    lines.append("|---|---:|---:|")
    for s in summary["suites"]:
        lines.append(f"| {s['suite']} | {s['successes']}/{s['episodes']} | {100 * s['success_rate']:.1f}% |")
    return "\n".join(lines)
