"""The local VLA shipped inside the package: ``--policy local`` with no path.

A checkpoint folder is ``model.pt`` + ``config.json`` (+ ``train_state.pt`` for resuming). The
shipped copy keeps only the first two (about 2 MB) and adds a ``shipped`` header to
``config.json``: which world it was trained in (the synthetic tabletop, not real LIBERO, until a
LIBERO-trained one meets its target), the recipe that made it, where its data came from and what
it measured on held-out layouts. Every command that prints or records the policy reads that
header, so a user always sees what the robot is driven by and how well it is known to do.
"""

from __future__ import annotations

import json
import os
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

from signvla.errors import InputError
from signvla.policy.local_vla.configuration import CONFIG_FILE, WEIGHTS_FILE
from signvla.policy.local_vla.modeling import read_meta, resolve_checkpoint

#: the embedded name -> folder under signvla/assets/policies/
EMBEDDED: dict[str, str] = {"local": "local_vla_object"}

#: keys the ``shipped`` header must carry (tests and ``ship`` check them)
HEADER_KEYS = ("name", "world", "suite", "image_size", "cameras", "recipe", "data", "measured")


def embedded_dir() -> Path:
    return Path(str(resources.files("signvla"))) / "assets" / "policies"


def embedded_path(name: str = "local") -> Path:
    """The shipped checkpoint folder called ``name``; a clear error when the package lacks it."""
    if name not in EMBEDDED:
        raise InputError(f"unknown embedded policy {name!r}; choose one of: {', '.join(EMBEDDED)}")
    p = embedded_dir() / EMBEDDED[name]
    if not (p / CONFIG_FILE).is_file() or not (p / WEIGHTS_FILE).is_file():
        raise InputError(f"the embedded local VLA is missing from this install ({p}); "
                         "use local:PATH with a checkpoint from 'signvla train-policy'")
    return p


def shipped_header(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The ``shipped`` header of a checkpoint's meta, or None for a checkpoint nobody shipped."""
    head = meta.get("shipped")
    return dict(head) if isinstance(head, dict) else None


def describe(meta: dict[str, Any]) -> str:
    """One line for reports and videos: what the policy is and what it measured."""
    head = shipped_header(meta)
    if head is None:
        return "local VLA (a checkpoint that carries no measured success)"
    m = head["measured"]
    return (f"learned local VLA '{head['name']}' ({head['world']}; sees the {' + '.join(head['cameras'])} "
            f"camera{'s' if len(head['cameras']) > 1 else ''} at {head['image_size']} px; "
            f"{m['successes']}/{m['episodes']} = {m['success_rate']:.0%} on held-out layouts of "
            f"the {head['suite']} suite)")


def ship(src: str | os.PathLike, header: dict[str, Any], dest: str | os.PathLike | None = None) -> Path:
    """Copy checkpoint ``src`` (weights + config only) to ``dest`` (default: the embedded folder)
    with ``header`` as its ``shipped`` section; refuses a header that leaves a key out."""
    missing = [k for k in HEADER_KEYS if k not in header]
    if missing:
        raise InputError(f"the shipped header lacks {', '.join(missing)} (needs: {', '.join(HEADER_KEYS)})")
    for k in ("successes", "episodes", "success_rate", "per_task", "command"):
        if k not in header["measured"]:
            raise InputError(f"the shipped header's 'measured' lacks {k!r}")
    srcp = resolve_checkpoint(src)
    meta = read_meta(srcp)
    cfg = meta["config"]
    if int(header["image_size"]) != int(cfg["image_size"]):
        raise InputError(f"header image_size {header['image_size']} != the checkpoint's {cfg['image_size']}")
    out = Path(dest) if dest is not None else embedded_dir() / EMBEDDED["local"]
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(srcp / WEIGHTS_FILE, out / WEIGHTS_FILE)
    meta = dict(meta)
    meta["shipped"] = dict(header)
    (out / CONFIG_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return out
