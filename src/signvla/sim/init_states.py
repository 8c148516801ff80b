"""Fixed initial states per task, like LIBERO's ``.pruned_init`` files.

State ``k`` of a task is: the deterministic layout :func:`signvla.sim.layout.sample_layout`
draws from ``(seed, suite, task, k)``, settled for ``SETTLE_STEPS`` no-op control steps, then
saved as the flat MuJoCo state (time, qpos, qvel). They are stored as data in
``src/signvla/assets/sim/init_states_<suite>.npz`` (arrays ``task_<id>``, plus ``seed`` and
``layout_version``) so every evaluation starts from the same states; ``generate`` rebuilds them
bit-for-bit from the seed on the same MuJoCo build (:mod:`signvla.sim.layout_states`, which
builds environments; this module only reads files, so environments can load their states).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from signvla.errors import SignVLAError

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "sim"
LAYOUT_VERSION = 1  # bump when objects or the layout change: stored states become stale
SETTLE_STEPS = 10  # no-op control steps after placement, before the state is stored
NUM_INIT_STATES = 50  # per task, like LIBERO


def init_states_path(suite: str, directory: Path | None = None) -> Path:
    return Path(directory or ASSET_DIR) / f"init_states_{suite}.npz"


def load_init_states(suite: str, task_id: int, directory: Path | None = None) -> np.ndarray:
    """The stored init states of one task; a clear message when missing or stale."""
    path = init_states_path(suite, directory)
    if not path.exists():
        raise SignVLAError(f"no init states for suite {suite!r} at {path}; generate them with "
                           f"'signvla sim init-states --suite {suite}'")
    with np.load(path, allow_pickle=False) as z:
        version = int(z["layout_version"]) if "layout_version" in z else -1
        if version != LAYOUT_VERSION:
            raise SignVLAError(f"{path} has layout version {version}, this code needs "
                               f"{LAYOUT_VERSION}; regenerate with 'signvla sim init-states --suite {suite}'")
        key = f"task_{int(task_id)}"
        if key not in z:
            raise SignVLAError(f"{path} has no states for task {task_id} of suite {suite!r}")
        return np.array(z[key], dtype=np.float64)
