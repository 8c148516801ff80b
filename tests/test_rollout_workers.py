"""Episode jobs give the same results wherever they run: in-process, a local process pool, or a
real Ray cluster that the test starts itself (``ray start --head`` on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from signvla.errors import InputError
from signvla.rollout.workers import PoolSpec, run_jobs


def _square(x: int) -> int:
    return x * x


def test_pool_spec_validation_and_serial_order():
    with pytest.raises(InputError, match="workers"):
        PoolSpec(workers=0)
    with pytest.raises(InputError, match="--ray"):
        PoolSpec(ray=" ")
    assert not PoolSpec().parallel and PoolSpec(workers=2).parallel and PoolSpec(ray="local").parallel
    assert list(run_jobs(_square, [(1,), (2,), (3,)], PoolSpec())) == [1, 4, 9]
    assert sorted(run_jobs(_square, [(1,), (2,), (3,)], PoolSpec(workers=2))) == [1, 4, 9]
    assert list(run_jobs(_square, [], PoolSpec(workers=2))) == []


_DRIVER = """
import os, sys, time
from signvla.rollout.workers import PoolSpec, run_jobs
from tests.test_rollout_workers import _write_pid_and_sleep
list(run_jobs(_write_pid_and_sleep, [(sys.argv[1],), (sys.argv[1],)], PoolSpec(workers=2)))
"""


def _write_pid_and_sleep(folder: str) -> None:
    import time

    Path(folder, f"{os.getpid()}.pid").write_text("")
    time.sleep(120)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split(")")[-1].split()[0] == "Z")


def test_pool_workers_exit_when_their_driver_is_killed(tmp_path):
    """kill -9 of a collection or evaluation must not leave its workers running for nobody
    (they held both CPUs of the resumed run before this was fixed)."""
    import signal
    import time

    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), str(root / "src"),
                                                       os.environ.get("PYTHONPATH", "")]))
    drv = subprocess.Popen([sys.executable, "-c", _DRIVER, str(tmp_path)], env=env)
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("*.pid"))) < 2 and time.monotonic() < deadline:
            assert drv.poll() is None, "the driver died before its workers started"
            time.sleep(0.2)
        pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
        assert len(pids) == 2
        drv.send_signal(signal.SIGKILL)
        drv.wait(timeout=10)
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(p) for p in pids), "pool workers outlived their killed driver"
    finally:
        if drv.poll() is None:
            drv.kill()
        for p in tmp_path.glob("*.pid"):
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(p.stem), signal.SIGKILL)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A real one-node Ray cluster on loopback with token authentication (Ray's default since
    2.5x), stopped afterwards; the driver gets the token through RAY_AUTH_TOKEN."""
    pytest.importorskip("ray", reason="Ray is not installed (extra 'ray')")
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.skip(f"the ray command is not installed beside {sys.executable}")
    port = _free_port()
    tmp = tmp_path_factory.mktemp("ray")
    token = secrets.token_hex(16)
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token, "RAY_USAGE_STATS_ENABLED": "0"}
    env = dict(os.environ, **auth)
    subprocess.run([str(ray_bin), "start", "--head", f"--port={port}", "--num-cpus=2",
                    "--node-ip-address=127.0.0.1", "--include-dashboard=false",
                    f"--temp-dir={tmp}", "--disable-usage-stats"],
                   check=True, env=env, capture_output=True, timeout=180)
    saved = {k: os.environ.get(k) for k in auth}
    os.environ.update(auth)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        subprocess.run([str(ray_bin), "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.network
def test_ray_and_process_pool_give_identical_episodes(ray_cluster, tmp_path):
    """The issue's check: the same 20 episodes with --workers 2 and with --ray on a local Ray
    instance give identical per-episode results; the Ray run resumes from its results file."""
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    from signvla.rollout.evaluate import EvalConfig, evaluate

    base = dict(suites=("object",), tasks=(0, 3), episodes=10, policy="scripted")
    pool = evaluate(EvalConfig(**base, workers=2))
    ray_out = tmp_path / "ray"
    # a partial run first (4 of 10 episodes per task), then the full one resumes it on Ray
    evaluate(EvalConfig(**(base | {"episodes": 4}), out_dir=str(ray_out)))
    on_ray = evaluate(EvalConfig(**base, workers=2, ray=ray_cluster, out_dir=str(ray_out)))

    def key(res):
        return [(e["suite"], e["task_id"], e["init_state"], e["success"], e["steps"],
                 e["policy_errors"]) for e in res.episodes]

    assert len(pool.episodes) == 20 and key(on_ray) == key(pool)
    lines = (ray_out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 20  # 8 from the partial run, 12 from Ray: none ran twice
    assert json.loads((ray_out / "results.json").read_text())["suites"][0]["episodes"] == 20


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.network
def test_collect_on_ray_records_the_same_demos(ray_cluster, tmp_path):
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    import numpy as np

    from signvla.policy.lerobot import LeRobotReader
    from signvla.rollout.collect import CollectConfig, collect

    cfg = dict(suites=("goal",), tasks=(6,), episodes=2, image_size=32)
    here = collect(CollectConfig(**cfg, out=str(tmp_path / "here")))
    there = collect(CollectConfig(**cfg, out=str(tmp_path / "ray"), ray=ray_cluster))
    assert here.recorded == there.recorded == 2
    a, b = LeRobotReader(tmp_path / "here"), LeRobotReader(tmp_path / "ray")
    by_init = {b.read(i, videos=False).extra["init_state"]: i for i in range(len(b))}
    for i in range(len(a)):
        ea = a.read(i, videos=False)
        eb = b.read(by_init[ea.extra["init_state"]], videos=False)
        np.testing.assert_array_equal(ea.actions, eb.actions)
        np.testing.assert_array_equal(ea.states, eb.states)


def test_bad_ray_address_is_one_clear_error(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (extra 'ray')")
    from signvla.errors import SignVLAError

    with pytest.raises(SignVLAError, match="cannot join the Ray cluster"):
        list(run_jobs(_square, [(1,)], PoolSpec(ray=f"127.0.0.1:{_free_port()}")))


@pytest.mark.slow
def test_ray_local_starts_a_private_instance_and_shuts_it_down(monkeypatch, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (extra 'ray')")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch.setenv("HOME", str(tmp_path))  # Ray must not need (or write) the user's home
    # a builtin: Ray's workers import jobs by reference, and test modules are not importable there
    assert sorted(run_jobs(pow, [(2, 2), (3, 2)], PoolSpec(workers=2, ray="local"))) == [4, 9]
    assert not ray.is_initialized()
    assert not (tmp_path / ".ray").exists()
