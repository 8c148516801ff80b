"""Worker pools end with their job: Ctrl-C stops the running workers at once, and workers
whose parent was killed exit by themselves (signvla.procs)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from signvla.procs import process_pool


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):  # reaped between open and read
        return True
    return "\nState:\tZ" in state  # a zombie has exited; only its parent's wait is missing


def _wait_gone(pids, timeout_s: float = 8.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if all(_gone(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_an_interrupt_stops_the_running_workers_and_drops_the_queue():
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), process_pool(2) as ex:
        pids = {ex.submit(os.getpid).result() for _ in range(6)}
        [ex.submit(time.sleep, 60) for _ in range(8)]
        time.sleep(0.5)
        raise KeyboardInterrupt
    assert time.monotonic() - t0 < 20  # not 4 x 60 s of queued sleeps
    assert pids and _wait_gone(pids)


def test_leaving_the_block_normally_waits_for_the_jobs():
    with process_pool(2) as ex:
        futs = [ex.submit(pow, 2, k) for k in range(5)]
    assert [f.result() for f in futs] == [1, 2, 4, 8, 16]


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_workers_exit_when_their_parent_is_killed(tmp_path):
    script = (
        "import os, sys, time\n"
        "from signvla.procs import process_pool\n"
        "with process_pool(2) as ex:\n"
        "    pids = {ex.submit(os.getpid).result() for _ in range(6)}\n"
        "    print(' '.join(map(str, pids)), flush=True)\n"
        "    [ex.submit(time.sleep, 60) for _ in range(4)]\n"
        "    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(x) for x in proc.stdout.readline().split()]
        assert pids
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        assert _wait_gone(pids), "workers outlived their killed parent"
    finally:
        if proc.poll() is None:
            proc.kill()
