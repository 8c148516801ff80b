"""A small local vision-language-action policy, trained on CPU from synthetic expert demos.

What it is: a ~0.3 M-parameter network that reads the agent-view camera (64 px, LIBERO
orientation as clients send it: the simulator array rotated 180 degrees, which is also how the
LeRobot demos store it), the 8-d LIBERO state (eef position, axis-angle, gripper qpos) and the
instruction, and predicts an action chunk (H, 7) in LIBERO's convention. It is trained by
behaviour cloning on the scripted expert's demonstrations in our tabletop suites (synthetic
data), with an L1 loss on the whole chunk. See docs/local_vla.md for how it compares with
GR00T N1 / pi0 (it is not one of them: no pretraining, no large corpus, no GPU).

Pieces, all in this module:

* :class:`LocalVLAConfig` + :data:`PRESETS`: the architecture and training settings (JSON in
  the checkpoint, never pickled).
* :func:`build_model`: instruction tokens -> learned word embeddings (mean-pooled) -> FiLM
  (scale, shift) on every conv block of a small CNN -> spatial soft-argmax keypoints +
  state -> MLP -> ``tanh`` chunk. FiLM makes the instruction gate *which* image features
  survive, which is what grounding "the ketchup" among four distractors needs.
* :func:`load_demos`: reads a LeRobot v2.x folder (``signvla sim collect``, or
  :func:`collect_demos` here) into frame arrays at the model's image size.
* :func:`train`: seeded, resumable (atomic checkpoint every epoch: ``torch.save`` of tensors
  only + ``config.json``; ``torch.load(weights_only=True)``), progress bar.
* :class:`LocalVLAPolicy`: the :class:`signvla.policy.base.Policy` for ``local:PATH``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy.base import NOOP_ACTION, Observation, PolicyError, PolicyMetadata

CHECKPOINT_FORMAT = "signvla-local-vla/1"
WEIGHTS_FILE = "model.pt"  # tensors only (state_dict), loaded with weights_only=True
CONFIG_FILE = "config.json"  # LocalVLAConfig + vocabulary + normalisation + training record
TRAIN_STATE_FILE = "train_state.pt"  # optimiser + RNG state for resuming (tensors only)
AGENT_KEY = "agentview_image"  # simulator observation key (LIBERO orientation)
WRIST_KEY = "robot0_eye_in_hand_image"
DEMO_AGENT = "observation.images.image"  # LeRobot feature keys
DEMO_WRIST = "observation.images.wrist_image"
PAD, UNK = "<pad>", "<unk>"
AUX_DIM = 6  # object - gripper (3) and goal - gripper (3)
AUX_ROT_DIM = 3  # with aux_rotation: the rotation from the gripper to the expert's grasp (rad)
AUX_SCALE = 10.0  # auxiliary targets in decimetres: O(1) values, like the standardised state


# -- configuration ---------------------------------------------------------------------------
@dataclass(frozen=True)
class LocalVLAConfig:
    """Architecture and training of the local VLA (stored as JSON in the checkpoint)."""

    image_size: int = 64  # square input size; demos/observations are resized to it
    use_wrist: bool = False  # also read the wrist camera (costs one more render per step)
    horizon: int = 8  # H: actions predicted per chunk
    replan_steps: int = 8  # actions executed per chunk before re-querying (ChunkBroker); the
    #   whole chunk: re-planning after 4 of 8 let the learner put the grasp off chunk after
    #   chunk (each new chunk closed the fingers "in 5 steps"; 46 % -> 62 %, docs/local_vla.md)
    channels: tuple[int, ...] = (16, 32, 32, 32)  # conv widths (stride 2 each, the last stride 1)
    text_dim: int = 64  # word-embedding width of the learned text encoder
    max_tokens: int = 16  # instruction tokens kept (longer ones are cut)
    hidden: int = 256  # MLP head width
    epochs: int = 30  # passes over the demo frames
    batch_size: int = 64  # frames per optimiser step
    lr: float = 1e-3  # AdamW learning rate (cosine decay to 10%)
    weight_decay: float = 1e-4  # AdamW weight decay
    shift_pad: int = 4  # random-shift augmentation: pad by this many pixels, crop back
    seed: int = 0  # seeds init, shuffling and augmentation (deterministic training)
    threads: int = 1  # torch CPU threads (1 is ~9x more CPU-efficient than 2 on a busy 2-core box)
    aux_weight: float = 0.0  # weight of the auxiliary loss: predict where the task's object and
    #   its goal are relative to the gripper (demos' observation.environment_state); 0 = off
    aux_rotation: bool = False  # the auxiliary head also predicts the rotation (axis-angle, rad)
    #   from the gripper to the expert's grasp orientation: the grasp yaw follows the object's
    #   orientation, which the images show and the state does not (needs demos whose episodes
    #   name their suite, task and init state, as ours do; see expert_grasp_yaws)
    ema_decay: float = 0.0  # the policy's weights are this exponential moving average of the
    #   trained ones (0 = off; 0.999 ~ the last 1000 steps): one step's weights drive a closed
    #   loop much less reliably than their average
    gripper_dropout: float = 0.0  # probability that a training frame's gripper-opening inputs
    #   (state dims 6, 7) are replaced by their mean, so the decision to close must also
    #   be read from the images; the opening alone predicts the expert's gripper command on all
    #   but the few frames where it switches (a copycat shortcut: the learner, at the object
    #   with open fingers, keeps them open); 1 = never read it, at inference too
    gripper_switch_weight: float = 1.0  # training only: loss weight of the gripper dimension on
    #   chunks in which the expert's gripper command switches (close at the object, open over
    #   the goal): ~11 % of the frames (H = 8) carry the whole decision of when to grasp

    def __post_init__(self) -> None:
        if not 32 <= int(self.image_size) <= 256:
            raise ValueError(f"LocalVLAConfig.image_size must be in 32..256, got {self.image_size!r}")
        if self.horizon < 1:
            raise ValueError(f"LocalVLAConfig.horizon must be >= 1, got {self.horizon!r}")
        if not 1 <= self.replan_steps <= self.horizon:
            raise ValueError(f"LocalVLAConfig.replan_steps must be in 1..horizon ({self.horizon}), "
                             f"got {self.replan_steps!r}")
        if not self.channels or any(int(c) < 1 for c in self.channels):
            raise ValueError(f"LocalVLAConfig.channels must be positive widths, got {self.channels!r}")
        if self.image_size // 2 ** len(self.channels) < 2:
            raise ValueError(f"{len(self.channels)} stride-2 blocks leave < 2 px of a "
                             f"{self.image_size} px image; use fewer channels or a bigger image")
        for name in ("text_dim", "max_tokens", "hidden", "epochs", "batch_size", "threads"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"LocalVLAConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if not 0.0 <= self.aux_weight <= 100.0:
            raise ValueError(f"LocalVLAConfig.aux_weight must be in 0..100, got {self.aux_weight!r}")
        if self.aux_rotation and self.aux_weight <= 0:
            raise ValueError("LocalVLAConfig.aux_rotation needs aux_weight > 0 (it is part of the "
                             f"auxiliary head), got aux_weight={self.aux_weight!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"LocalVLAConfig.ema_decay must be in [0, 1), got {self.ema_decay!r}")
        if not 0.0 <= self.gripper_dropout <= 1.0:
            raise ValueError(f"LocalVLAConfig.gripper_dropout must be in 0..1, got {self.gripper_dropout!r}")
        if not 0.0 < self.gripper_switch_weight <= 100.0:
            raise ValueError("LocalVLAConfig.gripper_switch_weight must be in (0, 100], got "
                             f"{self.gripper_switch_weight!r}")
        if self.lr <= 0 or self.weight_decay < 0 or self.shift_pad < 0:
            raise ValueError(f"LocalVLAConfig needs lr > 0, weight_decay >= 0, shift_pad >= 0; got "
                             f"{self.lr!r}, {self.weight_decay!r}, {self.shift_pad!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LocalVLAConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"unknown local VLA config field(s) {unknown}; known: {sorted(known)}")
        d = dict(d)
        if "channels" in d:
            d["channels"] = tuple(int(c) for c in d["channels"])
        return cls(**d)


PRESETS: dict[str, LocalVLAConfig] = {
    # the default: agent view only, 64 px (one render per control step at evaluation)
    "small": LocalVLAConfig(),
    # both cameras (doubles the rendering cost per step; more data-efficient for grasping)
    "wrist": LocalVLAConfig(use_wrist=True),
    # both cameras + the auxiliary "where is the named object, where is its goal" loss, which
    # needs demos with observation.environment_state (collect_demos records it)
    "grounded": LocalVLAConfig(use_wrist=True, aux_weight=0.5, epochs=20),
    # grounded, whose policy is the moving average of its weights (steadier closed loop)
    "grounded-ema": LocalVLAConfig(use_wrist=True, aux_weight=0.5, epochs=20, ema_decay=0.999),
    # grounded-ema whose auxiliary head also says how to turn the gripper for the grasp
    "grounded-rot": LocalVLAConfig(use_wrist=True, aux_weight=0.5, epochs=20, ema_decay=0.999,
                                   aux_rotation=True),
    # grounded-ema whose grasp decision comes from the cameras: it never reads the gripper
    # opening (a copycat shortcut for "keep the fingers as they are") and the chunks where the
    # expert grasps or releases weigh 5x in the gripper's loss
    "grounded-grasp": LocalVLAConfig(use_wrist=True, aux_weight=0.5, epochs=20, ema_decay=0.999,
                                     gripper_dropout=1.0, gripper_switch_weight=5.0),
    # a tiny network for tests and smoke runs
    "tiny": LocalVLAConfig(channels=(8, 16, 16), text_dim=16, hidden=64, epochs=5, batch_size=32,
                           horizon=4, replan_steps=2),
}


def get_preset(name: str) -> LocalVLAConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown local VLA preset {name!r}; choose one of: {', '.join(PRESETS)}") from None


# -- text ------------------------------------------------------------------------------------
def tokenize(text: str) -> list[str]:
    """Lower-case word tokens; punctuation is dropped (signed instructions have none)."""
    return re.findall(r"[a-z0-9]+", text.lower())


def build_vocab(instructions: Sequence[str]) -> list[str]:
    words = sorted({w for s in instructions for w in tokenize(s)})
    return [PAD, UNK, *words]


def encode_text(text: str, vocab: Sequence[str], max_tokens: int) -> np.ndarray:
    index = {w: i for i, w in enumerate(vocab)}
    ids = [index.get(w, 1) for w in tokenize(text)][:max_tokens]
    out = np.zeros(max_tokens, dtype=np.int64)
    out[: len(ids)] = ids
    return out


# -- images ----------------------------------------------------------------------------------
def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size, size, 3) uint8 (area interpolation when shrinking)."""
    frames = np.asarray(frames)
    if frames.shape[1] == size and frames.shape[2] == size:
        return np.ascontiguousarray(frames, dtype=np.uint8)
    cv2 = require("cv2", purpose="resizing camera frames")
    interp = cv2.INTER_AREA if frames.shape[1] > size else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size, size), interpolation=interp) for f in frames]).astype(np.uint8)


def obs_image(obs: Observation, key: str, size: int) -> np.ndarray:
    """A simulator image (LIBERO orientation) as the model sees it: rotated 180 degrees like
    LIBERO clients and our LeRobot demos, resized to ``size``."""
    try:
        img = np.asarray(obs[key])
    except KeyError:
        raise PolicyError(f"local VLA needs observation key {key!r} (render that camera)") from None
    if img.ndim != 3 or img.shape[2] != 3:
        raise PolicyError(f"observation {key!r} has shape {img.shape}, expected (H, W, 3)")
    return resize_frames(np.ascontiguousarray(img[::-1, ::-1])[None], size)[0]


# -- demo data ------------------------------------------------------------------------------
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
    #   (axis-angle, rad), if load_demos was asked for it; NaN where it is not known (frames
    #   after an expert retry chose another grasp)
    dropped: int = 0  # episodes load_demos left out (expert_yaw_window)

    def aux_targets(self, idx: np.ndarray, rotation: bool = False) -> np.ndarray:
        """(B, 6): object and goal positions relative to the gripper, in decimetres; with
        ``rotation``, (B, 9): then the rotation to the grasp orientation, in radians (NaN
        where unknown: leave those out of the loss)."""
        if rotation and self.grasp_rotation is None:
            raise InputError("these demos were loaded without the grasp rotation targets "
                             "(load_demos(..., grasp_rotation=True))")
        if self.env_state is None:
            raise InputError("these demos have no observation.environment_state (object and goal "
                             "positions) for the auxiliary loss; collect them with "
                             "'python -m signvla.policy.local_vla collect', or train with aux_weight 0")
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


def rotation_to_grasp(states: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 3) axis-angle of ``R_des R_cur^T`` with ``R_des = Rz(yaw) R_DOWN``: the rotation
    the scripted expert's orientation controller drives to zero (its rotation action is this,
    times a gain, clipped). ``states`` are LIBERO 8-d states (axis-angle at 3:6)."""
    from signvla.policy.scripted import R_DOWN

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
    yaw at its first step, from the object's orientation and the room around it). Privileged,
    training-time knowledge recomputed from what each demo episode records; a policy never
    gets it at run time. (An expert retry after a failed grasp may choose another yaw; the
    first choice is what is returned.)"""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from signvla.policy.scripted import ScriptedPolicy
    from signvla.sim.evaluate import NUM_WAIT_STEPS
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
                env, env_key = _layout_env(suite, task_id, top, SimConfig(render=False)), (suite, task_id)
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


def outside_yaw_window(ep, window: float, slack: float = np.radians(10)) -> bool:
    """Does demo episode ``ep`` grasp a box at a yaw the scripted expert of ``window``
    (:attr:`ExpertConfig.yaw_window`) would not choose? Demos recorded before the window moved
    from -pi/2 to -pi/4 turn the hand the other way (yaw - pi) on box layouts whose side sat near
    +-90 degrees; mixed with new demos, the learner sees both turns for one picture. Round objects
    (all yaws equivalent) and episodes that do not name their task are never outside."""
    from signvla.policy.scripted import _is_round
    from signvla.sim.objects import get_object
    from signvla.sim.suites import get_sim_task

    x = ep.extra or {}
    if "suite" not in x or "task_id" not in x:
        return False
    try:
        spec = get_object(get_sim_task(str(x["suite"]), int(x["task_id"])).goal.object)
    except (KeyError, InputError):
        return False
    if _is_round(spec):
        return False
    yaws = grasp_yaws_at_close(ep.states, ep.actions)
    rel = (yaws - window + slack) % (2 * np.pi)  # 0 at window - slack
    return bool(np.any(rel >= np.pi + 2 * slack))


def load_demos(roots: Sequence[str | os.PathLike], image_size: int, use_wrist: bool,
               progress: Callable | None = None, max_episodes: int | None = None,
               grasp_rotation: bool = False, expert_yaw_window: float | None = None) -> DemoSet:
    """The episodes of the LeRobot folders ``roots`` (the first ``max_episodes`` of each, or
    all), frames resized to ``image_size``. ``grasp_rotation`` also computes each frame's
    rotation to the expert's grasp orientation (:func:`expert_grasp_yaws`; needs episodes
    that record their suite, task id and init state). With ``expert_yaw_window`` the box
    grasps that turn outside that window are left out (:func:`outside_yaw_window`;
    ``DemoSet.dropped`` counts them)."""
    if max_episodes is not None and max_episodes < 1:
        raise InputError(f"max_episodes must be >= 1, got {max_episodes!r}")
    from signvla.sim.lerobot import LeRobotReader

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
                if expert_yaw_window is not None and outside_yaw_window(r.read(i, videos=False),
                                                                        expert_yaw_window):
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
                if grasp_rotation:
                    x = ep.extra or {}
                    if not all(k in x for k in ("suite", "task_id", "init_state")):
                        raise InputError(f"{r.root} episode {i} does not record its suite, task_id and "
                                         "init_state, which the grasp-rotation targets need (collect "
                                         "with 'python -m signvla.policy.local_vla collect')")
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
        raise InputError(f"no demo episodes left in {[str(r) for r in roots]}: all {dropped} grasp "
                         "a box outside the expert's yaw window (record new demos)")
    env_state = (np.concatenate(envs).astype(np.float32) if all(e is not None for e in envs) else None)
    all_states = np.concatenate(states).astype(np.float32)
    all_actions = np.concatenate(actions).astype(np.float32)
    rot = None
    if grasp_rotation:
        yaws = expert_grasp_yaws([w[:3] for w in where], progress=progress)
        per_frame = np.concatenate([np.full(w[3], yaws[w[:3]]) for w in where])
        rot = rotation_to_grasp(all_states, per_frame)
        # the expert's rotation action is clip(gain * rotation) for the grasp it is aiming at:
        # where the recorded action disagrees, a retry chose another grasp; unknown there
        from signvla.policy.scripted import ExpertConfig

        expected = np.clip(ExpertConfig().rot_gain * rot, -1.0, 1.0)
        rot[np.abs(expected - all_actions[:, 3:6]).max(axis=1) > 1e-3] = np.nan
    return DemoSet(np.concatenate(agent), np.concatenate(wrist) if use_wrist else None,
                   all_states, all_actions, np.concatenate(ends), np.concatenate(tids),
                   instructions, episodes, env_state, rot, dropped)


class _Watch:
    """The expert, remembering the observation it was last asked about (DAgger's learner acts
    on the same observation the expert labels)."""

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


def _layout_env(suite: str, task_id: int, top: int, config):
    """An environment whose init states reach ``top``: past the stored ones (LIBERO's 50),
    further layouts are drawn from the same seed on demand (training data only; evaluation
    always starts from the stored states)."""
    from signvla.sim.init_states import NUM_INIT_STATES, LayoutStates
    from signvla.sim.tabletop import make_env

    if top < NUM_INIT_STATES:
        return make_env(suite, task_id, config)
    if suite.startswith("libero_"):
        raise InputError(f"init state {top} is past LIBERO's stored ones (0..{NUM_INIT_STATES - 1}); "
                         "extra layouts exist only for the tabletop suites")
    states = LayoutStates(suite, task_id, top + 1)
    env = make_env(suite, task_id, config, init_states=states)
    states.env = env
    return env


def _collect_job(suite: str, task_id: int, ks: list[int], image_size: int, noise: float = 0.0,
                 learner: str | None = None, beta: float = 0.0,
                 replan_steps: int | None = None) -> list[dict]:
    from signvla.policy.registry import make_policy
    from signvla.policy.wrappers import ChunkBroker
    from signvla.sim.collect import record_episode
    from signvla.sim.tabletop import SimConfig

    os.environ.setdefault("MUJOCO_GL", "egl")
    expert = _Watch(make_policy("scripted"))
    student = ChunkBroker(LocalVLAPolicy(learner), replan_steps) if learner else None
    env = _layout_env(suite, task_id, max(ks), SimConfig(image_size=image_size, render=True))
    out = []
    try:
        for k in ks:
            if student is None:
                out.append(record_episode(env, expert, k, noise=noise))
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
                return a if rng.random() < beta else mine

            rec = record_episode(env, expert, k, perturb=run_student)
            rec["dagger"] = {"learner": str(learner), "beta": float(beta),
                             "replan_steps": replan_steps}
            out.append(rec)
        return out
    finally:
        env.close()


def collect_demos(out: str | os.PathLike, suite: str = "object", init_states: Sequence[int] = range(10, 50),
                  tasks: Sequence[int] | None = None, image_size: int = 64, workers: int = 1,
                  per_job: int = 2, progress: Callable | None = None, noise: float = 0.0,
                  learner: str | None = None, beta: float = 0.0,
                  replan_steps: int | None = None) -> dict[str, Any]:
    """Expert demos from chosen init states, e.g. 10..49, so that ``signvla sim eval
    --episodes 10`` (init states 0..9) measures held-out layouts. Same LeRobot writer and
    episode recorder as ``signvla sim collect`` (which always records states 0..N-1); jobs go
    round-robin over tasks so a partial run covers every task; resumes. ``noise`` is DART's
    executed-action noise (see :func:`signvla.sim.collect.record_episode`); the episodes also
    record the object and goal positions (``observation.environment_state``) for the
    auxiliary loss.

    ``learner`` (a local VLA checkpoint) makes it a DAgger round (Ross et al. 2011): the learner
    drives the robot (the expert's own action runs with probability ``beta``) while the
    expert labels every state the learner reaches; failed episodes are kept too, since their
    labels are what the learner must learn (how to recover from where it went wrong).
    ``replan_steps`` is how many actions of each learner chunk run before it is asked again
    (None: the checkpoint's advice); use what evaluation will use."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from signvla.sim.lerobot import LeRobotWriter
    from signvla.sim.suites import get_suite

    if not 0.0 <= noise <= 1.0:
        raise InputError(f"noise must be in 0..1 (action units), got {noise!r}")
    if not 0.0 <= beta <= 1.0:
        raise InputError(f"beta must be in 0..1, got {beta!r}")
    if replan_steps is not None and (learner is None or replan_steps < 1):
        raise InputError(f"replan_steps ({replan_steps!r}) needs a learner and must be >= 1")
    if learner is not None:
        if noise > 0:
            raise InputError("a DAgger round (learner) takes no noise")
        learner = str(_resolve_checkpoint(learner))
    t0 = time.perf_counter()
    writer = LeRobotWriter(out, fps=20, image_size=image_size)
    done = writer.recorded()
    ids = list(tasks) if tasks is not None else list(range(len(get_suite(suite))))
    ks = list(init_states)
    jobs = []
    for i in range(0, len(ks), per_job):
        for tid in ids:
            todo = [k for k in ks[i:i + per_job] if (suite, tid, k) not in done]
            if todo:
                jobs.append((suite, tid, todo))
    bar = progress(sum(len(j[2]) for j in jobs)) if progress and jobs else None
    kept = failed = 0  # failed: episodes that did not succeed (a DAgger round keeps them)

    def write(rec: dict) -> None:
        nonlocal kept, failed
        if bar is not None:
            bar.update(1)
        failed += not rec["success"]
        if len(rec["actions"]) == 0 or not (rec["success"] or learner is not None):
            return
        writer.add_episode(rec["instruction"], rec["frames"], rec["states"], rec["actions"],
                           extra={"suite": rec["suite"], "task_id": rec["task_id"],
                                  "init_state": rec["init_state"], "success": bool(rec["success"]),
                                  "synthetic": True, "noise": rec["noise"]}
                           | ({"dagger": rec["dagger"]} if "dagger" in rec else {}),
                           env_state=rec["env_state"])
        kept += 1

    try:
        if workers == 1:
            for job in jobs:
                for rec in _collect_job(*job, image_size, noise, learner, beta, replan_steps):
                    write(rec)
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_collect_job, *job, image_size, noise, learner, beta, replan_steps)
                        for job in jobs]
                for f in as_completed(futs):
                    for rec in f.result():
                        write(rec)
    finally:
        if bar is not None:
            bar.close()
    return {"out": str(out), "recorded": kept, "failed": failed, "skipped_existing": len(done),
            "total_episodes": writer.num_episodes, "total_frames": writer.total_frames,
            "wall_s": round(time.perf_counter() - t0, 2)}


# -- model -----------------------------------------------------------------------------------
def build_model(cfg: LocalVLAConfig, vocab_size: int):
    """The network (a torch ``nn.Module``); torch is imported here, not at module import."""
    torch = require("torch", purpose="the local VLA policy")
    nn = torch.nn

    class FiLMBlock(nn.Module):
        """conv -> GroupNorm -> FiLM(text) -> ReLU: the instruction scales and shifts every
        channel, so the same pixels light up different features for different objects."""

        def __init__(self, c_in: int, c_out: int, stride: int, cond: int) -> None:
            super().__init__()
            self.conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)
            self.norm = nn.GroupNorm(min(8, c_out), c_out)
            self.film = nn.Linear(cond, 2 * c_out)
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)

        def forward(self, x, t):
            gamma, beta = self.film(t).chunk(2, dim=-1)
            x = self.norm(self.conv(x))
            return torch.relu(x * (1 + gamma[..., None, None]) + beta[..., None, None])

    class Encoder(nn.Module):
        """A small FiLM-conditioned CNN ending in spatial soft-argmax keypoints + mean pool."""

        def __init__(self, cond: int) -> None:
            super().__init__()
            chans = [3, *cfg.channels]
            n = len(cfg.channels)
            self.blocks = nn.ModuleList(
                FiLMBlock(chans[i], chans[i + 1], 2 if i < n - 1 else 1, cond) for i in range(n))
            self.out_dim = 3 * chans[-1]

        def forward(self, img, t):
            x = img.permute(0, 3, 1, 2).float() / 255.0 - 0.5
            for b in self.blocks:
                x = b(x, t)
            bsz, c, h, w = x.shape
            attn = torch.softmax(x.reshape(bsz, c, h * w), dim=-1)
            ys = torch.linspace(-1.0, 1.0, h, device=x.device)
            xs = torch.linspace(-1.0, 1.0, w, device=x.device)
            gy, gx = torch.meshgrid(ys, xs, indexing="ij")
            kx = (attn * gx.reshape(1, 1, -1)).sum(-1)
            ky = (attn * gy.reshape(1, 1, -1)).sum(-1)
            return torch.cat([kx, ky, x.mean(dim=(2, 3))], dim=-1)

    class LocalVLA(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.embed = nn.Embedding(vocab_size, cfg.text_dim, padding_idx=0)
            self.text = nn.Sequential(nn.Linear(cfg.text_dim, cfg.hidden), nn.ReLU(),
                                      nn.Linear(cfg.hidden, cfg.hidden))
            self.agent = Encoder(cfg.hidden)
            self.wrist = Encoder(cfg.hidden) if cfg.use_wrist else None
            feat = self.agent.out_dim + (self.wrist.out_dim if self.wrist is not None else 0)
            # the auxiliary head says where the named object and its goal are (relative to the
            # gripper); its estimate also feeds the action head, so grounding drives the action
            self.aux = None
            aux_dim = AUX_DIM + (AUX_ROT_DIM if cfg.aux_rotation else 0)
            if cfg.aux_weight > 0:
                self.aux = nn.Sequential(nn.Linear(feat + 8 + cfg.hidden, cfg.hidden), nn.ReLU(),
                                         nn.Linear(cfg.hidden, aux_dim))
            self.head = nn.Sequential(
                nn.Linear(feat + 8 + cfg.hidden + (aux_dim if self.aux is not None else 0), cfg.hidden),
                nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.horizon * 7))
            self.register_buffer("state_mean", torch.zeros(8))
            self.register_buffer("state_std", torch.ones(8))

        def encode_text(self, tokens):
            mask = (tokens != 0).float()[..., None]
            e = (self.embed(tokens) * mask).sum(1) / mask.sum(1).clamp(min=1.0)
            return self.text(e)

        def forward(self, agent, state, tokens, wrist=None, return_aux=False):
            t = self.encode_text(tokens)
            parts = [self.agent(agent, t)]
            if self.wrist is not None:
                if wrist is None:
                    raise ValueError("this model reads the wrist camera; pass wrist images")
                parts.append(self.wrist(wrist, t))
            if cfg.gripper_dropout >= 1.0:  # trained without the opening: never read it
                state = torch.cat([state[:, :6], self.state_mean[6:8].expand(len(state), 2)], dim=1)
            s = (state - self.state_mean) / self.state_std
            x = torch.cat([*parts, s, t], dim=-1)
            aux = self.aux(x) if self.aux is not None else None
            out = self.head(x if aux is None else torch.cat([x, aux], dim=-1))
            chunk = torch.tanh(out).reshape(-1, cfg.horizon, 7)
            return (chunk, aux) if return_aux else chunk

    return LocalVLA()


# -- checkpoints -----------------------------------------------------------------------------
def _save_checkpoint(path: Path, model, optim, meta: dict[str, Any], raw=None) -> None:
    """Write the checkpoint folder atomically: a sibling temp folder, then swapped in (the old
    one survives as ``<name>.old`` until the swap is done, and is used if a kill hits between).
    ``model`` is what the policy runs (the EMA when there is one); ``raw``, the weights being
    trained, goes to the training state so that a resumed run goes on from them."""
    import shutil

    torch = require("torch")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    old = path.with_name(path.name + ".old")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    torch.save(model.state_dict(), tmp / WEIGHTS_FILE)
    if optim is not None:
        ts = {"optimizer": optim.state_dict(), "step": int(meta["train"]["step"])}
        if raw is not None:
            ts["raw_model"] = raw.state_dict()
        torch.save(ts, tmp / TRAIN_STATE_FILE)
    (tmp / CONFIG_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    if path.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(path, old)
    os.replace(tmp, path)
    if old.exists():
        shutil.rmtree(old)


def _resolve_checkpoint(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_file() and p.name in (WEIGHTS_FILE, CONFIG_FILE):
        p = p.parent
    if not (p / CONFIG_FILE).exists():
        old = p.with_name(p.name + ".old")
        if (old / CONFIG_FILE).exists():
            return old  # a kill hit between the two renames of a save
        raise InputError(f"{path} is not a local VLA checkpoint: {p / CONFIG_FILE} is missing "
                         "(train one with 'signvla train-policy --data DEMOS --out CKPT')")
    return p


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    p = _resolve_checkpoint(path)
    try:
        meta = json.loads((p / CONFIG_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p / CONFIG_FILE} is not JSON: {exc}") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{p / CONFIG_FILE}: format {meta.get('format')!r}, expected "
                         f"{CHECKPOINT_FORMAT!r}")
    return meta


def load_model(path: str | os.PathLike):
    """(model in eval mode, meta dict) from a checkpoint folder; tensors only, no pickle."""
    torch = require("torch", purpose="the local VLA policy")
    p = _resolve_checkpoint(path)
    meta = read_meta(p)
    cfg = LocalVLAConfig.from_dict(meta["config"])
    model = build_model(cfg, len(meta["vocab"]))
    try:
        sd = torch.load(p / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        model.load_state_dict(sd)
    except FileNotFoundError:
        raise InputError(f"{p / WEIGHTS_FILE} is missing") from None
    except (RuntimeError, KeyError, ValueError) as exc:
        raise InputError(f"{p / WEIGHTS_FILE} does not fit its {CONFIG_FILE}: {exc}") from None
    model.eval()
    return model, meta


# -- training --------------------------------------------------------------------------------
def _shift(torch, imgs, pad: int, gen):
    """Random-shift augmentation (pad with edge pixels, crop back at a random offset)."""
    if pad <= 0:
        return imgs
    b, h, w, _ = imgs.shape
    x = imgs.permute(0, 3, 1, 2).float()
    x = torch.nn.functional.pad(x, (pad, pad, pad, pad), mode="replicate")
    ox = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    oy = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    rows = (oy[:, None] + torch.arange(h)[None])  # (B, H)
    cols = (ox[:, None] + torch.arange(w)[None])  # (B, W)
    x = x[torch.arange(b)[:, None, None, None], torch.arange(3)[None, :, None, None],
          rows[:, None, :, None], cols[:, None, None, :]]
    return x.permute(0, 2, 3, 1)


def _lr_at(cfg: LocalVLAConfig, step: int, total: int) -> float:
    warm = min(100, max(1, total // 20))
    if step < warm:
        return float(cfg.lr * (step + 1) / warm)
    frac = (step - warm) / max(1, total - warm)
    return float(cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(1.0, frac)))))


def train(data: DemoSet, out: str | os.PathLike, cfg: LocalVLAConfig, *,
          sources: Sequence[str] = (), progress: Callable | None = None,
          stop_after_steps: int | None = None, save_every_steps: int = 200,
          init: str | os.PathLike | None = None) -> dict[str, Any]:
    """Behaviour cloning with an L1 loss on the (H, 7) chunk; resumes from ``out`` if it holds
    a checkpoint of the same config and data. The batch order and augmentation of step ``s``
    are drawn from ``(seed, epoch, s)``, so a resumed run is bit-identical to an uninterrupted
    one. ``stop_after_steps`` ends early (tests; a stand-in for a kill). ``init`` starts from
    another checkpoint's weights (same architecture and vocabulary: fine-tuning, e.g. after a
    DAgger round) instead of a random initialisation; its state standardisation is kept."""
    torch = require("torch", purpose="training the local VLA policy")
    torch.set_num_threads(int(cfg.threads))
    out = Path(out)
    if len(data) < 1:
        raise InputError("no demo frames to train on")
    vocab = build_vocab(data.instructions)
    n = len(data)
    steps_per_epoch = max(1, n // cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    if cfg.aux_weight > 0:
        data.aux_targets(np.arange(1), cfg.aux_rotation)  # names a missing demo field before any work
    fingerprint = {"frames": int(n), "episodes": int(data.episodes),
                   "instructions": list(data.instructions),
                   "action_sum": round(float(np.abs(data.actions).sum()), 3)}
    torch.manual_seed(cfg.seed)
    model = build_model(cfg, len(vocab))
    optim = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ema = build_model(cfg, len(vocab)) if cfg.ema_decay > 0 else None
    step, history, wall = 0, [], 0.0
    if (out / CONFIG_FILE).exists() or out.with_name(out.name + ".old").exists():
        ck = _resolve_checkpoint(out)
        meta = read_meta(ck)
        same = {k: v for k, v in meta["config"].items() if k != "threads"} == \
            {k: v for k, v in cfg.to_dict().items() if k != "threads"}  # threads: speed only
        if not same or meta["train"]["data"] != fingerprint:
            raise InputError(f"{out} holds a checkpoint of another config or data set; use another "
                             "--out, or delete it to start over")
        if meta["train"]["step"] >= total:
            return meta["train"] | {"resumed": True, "already_done": True}
        policy_sd = torch.load(ck / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        ts = torch.load(ck / TRAIN_STATE_FILE, map_location="cpu", weights_only=True)
        model.load_state_dict(ts["raw_model"] if ema is not None else policy_sd)
        if ema is not None:
            ema.load_state_dict(policy_sd)
        optim.load_state_dict(ts["optimizer"])
        step, history, wall = int(meta["train"]["step"]), list(meta["train"]["history"]), \
            float(meta["train"]["wall_s"])
    elif init is not None:
        src = _resolve_checkpoint(init)
        src_meta = read_meta(src)
        arch = ("image_size", "use_wrist", "horizon", "channels", "text_dim", "max_tokens", "hidden")
        mine = cfg.to_dict()
        diff = [k for k in arch if src_meta["config"].get(k) != mine[k]]
        if (cfg.aux_weight > 0) != (float(src_meta["config"].get("aux_weight", 0.0)) > 0):
            diff.append("aux_weight (on/off)")
        if cfg.aux_rotation != bool(src_meta["config"].get("aux_rotation", False)):
            diff.append("aux_rotation")
        if diff or list(src_meta["vocab"]) != vocab:
            raise InputError(f"--init {init}: its architecture differs in {diff or ['vocabulary']}; "
                             "fine-tune only from a checkpoint of the same preset and instructions")
        model.load_state_dict(torch.load(src / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    else:
        mean = data.states.mean(0)
        std = np.maximum(data.states.std(0), 1e-3)
        model.state_mean.copy_(torch.from_numpy(mean))
        model.state_std.copy_(torch.from_numpy(std))
    if ema is not None and step == 0:
        ema.load_state_dict(model.state_dict())
    resumed_from = step
    tokens = torch.from_numpy(np.stack([encode_text(s, vocab, cfg.max_tokens)
                                        for s in data.instructions]))
    agent = torch.from_numpy(data.agent)
    wrist = torch.from_numpy(data.wrist) if data.wrist is not None else None
    states = torch.from_numpy(data.states)

    def meta_now() -> dict[str, Any]:
        return {"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "vocab": vocab,
                "instructions": list(data.instructions),
                "train": {"step": step, "total_steps": total, "epoch": step // steps_per_epoch,
                          "epochs": cfg.epochs, "steps_per_epoch": steps_per_epoch,
                          "history": history, "wall_s": round(wall, 2), "data": fingerprint,
                          "sources": [str(s) for s in sources], "synthetic_demos": True,
                          "init": str(init) if init is not None else None}}

    bar = progress(total) if progress else None
    if bar is not None and step:
        bar.update(step)
    model.train()
    t_last = time.perf_counter()
    epoch_loss: list[float] = []
    epoch_aux: list[float] = []
    try:
        while step < total:
            epoch, k = divmod(step, steps_per_epoch)
            perm = np.random.default_rng([cfg.seed, epoch]).permutation(n)
            idx = perm[k * cfg.batch_size:(k + 1) * cfg.batch_size]
            gen = torch.Generator().manual_seed(int(cfg.seed) * 1_000_003 + step)
            target, valid = data.chunks(idx, cfg.horizon)
            ti = torch.from_numpy(idx)
            a = _shift(torch, agent[ti], cfg.shift_pad, gen)
            w = _shift(torch, wrist[ti], cfg.shift_pad, gen) if wrist is not None else None
            st = states[ti]
            if cfg.gripper_dropout > 0:
                drop = torch.rand(len(idx), generator=gen) < cfg.gripper_dropout
                st = st.clone()
                st[drop, 6:8] = model.state_mean[6:8]
            pred, aux = model(a, st, tokens[torch.from_numpy(data.text_ids[idx])], w,
                              return_aux=True)
            diff = (pred - torch.from_numpy(target)).abs()
            if cfg.gripper_switch_weight != 1.0:
                dim_w = torch.ones(len(idx), 1, 7)
                dim_w[torch.from_numpy(data.gripper_switches(idx, cfg.horizon)), :, 6] = \
                    cfg.gripper_switch_weight
                diff = diff * dim_w
            err = diff.mean(-1)
            vm = torch.from_numpy(valid)
            loss = (err * vm).sum() / vm.sum().clamp(min=1.0)
            if aux is not None:
                tgt = torch.from_numpy(data.aux_targets(idx, cfg.aux_rotation))
                known = ~torch.isnan(tgt)  # rotation targets after an expert retry are unknown
                aux_err = torch.nn.functional.smooth_l1_loss(aux[known], tgt[known])
                loss = loss + cfg.aux_weight * aux_err
                epoch_aux.append(float(aux_err.detach()))
            for g in optim.param_groups:
                g["lr"] = _lr_at(cfg, step, total)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            if ema is not None:
                # the usual warm-up: early on, average over the steps there have been
                d = min(cfg.ema_decay, (1.0 + step) / (10.0 + step))
                with torch.no_grad():
                    for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                        pe.lerp_(pm, 1.0 - d)
            step += 1
            epoch_loss.append(float(loss.detach()))
            if bar is not None:
                bar.update(1)
                if hasattr(bar, "set_postfix"):
                    bar.set_postfix(loss=f"{np.mean(epoch_loss[-50:]):.4f}", refresh=False)
            end_of_epoch = step % steps_per_epoch == 0
            if end_of_epoch:
                rec = {"epoch": step // steps_per_epoch, "loss": round(float(np.mean(epoch_loss)), 5)}
                if epoch_aux:
                    rec["aux_loss"] = round(float(np.mean(epoch_aux)), 5)
                history.append(rec)
                epoch_loss, epoch_aux = [], []
            stopping = stop_after_steps is not None and step - resumed_from >= stop_after_steps
            if end_of_epoch or step % save_every_steps == 0 or step == total or stopping:
                now = time.perf_counter()
                wall += now - t_last
                t_last = now
                model.eval()
                if ema is not None:
                    _save_checkpoint(out, ema, optim, meta_now(), raw=model)
                else:
                    _save_checkpoint(out, model, optim, meta_now())
                model.train()
            if stopping:
                break
    finally:
        if bar is not None:
            bar.close()
    return meta_now()["train"] | {"resumed_from_step": resumed_from, "out": str(out)}


# -- the policy ------------------------------------------------------------------------------
class LocalVLAPolicy:
    """``local:PATH``: the trained network as a :class:`signvla.policy.base.Policy`."""

    def __init__(self, path: str | os.PathLike, threads: int | None = None) -> None:
        torch = require("torch", purpose="the local VLA policy")
        self.path = str(path)
        self.model, self.meta = load_model(path)
        self.cfg = LocalVLAConfig.from_dict(self.meta["config"])
        torch.set_num_threads(int(threads or self.cfg.threads))
        self._torch = torch
        self._vocab = list(self.meta["vocab"])
        self._tokens: dict[str, Any] = {}
        self.cameras = ("agentview",) + (("robot0_eye_in_hand",) if self.cfg.use_wrist else ())

    @property
    def metadata(self) -> PolicyMetadata:
        return PolicyMetadata(
            name=f"local:{self.path}", action_horizon=self.cfg.horizon, needs_images=True,
            extra={"replan_steps": self.cfg.replan_steps, "image_size": self.cfg.image_size,
                   "cameras": list(self.cameras), "instructions": list(self.meta["instructions"]),
                   "trained_steps": self.meta["train"]["step"]})

    def reset(self) -> None:
        """Stateless between calls: nothing to clear."""

    def _text(self, instruction: str):
        t = self._tokens.get(instruction)
        if t is None:
            ids = encode_text(instruction, self._vocab, self.cfg.max_tokens)
            if not (ids > 1).any():  # only padding and unknown words
                raise PolicyError(f"instruction {instruction!r} has no word this policy was trained "
                                  f"on (it knows: {', '.join(self.meta['instructions'])})")
            t = self._tokens[instruction] = self._torch.from_numpy(ids[None])
        return t

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        torch = self._torch
        from signvla.sim.lerobot import libero_state

        try:
            state = libero_state(obs)
        except KeyError as exc:
            raise PolicyError(f"local VLA needs observation key {exc}") from None
        agent = obs_image(obs, AGENT_KEY, self.cfg.image_size)
        wrist = obs_image(obs, WRIST_KEY, self.cfg.image_size) if self.cfg.use_wrist else None
        with torch.inference_mode():
            out = self.model(torch.from_numpy(agent[None]), torch.from_numpy(state[None]),
                             self._text(instruction),
                             torch.from_numpy(wrist[None]) if wrist is not None else None)
        chunk = out[0].numpy().astype(np.float32)
        # the expert's gripper is binary (+-1); a regressed 0.7 would close it only partway
        chunk[:, 6] = np.where(chunk[:, 6] >= 0.0, 1.0, -1.0)
        return chunk


# -- CLI: signvla train-policy -----------------------------------------------------------------
def add_train_policy_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, action="append",
                   help="LeRobot demo folder (signvla sim collect); repeat for several")
    p.add_argument("--out", required=True, help="checkpoint folder (created, or resumed)")
    p.add_argument("--preset", default="small", help=f"one of: {', '.join(PRESETS)} (default small)")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--batch-size", type=int, default=None, help="override the preset's batch size")
    p.add_argument("--lr", type=float, default=None, help="override the preset's learning rate")
    p.add_argument("--seed", type=int, default=None, help="override the preset's seed")
    p.add_argument("--ema-decay", type=float, default=None,
                   help="override the preset's weight moving average (0 = off, e.g. 0.999)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default 1)")
    p.add_argument("--gripper-dropout", type=float, default=None,
                   help="override: probability of hiding the gripper opening from a training frame")
    p.add_argument("--gripper-switch-weight", type=float, default=None,
                   help="override: loss weight of the gripper on chunks where the expert grasps/releases")
    p.add_argument("--max-episodes", type=int, default=None,
                   help="use only the first N episodes of each folder (quick runs)")
    p.add_argument("--match-expert-yaw", action="store_true",
                   help="leave out box grasps that turn outside the scripted expert's yaw window "
                        "(demos recorded before 2026-12-13 turn the other way on some layouts)")
    p.add_argument("--init", default=None,
                   help="start from this checkpoint's weights (fine-tuning, e.g. after a DAgger round)")


def cmd_train_policy(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.console import info
    from signvla.policy.scripted import ExpertConfig
    from signvla.sim.cli import _bar

    try:
        cfg = get_preset(args.preset)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    over = {k: getattr(args, k) for k in ("epochs", "batch_size", "lr", "seed", "threads", "ema_decay",
                                          "gripper_dropout", "gripper_switch_weight")
            if getattr(args, k) is not None}
    try:
        cfg = replace(cfg, **over)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    t0 = time.perf_counter()
    data = load_demos(args.data, cfg.image_size, cfg.use_wrist, progress=_bar("reading demos", args.quiet),
                      max_episodes=args.max_episodes, grasp_rotation=cfg.aux_rotation,
                      expert_yaw_window=ExpertConfig().yaw_window if args.match_expert_yaw else None)
    info(f"{data.episodes} demo episodes, {len(data)} frames, {len(data.instructions)} instructions "
         f"(synthetic expert demos); training preset {args.preset!r} for {cfg.epochs} epochs")
    if args.match_expert_yaw:
        info(f"left out {data.dropped} episodes that grasp a box outside the expert's yaw window")
    if data.grasp_rotation is not None:
        known = float(np.mean(~np.isnan(data.grasp_rotation[:, 0])))
        info(f"grasp-rotation targets known on {known:.1%} of the frames (the rest follow an "
             "expert retry that chose another grasp, and are left out of that loss)")
    res = train(data, args.out, cfg, sources=args.data, progress=_bar("training", args.quiet),
                init=args.init)
    res["total_wall_s"] = round(time.perf_counter() - t0, 2)
    last = res["history"][-1]["loss"] if res.get("history") else None
    info(f"checkpoint {args.out}: step {res['step']}/{res['total_steps']}, last epoch loss {last}, "
         f"training wall time {res['wall_s']:.1f} s")
    return res
def _main(argv: Sequence[str] | None = None) -> None:
    """``python -m signvla.policy.local_vla collect --out DIR [--first 10 --last 49]``."""
    from signvla.console import info, to_json
    from signvla.sim.cli import _bar

    p = argparse.ArgumentParser(prog="python -m signvla.policy.local_vla")
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="expert demos from init states FIRST..LAST (held out from eval)")
    c.add_argument("--out", required=True)
    c.add_argument("--suite", default="object")
    c.add_argument("--first", type=int, default=10, help="first init state (eval uses 0..episodes-1)")
    c.add_argument("--last", type=int, default=49,
                   help="last init state (inclusive); past 49 (the stored states) further layouts "
                        "are drawn from the same seed, for training data only")
    c.add_argument("--tasks", default=None, help="comma-separated task ids (default all)")
    c.add_argument("--image-size", type=int, default=64)
    c.add_argument("--workers", type=int, default=1)
    c.add_argument("--noise", type=float, default=0.0,
                   help="DART: std of Gaussian noise on the executed position actions (labels stay "
                        "clean); 0.3 keeps the expert at 16/16 successes on a sample")
    c.add_argument("--learner", default=None,
                   help="DAgger round: this local VLA checkpoint drives, the expert labels")
    c.add_argument("--beta", type=float, default=0.0,
                   help="DAgger: probability that the expert's own action runs at a step")
    c.add_argument("--replan-steps", type=int, default=None,
                   help="DAgger: learner actions executed per chunk (default: the checkpoint's advice)")
    a = p.parse_args(argv)
    tasks = [int(t) for t in a.tasks.split(",")] if a.tasks else None
    res = collect_demos(a.out, a.suite, range(a.first, a.last + 1), tasks, a.image_size, a.workers,
                        progress=_bar("demos", False), noise=a.noise, learner=a.learner, beta=a.beta,
                        replan_steps=a.replan_steps)
    info(to_json(res))


if __name__ == "__main__":
    _main()
