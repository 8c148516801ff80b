"""Demo data for the local VLA: LeRobot folders -> flat frame arrays and chunk targets."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from signvla.errors import InputError
from signvla.policy.lerobot import DemoEpisode, LeRobotReader
from signvla.policy.local_vla.configuration import AUX_SCALE, DEMO_AGENT, DEMO_WRIST
from signvla.policy.local_vla.processor import resize_frames


class GraspRotation(Protocol):
    """Per-frame grasp-rotation targets for :func:`load_demos` (computed by a higher stage)."""

    def __call__(self, where: Sequence[tuple[str, int, int, int]], states: np.ndarray,
                 actions: np.ndarray, progress: Callable | None = None) -> np.ndarray: ...


@dataclass
class DemoSet:
    """Demo frames flattened for training; chunk targets are gathered per frame index."""

    agent: np.ndarray  # (N, S, S, 3) uint8
    wrist: np.ndarray | None  # (N, S, S, 3) uint8 or None
    states: np.ndarray  # (N, 8) float32
    actions: np.ndarray  # (N, 7) float32
    episode_end: np.ndarray  # (N,) int64: index one past the last frame of the frame's episode
    text_ids: np.ndarray  # (N,) int64: index into instructions
    instructions: list[str] = field(default_factory=list)
    episodes: int = 0
    env_state: np.ndarray | None = None  # (N, 6) object and goal world positions, if recorded
    grasp_rotation: np.ndarray | None = None  # (N, 3) gripper -> expert's grasp orientation
    #   (axis-angle, rad), if load_demos was given a grasp_rotation hook; NaN where unknown
    dropped: int = 0  # episodes load_demos left out (its ``skip`` hook)

    def aux_targets(self, idx: np.ndarray, rotation: bool = False) -> np.ndarray:
        """(B, 6): object and goal positions relative to the gripper, in decimetres; with
        ``rotation``, (B, 9): then the rotation to the grasp orientation, in radians (NaN
        where unknown: leave those out of the loss)."""
        if rotation and self.grasp_rotation is None:
            raise InputError("these demos were loaded without the grasp rotation targets "
                             "(load_demos(..., grasp_rotation=HOOK))")
        if self.env_state is None:
            raise InputError("these demos have no observation.environment_state (object and goal "
                             "positions) for the auxiliary loss; collect them with "
                             "'signvla sim collect', or train with aux_weight 0")
        eef = self.states[idx, :3]
        rel = self.env_state[idx] - np.concatenate([eef, eef], axis=1)
        out = (rel * AUX_SCALE).astype(np.float32)
        if rotation:
            out = np.concatenate([out, self.grasp_rotation[idx].astype(np.float32)], axis=1)
        return out

    def __len__(self) -> int:
        return len(self.actions)

    def chunks(self, idx: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, H, 7) targets and (B, H) validity: past an episode's end the last action is
        repeated (so the robot holds) and masked out of the loss."""
        steps = idx[:, None] + np.arange(horizon)[None]
        end = self.episode_end[idx][:, None]
        valid = steps < end
        steps = np.minimum(steps, end - 1)
        return self.actions[steps], valid.astype(np.float32)

    def gripper_switches(self, idx: np.ndarray, horizon: int) -> np.ndarray:
        """(B,) bool: the expert's gripper command changes between the frame before ``idx``
        (same episode) and the end of the chunk, i.e. the chunk holds a grasp or release."""
        idx = np.asarray(idx, dtype=np.int64)
        prev = np.maximum(idx - 1, 0)
        same = (idx > 0) & (self.episode_end[prev] == self.episode_end[idx])
        first = np.where(same, prev, idx)
        steps = np.minimum(idx[:, None] + np.arange(horizon)[None], self.episode_end[idx][:, None] - 1)
        sign = np.sign(self.actions[:, 6])
        return (sign[steps] != sign[first][:, None]).any(axis=1)


def load_demos(roots: Sequence[str | os.PathLike], image_size: int, use_wrist: bool,
               progress: Callable | None = None, max_episodes: int | None = None,
               grasp_rotation: GraspRotation | None = None,
               skip: Callable[[DemoEpisode], bool] | None = None) -> DemoSet:
    """The episodes of the LeRobot folders ``roots`` (the first ``max_episodes`` of each, or
    all), frames resized to ``image_size``.

    Labels that need the simulator come in as hooks, so this stage never imports it:
    ``grasp_rotation(where, states, actions, progress)`` returns each frame's rotation to the
    expert's grasp orientation (``where``: each episode's suite, task id, init state and length;
    e.g. :func:`signvla.sim.expert_labels.grasp_rotation_targets`); ``skip(episode)`` leaves an
    episode out, decided from its parquet alone before its videos are decoded
    (``DemoSet.dropped`` counts them; e.g. :func:`signvla.sim.expert_labels.skip_outside_yaw_window`)."""
    if max_episodes is not None and max_episodes < 1:
        raise InputError(f"max_episodes must be >= 1, got {max_episodes!r}")
    agent, wrist, states, actions, ends, tids, envs, where = [], [], [], [], [], [], [], []
    instructions: list[str] = []
    readers = []
    for root in roots:
        r = LeRobotReader(root)
        need = [DEMO_AGENT] + ([DEMO_WRIST] if use_wrist else [])
        missing = [k for k in need if k not in r.video_keys]
        if missing:
            raise InputError(f"{root}: demo videos {missing} missing (has {r.video_keys})")
        if len(r) == 0:
            raise InputError(f"{root}: the dataset has no episodes")
        readers.append(r)
    counts = [min(len(r), max_episodes or len(r)) for r in readers]
    bar = progress(sum(counts)) if progress else None
    n = 0
    episodes = dropped = 0
    try:
        for r, count in zip(readers, counts, strict=True):
            for i in range(count):
                if skip is not None and skip(r.read(i, videos=False)):
                    dropped += 1  # decided from the parquet alone: its videos are not decoded
                    if bar is not None:
                        bar.update(1)
                    continue
                ep = r.read(i)
                t = len(ep.actions)
                if ep.instruction not in instructions:
                    instructions.append(ep.instruction)
                agent.append(resize_frames(ep.frames[DEMO_AGENT], image_size))
                if use_wrist:
                    wrist.append(resize_frames(ep.frames[DEMO_WRIST], image_size))
                states.append(ep.states)
                actions.append(ep.actions)
                envs.append(ep.env_state)
                if grasp_rotation is not None:
                    x = ep.extra or {}
                    if not all(k in x for k in ("suite", "task_id", "init_state")):
                        raise InputError(f"{r.root} episode {i} does not record its suite, task_id and "
                                         "init_state, which the grasp-rotation targets need (collect "
                                         "with 'signvla sim collect')")
                    where.append((str(x["suite"]), int(x["task_id"]), int(x["init_state"]), t))
                n += t
                ends.append(np.full(t, n, dtype=np.int64))
                tids.append(np.full(t, instructions.index(ep.instruction), dtype=np.int64))
                episodes += 1
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if not actions:
        raise InputError(f"no demo episodes left in {[str(r) for r in roots]}: all {dropped} were "
                         "left out (by the yaw-window filter: record new demos)")
    env_state = (np.concatenate(envs).astype(np.float32) if all(e is not None for e in envs) else None)
    all_states = np.concatenate(states).astype(np.float32)
    all_actions = np.concatenate(actions).astype(np.float32)
    rot = None
    if grasp_rotation is not None:
        rot = np.asarray(grasp_rotation(where, all_states, all_actions, progress), np.float32)
        if rot.shape != (len(all_actions), 3):
            raise InputError(f"grasp_rotation hook returned shape {rot.shape}, expected "
                             f"({len(all_actions)}, 3)")
    return DemoSet(np.concatenate(agent), np.concatenate(wrist) if use_wrist else None,
                   all_states, all_actions, np.concatenate(ends), np.concatenate(tids),
                   instructions, episodes, env_state, rot, dropped)
