"""Fixed initial states per task, like LIBERO's ``.pruned_init`` files.

State ``k`` of a task is: the deterministic layout :func:`signvla.sim.layout.sample_layout`
draws from ``(seed, suite, task, k)``, settled for ``SETTLE_STEPS`` no-op control steps, then
saved as the flat MuJoCo state (time, qpos, qvel). They are stored as data in
``src/signvla/assets/sim/init_states_<suite>.npz`` (arrays ``task_<id>``, plus ``seed`` and
``layout_version``) so every evaluation starts from the same states; ``generate`` rebuilds them
bit-for-bit from the seed on the same MuJoCo build.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from signvla.errors import SignVLAError
from signvla.sim.layout import DEFAULT_SEED, LayoutConfig, sample_layout, state_rng
from signvla.sim.suites import SUITES, get_sim_task

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "sim"
LAYOUT_VERSION = 1  # bump when objects or the layout change: stored states become stale
SETTLE_STEPS = 10  # no-op control steps after placement, before the state is stored
NUM_INIT_STATES = 50  # per task, like LIBERO


def init_states_path(suite: str, directory: Path | None = None) -> Path:
    return Path(directory or ASSET_DIR) / f"init_states_{suite}.npz"


def generate_task_states(suite: str, task_id: int, n: int = NUM_INIT_STATES, seed: int = DEFAULT_SEED,
                         layout: LayoutConfig = LayoutConfig(), env=None, start: int = 0) -> np.ndarray:
    """(n, 1 + nq + nv) settled states k = start .. start + n - 1 of one task; deterministic in
    (seed, suite, task, k)."""
    if n < 0 or start < 0:
        raise ValueError(f"generate_task_states needs n >= 0 and start >= 0, got n={n!r}, start={start!r}")
    from signvla.policy.base import NOOP_ACTION
    from signvla.sim.tabletop import SimConfig, TabletopEnv

    task = get_sim_task(suite, task_id)
    suite_index = list(SUITES).index(suite)
    own = env is None
    if own:
        env = TabletopEnv(suite, task_id, SimConfig(render=False, privileged=False),
                          init_states=np.zeros((1, 1)))
    try:
        states = []
        for k in range(start, start + n):
            placement = sample_layout(task, state_rng(seed, suite_index, task_id, k), layout)
            env._env.reset()
            env.place_objects(placement)
            for _ in range(SETTLE_STEPS):
                env._env.step(NOOP_ACTION.astype(np.float64))
            s = env.flat_state()
            s[0] = 0.0  # time restarts at zero
            states.append(s)
        return np.stack(states) if states else np.zeros((0, len(env.flat_state())))
    finally:
        if own:
            env.close()


def generate_suite(suite: str, n: int = NUM_INIT_STATES, seed: int = DEFAULT_SEED,
                   directory: Path | None = None, progress=None) -> Path:
    """Generate and atomically write ``init_states_<suite>.npz``; returns its path."""
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; choose one of: {', '.join(SUITES)}")
    arrays: dict[str, np.ndarray] = {}
    ids = range(len(SUITES[suite]))
    for tid in progress(ids) if progress else ids:
        arrays[f"task_{tid}"] = generate_task_states(suite, tid, n, seed, LayoutConfig())
    arrays["seed"] = np.array(seed)
    arrays["layout_version"] = np.array(LAYOUT_VERSION)
    path = init_states_path(suite, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.chmod(tmp, 0o644)  # package data: readable by everyone
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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


class LayoutStates(Sequence):
    """States 0 .. n-1 of a task: the stored ones, then layouts k >= the stored count drawn the
    same way from the same seed, generated when first asked for (``generate_task_states(start=k)``)
    and kept. Evaluation uses only the stored states; the extra layouts are for training data (a
    learned policy that sees a few dozen layouts per task memorises them instead of perceiving
    the scene). Pass one as a ``TabletopEnv``'s ``init_states`` and set :attr:`env` to that
    environment so the layouts are generated in it, without building a second one."""

    def __init__(self, suite: str, task_id: int, n: int, directory: Path | None = None) -> None:
        self.suite, self.task_id = suite, int(task_id)
        self._stored = load_init_states(suite, task_id, directory)
        with np.load(init_states_path(suite, directory), allow_pickle=False) as z:
            self.seed = int(z["seed"]) if "seed" in z else DEFAULT_SEED
        if n < 1:
            raise ValueError(f"LayoutStates needs n >= 1, got {n!r}")
        self._n = max(int(n), len(self._stored))
        self._extra: dict[int, np.ndarray] = {}
        self.env = None  # the TabletopEnv to generate layouts in (None: a temporary one)

    @property
    def num_stored(self) -> int:
        return len(self._stored)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, k):  # type: ignore[override]
        k = int(k)
        if not 0 <= k < self._n:
            raise IndexError(f"layout {k} out of range 0..{self._n - 1}")
        if k < len(self._stored):
            return self._stored[k]
        if k not in self._extra:
            self._extra[k] = generate_task_states(self.suite, self.task_id, 1, self.seed, LayoutConfig(),
                                                  env=self.env, start=k)[0]
        return self._extra[k]
