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


def policy_suites(name: str) -> tuple[str, ...] | None:
    """The suites a policy is known to act in, or None where any suite may be asked of it
    (the scripted expert, remote servers, ``local:PATH`` checkpoints: their user picks). The
    shipped ``local`` reads its header (a small JSON file; no weights are loaded)."""
    if name != "local":
        return None
    from signvla.policy.local_vla.embedded import embedded_path, shipped_header
    from signvla.policy.local_vla.modeling import read_meta

    head = shipped_header(read_meta(embedded_path(name)))
    return (str(head["suite"]),) if head else None


def check_policy_suite(name: str, suite: str) -> None:
    """Fail before any episode runs when ``name`` was trained for other suites than ``suite``."""
    suites = policy_suites(name)
    if suites is not None and suite not in suites:
        raise InputError(f"policy {name!r} was trained on the {' / '.join(suites)} suite only, "
                         f"got --suite {suite!r}; use --suite {suites[0]} or another --policy "
                         f"(e.g. scripted)")


def make_policy(name: str, **options: Any) -> Policy:
    """The policy called ``name``; a bad name's error lists the choices."""
    if not _known(name):
        raise KeyError(f"unknown policy {name!r}; choose one of: {', '.join(policy_names())}")
    if name == "scripted":
        from signvla.sim.scripted import ScriptedExpert

        return ScriptedExpert(**options)
    return registry.make_policy(name, **options)
