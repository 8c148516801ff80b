"""The registry's ``scripted`` policy: one name for the privileged expert of every world.

The project's tabletop suites and real LIBERO share instructions ("pick up the butter and place
it in the basket") but not scenes, so the observation decides, per episode: a LIBERO observation
(``object-state``, ``<name>_1_to_robot0_eef_pos``) goes to
:class:`signvla.sim.libero.expert.LiberoExpert`, everything else to the tabletop expert
:class:`signvla.sim.expert.ScriptedPolicy` (unchanged). Both read privileged state, never images.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from signvla.policy.base import Observation, PolicyMetadata
from signvla.sim.expert import ExpertConfig, ScriptedPolicy

# real LIBERO's privileged geometry the LIBERO expert reads (signvla.sim.libero.adapter)
LIBERO_PRIVILEGED = ("<object>_bbox?", "<object>_size?", "<object>_qpos?", "<object>_handle?",
                     "<object>_slide_axis?")


class ScriptedExpert:
    """The tabletop or the LIBERO scripted expert, whichever the observation calls for."""

    def __init__(self, config: ExpertConfig = ExpertConfig()) -> None:
        self.config = config
        self.tabletop = ScriptedPolicy(config)
        self._libero: Any = None  # built on the first LIBERO observation (imports LIBERO's plans)
        self.active: Any = self.tabletop

    @property
    def metadata(self) -> PolicyMetadata:
        """The tabletop expert's, plus real LIBERO's geometry keys (optional: a remote client
        forwards them where the environment has them)."""
        meta = self.tabletop.metadata
        return replace(meta, privileged_keys=(*meta.privileged_keys, *LIBERO_PRIVILEGED))

    @property
    def libero(self) -> Any:
        if self._libero is None:
            from signvla.sim.libero.expert import LiberoExpert

            self._libero = LiberoExpert(self.config)
        return self._libero

    def reset(self) -> None:
        self.tabletop.reset()
        if self._libero is not None:
            self._libero.reset()
        self.active = self.tabletop

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        from signvla.sim.libero.expert import is_libero_observation

        self.active = self.libero if is_libero_observation(obs) else self.tabletop
        return self.active.infer(obs, instruction)

    @property
    def phase(self) -> str:
        return self.active.phase

    def debug_state(self) -> dict[str, Any]:
        return self.active.debug_state()
