"""The Policy seam: observation + instruction -> action chunk, in LIBERO's action convention.

An action is 7 floats in [-1, 1]: delta position (3), delta axis-angle rotation (3), gripper
(-1 open, +1 close). A policy returns a chunk of H such actions; wrappers (an action-chunk
broker, a recorder) add behaviour around any policy, local or remote.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from signvla.errors import SignVLAError

ACTION_DIM = 7
# LIBERO's no-op / wait action: no motion, gripper open. Also the safe hold on policy failure.
NOOP_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)

Observation = dict[str, Any]  # LIBERO keys: agentview_image, robot0_eef_pos, ...


@dataclass(frozen=True)
class PolicyMetadata:
    """What a policy is and what it needs."""

    name: str  # e.g. "scripted", "local:/path/ckpt.pt", "gr00t://127.0.0.1:5555"
    action_horizon: int = 1  # H of the chunks it returns
    needs_images: bool = True  # False lets environments skip rendering (fast scripted runs)
    privileged_keys: tuple[str, ...] = ()  # simulator state keys it needs (scripted experts)
    extra: dict[str, Any] = field(default_factory=dict)  # anything protocol-specific

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "action_horizon": self.action_horizon,
                "needs_images": self.needs_images, "privileged_keys": list(self.privileged_keys),
                "extra": self.extra}


class PolicyError(SignVLAError, RuntimeError):
    """A policy could not produce an action (server dead, timeout, bad reply). Callers hold the
    robot still (:data:`NOOP_ACTION`) and report it; a command that cannot go on without the
    policy stops with the message (no traceback). Still a ``RuntimeError``, for callers that
    caught it as one before it joined the :class:`~signvla.errors.SignVLAError` hierarchy."""


@runtime_checkable
class Policy(Protocol):
    """Observation + instruction -> (H, 7) float32 action chunk."""

    @property
    def metadata(self) -> PolicyMetadata: ...

    def reset(self) -> None:
        """Start of an episode (clears any internal state, e.g. a queued chunk)."""
        ...

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        """An (H, 7) float32 chunk; raises :class:`PolicyError` on failure."""
        ...


def check_chunk(chunk: np.ndarray, source: str = "policy") -> np.ndarray:
    """Validate and normalise a policy's output to an (H, 7) float32 chunk in [-1, 1]."""
    a = np.asarray(chunk, dtype=np.float32)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or a.shape[0] < 1:
        raise PolicyError(f"{source} returned actions of shape {a.shape}, expected (H, 7)")
    if not np.isfinite(a).all():
        raise PolicyError(f"{source} returned NaN/inf actions")
    return np.clip(a, -1.0, 1.0)
