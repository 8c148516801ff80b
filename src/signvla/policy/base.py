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


def hold_action(gripper: float = -1.0) -> np.ndarray:
    """No motion, the gripper as it was commanded last: what a failure holds. LIBERO's no-op
    opens the gripper (-1), which is right while waiting at the start of an episode and wrong
    mid-grasp: holding still must not drop what the robot holds."""
    a = np.zeros(7, np.float32)
    a[6] = np.float32(np.clip(gripper, -1.0, 1.0))
    return a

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


#: a chunk longer than this is not a chunk (the servers cap theirs at 1024 as well)
MAX_CHUNK = 1024
#: normalised actions live in [-1, 1]; a policy may overshoot a little (clipped), but values
#: beyond this are not actions at all (an unnormalised output, garbage) and move nothing
MAX_ABS_ACTION = 10.0

# what a reply that decodes but is not actions raises while it is turned into a chunk
MALFORMED = (ValueError, TypeError, IndexError, KeyError, AttributeError)


def check_chunk(chunk: np.ndarray, source: str = "policy") -> np.ndarray:
    """Validate and normalise a policy's output to an (H, 7) float32 chunk in [-1, 1]."""
    try:
        a = np.asarray(chunk, dtype=np.float32)
    except MALFORMED as exc:  # strings, ragged lists, dicts
        raise PolicyError(f"{source} returned actions that are not an array of numbers "
                          f"({type(exc).__name__}: {exc})") from None
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or a.shape[0] < 1:
        raise PolicyError(f"{source} returned actions of shape {a.shape}, expected (H, 7)")
    if a.shape[0] > MAX_CHUNK:
        raise PolicyError(f"{source} returned a chunk of {a.shape[0]} actions; at most "
                          f"{MAX_CHUNK} are taken")
    if not np.isfinite(a).all():
        raise PolicyError(f"{source} returned NaN/inf actions")
    if np.abs(a).max() > MAX_ABS_ACTION:
        raise PolicyError(f"{source} returned actions up to {float(np.abs(a).max()):.3g}, far "
                          f"outside the normalised [-1, 1]; not executed")
    return np.clip(a, -1.0, 1.0)
