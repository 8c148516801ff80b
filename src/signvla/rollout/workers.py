"""Where episode jobs run: in this process, a local process pool, or a Ray cluster.

Evaluation and collection split their episodes into jobs (a few init states of one task, so a
job amortises its environment) and hand them here; results come back as jobs finish, in any
order. Every episode is deterministic in (suite, task, init state) and carries its own seeds,
so the same episodes give the same results whichever pool runs them, and the callers' results
files and resume logic do not care.

Ray (``--ray``): ``auto`` joins the cluster this machine belongs to (``RAY_ADDRESS`` or a
running ``ray start``), ``local`` starts a private one-machine instance bound to 127.0.0.1 with
``workers`` CPUs, anything else is a cluster address (``HOST:PORT`` or ``ray://HOST:PORT``).
A cluster with token authentication (Ray's default in recent releases) needs its token in
``RAY_AUTH_TOKEN`` (with ``RAY_AUTH_MODE=token``), as every Ray client does; the variables are
passed on to the workers. Ray moves jobs and results between its own processes with pickle: run it only on a cluster you
trust, as you would any Ray workload; nothing SignVLA receives from a policy server or the web is
unpickled.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from signvla._optional import require
from signvla.errors import InputError, SignVLAError

RAY_MODES = ("auto", "local")  # or a cluster address


@dataclass(frozen=True)
class PoolSpec:
    """How jobs are run."""

    workers: int = 1  # local worker processes (1: in this process); with ray, CPUs for "local"
    ray: str | None = None  # None: no Ray; "auto", "local" or a cluster address

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise InputError(f"workers must be >= 1, got {self.workers!r}")
        if self.ray is not None and not str(self.ray).strip():
            raise InputError("--ray needs 'auto', 'local' or a cluster address (HOST:PORT)")

    @property
    def parallel(self) -> bool:
        return self.ray is not None or self.workers > 1

    def describe(self) -> str:
        if self.ray is not None:
            return f"ray ({self.ray})"
        return f"{self.workers} worker process{'es' if self.workers > 1 else ''}"


def _ray_init(spec: PoolSpec):
    ray = require("ray", extra="ray", purpose="sharding episodes over a Ray cluster (--ray)")
    if ray.is_initialized():
        return ray, False
    env = {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "PYTHONPATH",
                                      "SIGNVLA_NO_PROGRESS", "LIBERO_CONFIG_PATH")
           if k in os.environ}  # what a worker needs to import SignVLA and render as we do
    kw: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False,
                          "configure_logging": False}
    if spec.ray == "local" and not os.environ.get("RAY_AUTH_TOKEN"):
        # a private instance gets a private token, so Ray neither runs unauthenticated nor
        # saves a generated token into the user's home
        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(16)
        env["RAY_AUTH_TOKEN"] = os.environ["RAY_AUTH_TOKEN"]
    try:
        if spec.ray == "local":
            ray.init(num_cpus=spec.workers, include_dashboard=False,
                     _node_ip_address="127.0.0.1", **kw)
        else:
            ray.init(address=spec.ray, **kw)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise SignVLAError(f"cannot join the Ray cluster {spec.ray!r}: {exc} (start one with "
                           "'ray start --head', pass its address, or use --ray local)") from None
    return ray, True


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    """What a Ray worker runs: ``fn`` travels by reference, so any importable callable works."""
    return fn(*args)


def run_jobs(fn: Callable[..., Any], jobs: Sequence[tuple], spec: PoolSpec,
             serial: Callable[..., Any] | None = None) -> Iterator[Any]:
    """``fn(*job)`` for every job, yielded as each finishes. With one local worker the jobs run
    here, in order, through ``serial`` if given (which may keep an environment alive across
    jobs); ``fn`` must be a module-level function (it is sent to other processes)."""
    if not jobs:
        return
    if not spec.parallel:
        one = serial or fn
        for job in jobs:
            yield one(*job)
        return
    if spec.ray is None:
        from concurrent.futures import as_completed

        from signvla.procs import process_pool

        with process_pool(spec.workers) as ex:
            futs = [ex.submit(fn, *job) for job in jobs]
            for f in as_completed(futs):
                yield f.result()
        return
    ray, owned = _ray_init(spec)
    try:
        remote = ray.remote(num_cpus=1)(_call)
        pending = [remote.remote(fn, *job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if owned:
            ray.shutdown()
