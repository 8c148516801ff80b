"""Worker processes that end with the job: a spawn pool whose workers exit when their parent
is gone, and which a Ctrl-C (or an error) stops at once instead of finishing every queued job
for nobody. What a worker already finished stays: every writer here replaces its file
atomically, so a worker stopped half-way leaves at most a hidden temporary."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any


def die_with_parent(parent: int, interval_s: float = 1.0) -> None:
    """Process-pool initializer: a worker whose parent is gone (killed by a signal, the OOM killer
    or a lost terminal) exits at once instead of finishing its jobs for nobody, holding the CPUs
    a resumed run needs. A watcher thread, not PR_SET_PDEATHSIG: that fires when the *thread*
    that started the worker ends, which a pool run from a worker thread would trip."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval_s)
        os._exit(3)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _init_worker(parent: int, init: Callable[..., Any] | None, args: tuple) -> None:
    die_with_parent(parent)
    if init is not None:
        init(*args)


@contextlib.contextmanager
def process_pool(workers: int, initializer: Callable[..., Any] | None = None,
                 initargs: tuple = ()) -> Iterator[Any]:
    """A ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor` (``initializer`` must be a
    module-level function). Leaving the block normally waits for the jobs; leaving it by an
    exception (KeyboardInterrupt included) cancels the queued ones and stops the running
    workers, then re-raises."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ex = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                             initializer=_init_worker, initargs=(os.getpid(), initializer, initargs))
    try:
        yield ex
    except BaseException:
        procs = list(getattr(ex, "_processes", {}).values())  # CPython's pool keeps them here
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.terminate()
        raise
    ex.shutdown(wait=True)
