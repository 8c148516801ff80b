"""Atomic file writes: a reader (or a resumed job) sees the old file or the new one, never half.

Every long job in SignVLA resumes from what it wrote; a file cut off by a crash or Ctrl-C would
poison the resume. So every result file is written to a temporary sibling in the same folder
(same file system, so ``os.replace`` is atomic) and renamed over the target only once complete.
Temporaries keep the target's suffix, because writers such as ``np.savez``, imageio and
matplotlib pick their format from it, and end up with ordinary permissions (``mkstemp`` makes
0600, which surprised users sharing outputs).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, mode: int = 0o666,
                suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on an
    exception it is removed and ``path`` is left as it was.

    The temporary has ``path``'s suffix(es), so ``np.savez(tmp, ...)`` or
    ``imageio.imwrite(tmp, ...)`` write the intended format. ``mode`` (before the umask) is the
    final file's permission. ``suffix`` overrides the temporary's suffix, for a target whose
    name has none (or the wrong one) but whose writer needs it, e.g. ``".npz"`` for
    ``np.savez``, which would otherwise append ``.npz`` to the temporary's name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix is None:
        suffix = "".join(path.suffixes) or ".tmp"
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, mode & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(path)


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON (numpy values, ``to_dict()`` objects and paths allowed) atomically,
    with a trailing newline; returns the path."""
    from signvla.console import to_json

    return atomic_write_text(path, to_json(obj, indent=indent) + "\n")


def check_writable(flag: str, path: str | os.PathLike | None, kind: str = "file") -> None:
    """Refuse, before any work, an output path the job could not write at its end: a file
    flag given an existing folder, a folder flag given an existing file, a path below a file,
    or a place where no file can be created (a read-only or virtual file system). Nothing is
    created: a temporary file is made and removed in the nearest existing folder."""
    from signvla.errors import InputError

    if path is None or os.fspath(path) == "":
        return
    if kind not in ("file", "dir"):
        raise ValueError(f"check_writable kind {kind!r}; choose one of: file, dir")
    p = Path(path)
    shown = os.fspath(path)
    if kind == "file" and p.is_dir():
        raise InputError(f"{flag} is a file: give a file name, got the folder {shown!r}")
    if kind == "dir" and p.exists() and not p.is_dir():
        raise InputError(f"{flag} is a folder: give a folder name, got the file {shown!r}")
    here = p if (kind == "dir" and p.is_dir()) else p.parent
    here = Path(os.path.abspath(here))
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise InputError(f"{flag} {shown!r} cannot be created: {os.fspath(here)!r} is a file")
    try:
        with tempfile.TemporaryFile(dir=here):
            pass
    except OSError as exc:
        raise InputError(f"{flag} {shown!r} cannot be written: {exc.strerror or exc} in "
                         f"{os.fspath(here)!r}") from None


@contextlib.contextmanager
def output_lock(path: str | os.PathLike, flag: str) -> Iterator[None]:
    """Hold an exclusive lock on an output (a folder or a file) for a run: a second run on the
    same output is refused at once, instead of two runs appending to one log or one losing the
    other's episodes. The lock is ``flock`` on a hidden ``.NAME.lock`` beside the output,
    removed at the end, so nothing is created inside it and a killed run leaves no stale
    lock (the kernel drops a dead process's locks)."""
    import fcntl

    from signvla.errors import InputError

    p = Path(os.path.abspath(path))
    p.parent.mkdir(parents=True, exist_ok=True)
    lock = p.with_name(f".{p.name}.lock")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{flag} {os.fspath(path)!r} is in use by another signvla run; "
                             f"wait for it to end, or give another {flag}") from None
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.unlink(lock)
    finally:
        os.close(fd)


# files that say which signvla writer a folder belongs to
OUTPUT_KINDS = {"splits.csv": "a sign data set", "synth.json": "a synthetic data set (signvla synth)",
                "episodes.jsonl": "an evaluation (signvla sim eval)",
                "meta/info.json": "a demo data set (signvla sim collect)",
                "config.json": "a checkpoint or an evaluation"}


def check_output_kind(out: str | os.PathLike | None, flag: str, own: tuple[str, ...]) -> None:
    """Refuse an output folder that holds another writer's output (any marker of
    :data:`OUTPUT_KINDS` but the writer's ``own``): writing into it would replace its files or
    mix new ones into it."""
    from signvla.errors import InputError

    if out is None:
        return
    for marker, what in OUTPUT_KINDS.items():
        if marker not in own and (Path(out) / marker).is_file():
            raise InputError(f"{flag} {os.fspath(out)} holds {what} ({marker}); give it a "
                             f"folder of its own")
