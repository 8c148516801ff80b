"""Policy names -> the policy stage's own policies.

Plain names come from :data:`POLICIES`; ``SCHEME://...`` / ``SCHEME:...`` names from
:data:`SCHEMES` (``gr00t://HOST:PORT``, ``openpi://HOST:PORT``, ``openvla://HOST:PORT``,
``local:PATH``). The scripted expert reads privileged simulator state, so it belongs to the
simulator stage; :mod:`signvla.rollout.policies` joins both into the one registry every
command's ``--policy NAME`` uses.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from signvla.policy.base import Policy


def _echo(name: str, **kw: Any) -> Policy:
    from signvla.policy.echo import EchoPolicy

    return EchoPolicy(**kw)


def _remote(name: str, **kw: Any) -> Policy:
    from signvla.policy.remote import parse_address

    addr = parse_address(name, kw.pop("remote_config", None))
    if kw:
        raise TypeError(f"unexpected options for {addr.scheme}: {', '.join(kw)}")
    if addr.scheme == "gr00t":
        from signvla.policy.gr00t import Gr00tClient

        return Gr00tClient(addr.host, addr.port, addr.config)
    if addr.scheme == "openpi":
        from signvla.policy.openpi import OpenpiClient

        return OpenpiClient(addr.host, addr.port, addr.config)
    from signvla.policy.openvla import OpenvlaClient

    return OpenvlaClient(addr.host, addr.port, addr.config)


def _local(name: str, **kw: Any) -> Policy:
    """``local:PATH`` (or ``local://PATH``): a checkpoint folder of the local VLA; plain
    ``local``: the one shipped in the package (:mod:`signvla.policy.local_vla.embedded`)."""
    from signvla.policy.local_vla import LocalVLAPolicy

    if name == "local":
        from signvla.policy.local_vla.embedded import embedded_path

        return LocalVLAPolicy(embedded_path(name), name=name, **kw)
    path = name.split(":", 1)[1]
    path = path[2:] if path.startswith("//") else path
    if not path:
        raise KeyError(f"policy {name!r} names no checkpoint; use local:PATH")
    return LocalVLAPolicy(path, **kw)


# name -> factory(name, **options)
POLICIES: dict[str, Callable[..., Policy]] = {
    "echo": _echo,  # diagnostic: reflects its observation (wiring checks), not a controller
    "local": _local,  # the local VLA shipped in the package (LIBERO-Object-trained; see its header)
}
# scheme (before "://" or ":") -> factory(full name, **options)
SCHEMES: dict[str, Callable[..., Policy]] = {
    "gr00t": _remote,
    "openpi": _remote,
    "openvla": _remote,
    "local": _local,  # local:PATH, the small local VLA (signvla.policy.local_vla)
}


def policy_names() -> list[str]:
    return [*POLICIES, *(f"{s}://HOST:PORT" if s in ("gr00t", "openpi", "openvla") else f"{s}:PATH"
                         for s in SCHEMES)]


def make_policy(name: str, **options: Any) -> Policy:
    """The policy-stage policy called ``name``; a bad name's error lists the choices (commands
    use :func:`signvla.rollout.policies.make_policy`, which also knows ``scripted``)."""
    if name in POLICIES:
        return POLICIES[name](name, **options)
    scheme = name.split(":", 1)[0].lower() if ":" in name else None
    if scheme in SCHEMES:
        return SCHEMES[scheme](name, **options)
    raise KeyError(f"unknown policy {name!r}; choose one of: {', '.join(policy_names())}")
