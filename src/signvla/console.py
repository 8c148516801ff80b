"""Human output goes to stderr; stdout is reserved for the one JSON object of ``--json``.

Every command that produces results returns a dict; :func:`emit` prints it as JSON when the
user asked for ``--json``. Progress bars (tqdm) write to stderr and hide themselves when
stderr is not a terminal or when ``SIGNVLA_NO_PROGRESS=1``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

_quiet = False


def set_quiet(quiet: bool) -> None:
    global _quiet
    _quiet = quiet


def info(*parts: Any) -> None:
    """A line for the person at the terminal (stderr)."""
    if not _quiet:
        print(*parts, file=sys.stderr, flush=True)


def warn(*parts: Any) -> None:
    print("warning:", *parts, file=sys.stderr, flush=True)


def _bars_disabled(quiet: bool = False) -> bool | None:
    """tqdm's ``disable``: True when quiet or SIGNVLA_NO_PROGRESS=1, else None, which makes
    tqdm hide the bar itself when stderr is not a terminal (a log file, a pipe), as the module
    docstring promises; a bar's carriage returns would only litter such a log."""
    off = quiet or _quiet or os.environ.get("SIGNVLA_NO_PROGRESS") == "1"
    return True if off else None


def progress(it: Iterable[T], total: int | None = None, desc: str = "", **kw: Any) -> Iterator[T]:
    """A tqdm progress bar on stderr, off when quiet, or when SIGNVLA_NO_PROGRESS=1."""
    from tqdm.auto import tqdm

    return iter(tqdm(it, total=total, desc=desc, file=sys.stderr, disable=_bars_disabled(),
                     dynamic_ncols=True, leave=False, **kw))


def progress_bar(total: int | None, desc: str = "", quiet: bool = False, **kw: Any):
    """A manually updated tqdm bar on stderr (``bar.update(n)``, ``bar.close()``), for work that
    finishes out of order (worker pools); off when quiet or when SIGNVLA_NO_PROGRESS=1."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, disable=_bars_disabled(quiet),
                dynamic_ncols=True, leave=False, **kw)


def bar_factory(desc: str, quiet: bool = False):
    """``make(total) -> bar``: what long jobs take as their ``progress`` argument, so the caller
    decides whether and how progress is shown while the job decides the total."""
    def make(total: int):
        return progress_bar(total, desc=desc, quiet=quiet)

    return make


def _default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _lenient(o: Any) -> Any:
    try:
        return _default(o)
    except TypeError:
        return str(o)


def to_json(obj: Any, lenient: bool = False, **kw: Any) -> str:
    """JSON with numpy values, ``to_dict()`` objects and paths; ``lenient`` writes anything else
    as its ``str`` instead of raising (for status messages that must never fail)."""
    return json.dumps(obj, default=_lenient if lenient else _default, **kw)


def emit(result: dict[str, Any]) -> None:
    """Print the command's result as one JSON object on stdout."""
    sys.stdout.write(to_json(result) + "\n")
    sys.stdout.flush()
