"""Real LIBERO (``rpent-libero`` + the LIBERO asset wheels): import with fixes, the adapter.

``compat`` imports LIBERO (config inside the venv, the robosuite-1.5 shims, asset checks);
``adapter`` puts its suites behind :class:`signvla.sim.base.Environment`; ``install`` is the
post-pip set-up step the bootstrap runs. Nothing here imports ``libero`` until it is used.
"""

from signvla.sim.libero.adapter import (
    CAMERAS,
    LIBERO_MAX_STEPS,
    LIBERO_SUITES,
    LiberoConfig,
    LiberoEnv,
    libero_task_specs,
    load_init_states,
    make_libero_env,
)
from signvla.sim.libero.compat import INSTALL_HELP, import_libero, libero_available

__all__ = ["CAMERAS", "INSTALL_HELP", "LIBERO_MAX_STEPS", "LIBERO_SUITES", "LiberoConfig",
           "LiberoEnv", "import_libero", "libero_available", "libero_task_specs",
           "load_init_states", "make_libero_env"]
