"""Generating init states and further training layouts: this part builds environments.

:mod:`signvla.sim.init_states` reads the stored states (environments need that); generating
them needs an environment, so it lives here, above both.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from signvla.errors import InputError
from signvla.files import atomic_path
from signvla.policy.base import NOOP_ACTION
from signvla.sim.init_states import (
    LAYOUT_VERSION,
    NUM_INIT_STATES,
    SETTLE_STEPS,
    init_states_path,
    load_init_states,
)
from signvla.sim.layout import DEFAULT_SEED, LayoutConfig, sample_layout, state_rng
from signvla.sim.suites import SUITES, get_sim_task
from signvla.sim.tabletop import SimConfig, TabletopEnv


def generate_task_states(suite: str, task_id: int, n: int = NUM_INIT_STATES, seed: int = DEFAULT_SEED,
                         layout: LayoutConfig = LayoutConfig(), env=None, start: int = 0) -> np.ndarray:
    """(n, 1 + nq + nv) settled states k = start .. start + n - 1 of one task; deterministic in
    (seed, suite, task, k)."""
    if n < 0 or start < 0:
        raise ValueError(f"generate_task_states needs n >= 0 and start >= 0, got n={n!r}, start={start!r}")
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
    with atomic_path(path, mode=0o644) as tmp:  # package data: readable by everyone
        np.savez_compressed(tmp, **arrays)
    return path


class _StoredThenDrawn(Sequence):
    """States 0 .. n-1 of a task: the stored ones first, then layouts drawn on demand by
    :meth:`_draw` (in :attr:`env`) the first time they are asked for, and kept."""

    def __init__(self, stored: np.ndarray, n: int) -> None:
        if n < 1:
            raise ValueError(f"{type(self).__name__} needs n >= 1, got {n!r}")
        self._stored = stored
        self._n = max(int(n), len(self._stored))
        self._extra: dict[int, np.ndarray] = {}
        self.env = None  # the environment layouts are drawn in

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
            self._extra[k] = self._draw(k)
        return self._extra[k]

    def _draw(self, k: int) -> np.ndarray:
        raise NotImplementedError


class LayoutStates(_StoredThenDrawn):
    """States 0 .. n-1 of a task: the stored ones, then layouts k >= the stored count drawn the
    same way from the same seed, generated when first asked for (``generate_task_states(start=k)``)
    and kept. Evaluation uses only the stored states; the extra layouts are for training data (a
    learned policy that sees a few dozen layouts per task memorises them instead of perceiving
    the scene). Pass one as a ``TabletopEnv``'s ``init_states`` and set :attr:`env` to that
    environment so the layouts are generated in it, without building a second one."""

    def __init__(self, suite: str, task_id: int, n: int, directory: Path | None = None) -> None:
        self.suite, self.task_id = suite, int(task_id)
        stored = load_init_states(suite, task_id, directory)
        with np.load(init_states_path(suite, directory), allow_pickle=False) as z:
            self.seed = int(z["seed"]) if "seed" in z else DEFAULT_SEED
        super().__init__(stored, n)  # env: the TabletopEnv to generate in (None: a temporary one)

    def _draw(self, k: int) -> np.ndarray:
        return generate_task_states(self.suite, self.task_id, 1, self.seed, LayoutConfig(),
                                    env=self.env, start=k)[0]


LIBERO_LAYOUT_SEED = 17  # root of the seeds of sampled real-LIBERO layouts k >= 50


def libero_layout_seed(suite: str, task_id: int, k: int) -> int:
    """The seed of sampled layout ``k`` of a real LIBERO task: a function of (suite, task, k)
    only, so resumed collections and every worker draw the same layout."""
    from signvla.sim.libero import LIBERO_SUITES

    if suite not in LIBERO_SUITES:
        raise InputError(f"unknown LIBERO suite {suite!r}; choose one of: {', '.join(LIBERO_SUITES)}")
    ss = np.random.SeedSequence([LIBERO_LAYOUT_SEED, LIBERO_SUITES.index(suite), int(task_id), int(k)])
    return int(ss.generate_state(1)[0])


class LiberoLayoutStates(_StoredThenDrawn):
    """States 0 .. n-1 of a real LIBERO task: LIBERO's 50 fixed init states (evaluation), then
    layouts k >= 50 from LIBERO's own placement samplers (``env.reset()`` with the seed
    :func:`libero_layout_seed` gives), drawn in :attr:`env` when first asked for and kept.
    Training data only: evaluation never goes past the fixed 50. Pass one as a ``LiberoEnv``'s
    ``init_states`` and set :attr:`env` to that environment; its ``reset(k)`` then also puts
    the fixtures where layout k's draw put them."""

    def __init__(self, suite: str, task_id: int, n: int) -> None:
        from signvla.sim.libero import load_init_states as libero_init_states

        self.suite, self.task_id = suite, int(task_id)
        super().__init__(libero_init_states(suite, self.task_id), n)  # env: the LiberoEnv

    def seed_of(self, k: int) -> int | None:
        """The placement seed of state ``k`` (None for LIBERO's own fixed states)."""
        return None if int(k) < len(self._stored) else libero_layout_seed(self.suite, self.task_id, k)

    def _draw(self, k: int) -> np.ndarray:
        if self.env is None:
            raise RuntimeError("LiberoLayoutStates.env is not set: layouts are drawn in a LiberoEnv")
        return self.env.sampled_reset(self.seed_of(k))


def layout_env(suite: str, task_id: int, top: int, config: SimConfig):
    """An environment whose init states reach ``top``: past the stored ones (50 per task),
    further layouts are drawn on demand (training data only; evaluation always starts from the
    stored states): for the tabletop suites from the same layout seed, for real LIBERO from
    LIBERO's own placement samplers (:class:`LiberoLayoutStates`)."""
    from signvla.sim.envs import make_env

    if top < NUM_INIT_STATES:
        return make_env(suite, task_id, config)
    if suite.startswith("libero_"):
        from signvla.sim.libero import make_libero_env

        lstates = LiberoLayoutStates(suite, task_id, top + 1)
        env = make_libero_env(suite, task_id, config, init_states=lstates)
        lstates.env = env
        return env
    states = LayoutStates(suite, task_id, top + 1)
    env = TabletopEnv(suite, task_id, config, init_states=states)
    states.env = env
    return env
