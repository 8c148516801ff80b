"""Every policy name a command takes: the policy stage's registry plus the simulator's expert.

``scripted`` reads privileged simulator state (object poses), so it lives in the simulator
stage (:class:`signvla.sim.scripted.ScriptedExpert`: the tabletop expert or the real-LIBERO one,
picked from the observation); the remote clients and the local VLA live in the policy stage. This
layer, above both, is where one ``--policy NAME`` can mean either.
"""

from __future__ import annotations

from typing import Any

from signvla.errors import InputError
from signvla.policy import registry
from signvla.policy.base import Policy

SIM_POLICIES = ("scripted",)  # names served by the simulator stage


def policy_names() -> list[str]:
    """The names and name patterns ``--policy`` accepts, for help texts and errors."""
    return [*SIM_POLICIES, *registry.policy_names()]


def policy_help() -> str:
    """The ``--policy`` help of every command: the names, and where each is described."""
    return ("policy name: " + ", ".join(policy_names())
            + " (docs/policies.md; echo is a wiring diagnostic that reflects its observation, "
              "not a controller)")


def _known(name: str) -> bool:
    scheme = name.split(":", 1)[0].lower() if ":" in name else None
    return name in SIM_POLICIES or name in registry.POLICIES or scheme in registry.SCHEMES


def check_policy_name(name: str) -> None:
    """Fail before any episode runs when no registry knows ``name``."""
    if not _known(name):
        raise InputError(f"unknown policy {name!r}; choose one of: {', '.join(policy_names())}")


def make_policy(name: str, **options: Any) -> Policy:
    """The policy called ``name``; a bad name's error lists the choices."""
    if not _known(name):
        raise KeyError(f"unknown policy {name!r}; choose one of: {', '.join(policy_names())}")
    if name == "scripted":
        from signvla.sim.scripted import ScriptedExpert

        return ScriptedExpert(**options)
    return registry.make_policy(name, **options)
