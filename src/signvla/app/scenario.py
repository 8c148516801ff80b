"""Which sign sequence commands which task: the scenarios of the demo and the e2e evaluation."""

from __future__ import annotations

from signvla.errors import InputError
from signvla.language.grammar import task_glosses

__all__ = ["command_task", "task_glosses"]


def command_task(scene_name: str, glosses: tuple[str, ...] | list[str]) -> int:
    """The task a sign sequence commands in a scene (the demo's scenario); a clear error if none."""
    from signvla.language.grammar import translate

    r = translate(list(glosses), scene_name)
    task_id = getattr(r, "task_id", None)
    if task_id is None:
        why = getattr(r, "reason", None) or f"incomplete: expecting {getattr(r, 'expecting', '?')}"
        raise InputError(f"{' '.join(glosses)!r} is not a command for a task of scene "
                         f"{scene_name!r}: {why}")
    return int(task_id)
