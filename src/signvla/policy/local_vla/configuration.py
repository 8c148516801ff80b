"""The local VLA's configuration: architecture and training settings, and named presets.

Stored as JSON in every checkpoint (never pickled), so a checkpoint says exactly what it is.
Why each preset exists, and what it measured, is in docs/local_vla.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from signvla.errors import InputError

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


@dataclass(frozen=True)
class LocalVLAConfig:
    """Architecture and training of the local VLA (stored as JSON in the checkpoint)."""

    image_size: int = 64  # square input size; demos/observations are resized to it
    use_wrist: bool = False  # also read the wrist camera (costs one more render per step)
    horizon: int = 8  # H: actions predicted per chunk
    replan_steps: int = 8  # actions executed per chunk before re-querying (ChunkBroker); the
    #   whole chunk, so a grasp the chunk schedules is not deferred to the next one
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
    threads: int = 1  # torch CPU threads (speed only; not part of the training fingerprint)
    aux_weight: float = 0.0  # weight of the auxiliary loss: predict where the task's object and
    #   its goal are relative to the gripper (demos' observation.environment_state); 0 = off
    aux_rotation: bool = False  # the auxiliary head also predicts the rotation (axis-angle, rad)
    #   from the gripper to the expert's grasp orientation, which the images show and the state
    #   does not (needs demos that name their suite, task and init state)
    ema_decay: float = 0.0  # the policy's weights are this exponential moving average of the
    #   trained ones (0 = off; 0.999 ~ the last 1000 steps): steadier in closed loop
    gripper_dropout: float = 0.0  # probability that a training frame's gripper-opening inputs
    #   (state dims 6, 7) are replaced by their mean, so the decision to close is read from the
    #   images rather than copied from the opening; 1 = never read it, at inference too
    gripper_switch_weight: float = 1.0  # training only: loss weight of the gripper dimension on
    #   chunks in which the expert's gripper command switches (the few frames that decide when
    #   to grasp and release)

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
