"""LIBERO's episode loop, once, for every environment and policy (evaluation, collection, DAgger).

Per episode (as LIBERO's own evaluation scripts do): reset to init state ``k``, then up to
``num_wait_steps + max_steps`` steps; the first ``num_wait_steps`` send the no-op
``[0,0,0,0,0,0,-1]`` while objects settle, the rest execute the policy's (H, 7) chunks one
action at a time (``ChunkBroker``); the episode ends at the first step whose ``done`` is true
(success). A policy failure holds the robot still for that step and is counted; too many in a
row end the episode as a failure with the error recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.files import atomic_path
from signvla.policy.base import NOOP_ACTION, PolicyError, hold_action
from signvla.policy.orientation import to_upright
from signvla.policy.wrappers import ChunkBroker
from signvla.sim.base import NUM_WAIT_STEPS
from signvla.sim.tabletop import CAMERAS, SimConfig

MAX_CONSECUTIVE_POLICY_ERRORS = 20  # then the episode ends as a failure
# ... or once failures in a row have gone on this long: a server that stopped answering costs
# its client's timeout per call (30 s by default: 20 calls would be 10 minutes)
MAX_FAILING_S = 60.0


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
    # the episode ended because the policy failed MAX_CONSECUTIVE_POLICY_ERRORS times in a row
    # (a server that died or stopped answering): not a measurement of the policy
    policy_gave_out: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _write_video(path: Path, frames: list[np.ndarray], fps: int = 20) -> None:
    iio = require("imageio.v3", extra="sim", purpose="episode videos")
    require("av", extra="sim", purpose="episode videos (imageio's pyav plugin)")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), plugin="pyav", fps=fps, codec="libx264")


def run_episode(env, policy, init_state: int, instruction: str | None = None, *,
                max_steps: int, num_wait_steps: int = NUM_WAIT_STEPS, replan_steps: int | None = None,
                video_path: Path | None = None,
                on_step: Callable[[dict, np.ndarray, dict, dict], None] | None = None,
                perturb: Callable[[np.ndarray], np.ndarray] | None = None) -> EpisodeResult:
    """LIBERO's episode loop on any Environment and Policy.

    ``on_step(obs, action, next_obs, info)`` sees every policy step (demo recording).
    ``perturb(action)`` changes the action the robot executes, not the one ``on_step`` sees:
    noise injection for demos (DART), where the label stays the expert's clean action."""
    t0 = time.perf_counter()
    task = env.task
    instruction = instruction or task.instruction
    broker = ChunkBroker(policy, replan_steps)
    broker.reset()
    obs = env.reset(init_state)
    frames: list[np.ndarray] = []
    want_video = video_path is not None
    success, steps, errors, streak, last_error = False, 0, 0, 0, None
    gave_out, failing_since = False, 0.0
    gripper = float(NOOP_ACTION[6])  # the last commanded gripper: a failure holds it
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
                if streak == 1:
                    failing_since = time.perf_counter()
                last_error = str(exc)
                action = hold_action(gripper)
                if streak >= MAX_CONSECUTIVE_POLICY_ERRORS or (
                        streak > 1 and time.perf_counter() - failing_since >= MAX_FAILING_S):
                    gave_out = True
                    break
            steps += 1
        prev = obs
        executed = perturb(action) if perturb is not None and t >= num_wait_steps else action
        gripper = float(np.asarray(executed)[6])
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
                         time.perf_counter() - t0, errors, last_error if not success else None, video,
                         policy_gave_out=gave_out)


def _agent_frame(env, obs: dict) -> np.ndarray:
    """The upright agent view (for people), rendering it if the policy did not need it."""
    img = obs.get("agentview_image")
    if img is None:
        img = env.render(("agentview",))["agentview_image"]
    return to_upright(img)


def policy_cameras(meta) -> tuple[str, ...]:
    """The cameras to render for a policy: those it lists in ``metadata.extra["cameras"]``
    (the local VLA reads only the agent view: one render per step instead of two), else both."""
    want = meta.extra.get("cameras") if isinstance(meta.extra, dict) else None
    cams = tuple(c for c in (want or CAMERAS) if c in CAMERAS)
    return cams or CAMERAS


DEFAULT_IMAGE_SIZE = 128  # LIBERO's camera size, for policies that do not say theirs


def policy_image_size(meta, image_size: int | None = None) -> int:
    """``image_size`` if given, else the size the policy was trained at
    (``metadata.extra["image_size"]``: the local VLA's 64 px), else LIBERO's 128."""
    if image_size is not None:
        return int(image_size)
    want = meta.extra.get("image_size") if isinstance(meta.extra, dict) else None
    return int(want) if want else DEFAULT_IMAGE_SIZE


def sim_config_for(meta, image_size: int | None = None, render_quality: str | None = None) -> SimConfig:
    """How to build an environment for a policy: render only when it looks, only the cameras
    it reads, at the size and with the render settings it was trained at (a resized or
    differently lit picture differs from a training frame; ``metadata.extra["render_quality"]``,
    e.g. the shipped local VLA's "fast")."""
    if render_quality is None and isinstance(meta.extra, dict):
        render_quality = meta.extra.get("render_quality")
    return SimConfig(image_size=policy_image_size(meta, image_size), render=bool(meta.needs_images),
                     cameras=policy_cameras(meta), render_quality=render_quality)
