"""The Environment seam: LIBERO-keyed observations, 7-dim OSC_POSE actions, task success.

Implementations: the embedded robosuite tabletop suites (``signvla.sim``) and the real LIBERO
adapter when the ``libero`` package and its assets are installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

CONTROL_HZ = 20
CAMERAS = ("agentview", "robot0_eye_in_hand")  # LIBERO's two cameras (robosuite names)
RENDER_QUALITIES = ("fast", "full")  # camera render settings (SimConfig / LiberoConfig)
NUM_WAIT_STEPS = 10  # LIBERO's evaluation starts with 10 no-op steps while objects settle
# Max steps per suite as LIBERO's and openpi's evaluation scripts use them (GR00T's own scripts
# use goal 600, long 1000). The project's tabletop suites take their LIBERO namesake's budget.
MAX_STEPS = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520,
             "libero_90": 400, "spatial": 220, "object": 280, "goal": 300}



def check_camera_config(cfg: Any) -> None:
    """The checks both simulators' configs share (``SimConfig``, ``LiberoConfig``): image size,
    camera names, control rate, render quality (None: the simulator's default); each error
    names the config, the field and the bad value."""
    name = type(cfg).__name__
    if not 16 <= int(cfg.image_size) <= 1024:
        raise ValueError(f"{name}.image_size must be in 16..1024, got {cfg.image_size!r}")
    bad = [c for c in cfg.cameras if c not in CAMERAS]
    if bad:
        raise ValueError(f"unknown camera(s) {bad}; choose from: {', '.join(CAMERAS)}")
    if cfg.control_freq <= 0:
        raise ValueError(f"{name}.control_freq must be positive, got {cfg.control_freq!r}")
    if cfg.render_quality is not None and cfg.render_quality not in RENDER_QUALITIES:
        raise ValueError(f"unknown render_quality {cfg.render_quality!r}; choose one of: "
                         f"{', '.join(RENDER_QUALITIES)}")

@dataclass(frozen=True)
class TaskSpec:
    """One task of a suite."""

    suite: str  # suite name, e.g. "object"
    task_id: int  # index within the suite
    name: str  # short id, e.g. "pick_butter_place_basket"
    instruction: str  # the exact language instruction (LIBERO's own string where one exists)
    objects: tuple[str, ...] = ()  # object names on the table (language-stage names)
    num_init_states: int = 50  # fixed initial states available, like LIBERO's init files

    def to_dict(self) -> dict[str, Any]:
        return {"suite": self.suite, "task_id": self.task_id, "name": self.name,
                "instruction": self.instruction, "objects": list(self.objects),
                "num_init_states": self.num_init_states}


@runtime_checkable
class Environment(Protocol):
    """A manipulation environment following LIBERO's conventions."""

    @property
    def task(self) -> TaskSpec: ...

    def reset(self, init_state: int = 0) -> dict[str, Any]:
        """Reset to fixed initial state ``init_state``; returns the observation."""
        ...

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, dict[str, Any]]:
        """Apply one (7,) action at 20 Hz; returns (obs, reward, done, info with 'success')."""
        ...

    def success(self) -> bool: ...

    def close(self) -> None: ...
