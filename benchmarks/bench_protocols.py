"""Round-trip latency per policy call for each wire protocol on loopback, at LIBERO image sizes.

Each server is a separate ``signvla serve-policy --policy echo`` process (so client and server
do not share a GIL), driven by our client through the full LIBERO mapping: GR00T N1.5 and N1.6
with 256x256 frames, openpi with 224x224 frames (resize-with-pad is measured too, from 256),
OpenVLA with 224 and 256 agent views and OpenVLA-OFT with 224 agent + wrist views. The echo
policy costs microseconds, so the numbers are protocol + mapping + loopback cost, side by side
in one run; the codec-only column is encode+decode of the same request and reply in-process.

    .venv/bin/python benchmarks/bench_protocols.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from signvla.policy import codec_gr00t, codec_jsonnumpy, codec_openpi  # noqa: E402
from signvla.policy import mapping as m  # noqa: E402
from signvla.policy.echo import EchoPolicy  # noqa: E402
from signvla.rollout.policies import make_policy  # noqa: E402


def libero_obs(size: int) -> dict:
    rng = np.random.default_rng(0)
    return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eye_in_hand_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "robot0_eef_pos": np.array([0.05, -0.1, 1.0]),
            "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
            "robot0_gripper_qpos": np.array([0.039, -0.039])}


CASES = [  # (label, protocol, server flags, client query, render size)
    ("gr00t n1.5 256", "gr00t", ["--gr00t-api", "n1.5"], "api=n1.5", 256),
    ("gr00t n1.6 256", "gr00t", ["--gr00t-api", "n1.6"], "api=n1.6", 256),
    # the msgpack-numpy wire form (Isaac-GR00T main, 2026) beside the np.save form above
    ("gr00t n1.5 256 mnp", "gr00t", ["--gr00t-api", "n1.5"], "api=n1.5&wire=msgpack-numpy", 256),
    ("gr00t n1.6 256 mnp", "gr00t", ["--gr00t-api", "n1.6"], "api=n1.6&wire=msgpack-numpy", 256),
    ("openpi 224", "openpi", [], "", 224),
    ("openpi 256->224", "openpi", [], "", 256),
    ("openvla 224", "openvla", [], "", 224),
    ("openvla 256->224", "openvla", [], "", 256),
    ("openvla-oft 224", "openvla", ["--openvla-variant", "oft"], "variant=oft", 224),
]


def codec_cost(protocol: str, client, obs: dict, n: int) -> float:
    """ms for encode+decode of one request and one reply, in-process (no socket)."""
    chunk = EchoPolicy(16).infer(obs, "pick up the milk")
    if protocol == "gr00t":
        req = {"endpoint": "get_action", "data": client.build_observation(obs, "pick up the milk")}
        rep = m.libero_to_gr00t_actions(chunk, batched=client.api == "n1.6")
        form = client.wire_form or codec_gr00t.NPY
        enc, dec = (lambda o: codec_gr00t.packb(o, form=form)), codec_gr00t.unpackb
    elif protocol == "openpi":
        req = client.build_observation(obs, "pick up the milk")
        rep = {"actions": chunk[:10]}
        enc, dec = codec_openpi.packb, codec_openpi.unpackb
    else:
        req = client.build_body(obs, "pick up the milk")
        rep = m.libero_to_openvla_actions(chunk)[0]
        enc, dec = (lambda o: codec_jsonnumpy.dumps(o).encode()), codec_jsonnumpy.loads
    t0 = time.perf_counter()
    for _ in range(n):
        dec(enc(req))
        dec(enc(rep))
    return (time.perf_counter() - t0) / n * 1e3


def start_server(protocol: str, flags: list[str], tmp: Path):
    port_file = tmp / f"port-{protocol}-{len(list(tmp.iterdir()))}"
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), SIGNVLA_NO_PROGRESS="1")
    proc = subprocess.Popen([sys.executable, "-m", "signvla.cli", "serve-policy", "--protocol",
                             protocol, "--policy", "echo", "--port", "0", "--port-file",
                             str(port_file), *flags], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not port_file.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise SystemExit(f"{protocol} server did not start")
        time.sleep(0.05)
    return proc, int(port_file.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer calls (CI smoke run)")
    args = ap.parse_args()
    n_calls, n_warm, n_codec = (20, 3, 10) if args.quick else (200, 10, 50)
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for label, protocol, flags, query, size in CASES:
            proc, port = start_server(protocol, flags, tmp)
            try:
                client = make_policy(f"{protocol}://127.0.0.1:{port}?timeout=30"
                                     + (f"&{query}" if query else ""))
                obs = libero_obs(size)
                for _ in range(n_warm):
                    client.infer(obs, "pick up the milk")
                lat = []
                for _ in range(n_calls):
                    t0 = time.perf_counter()
                    chunk = client.infer(obs, "pick up the milk")
                    lat.append((time.perf_counter() - t0) * 1e3)
                codec_ms = codec_cost(protocol, client, obs, n_codec)
                getattr(client, "close", lambda: None)()
            finally:
                proc.terminate()
                proc.wait(10)
            lat.sort()
            rows.append({"case": label, "protocol": protocol, "image": size,
                         "chunk": list(chunk.shape), "calls": n_calls,
                         "median_ms": round(statistics.median(lat), 3),
                         "p90_ms": round(lat[int(0.9 * (len(lat) - 1))], 3),
                         "min_ms": round(lat[0], 3), "codec_ms": round(codec_ms, 3),
                         "calls_per_s": round(1e3 / statistics.median(lat), 1)})
    print(f"{'case':<20} {'chunk':>7} {'median ms':>10} {'p90 ms':>8} {'min ms':>8} "
          f"{'codec ms':>9} {'calls/s':>8}")
    for r in rows:
        print(f"{r['case']:<20} {'x'.join(map(str, r['chunk'])):>7} {r['median_ms']:>10.3f} "
              f"{r['p90_ms']:>8.3f} {r['min_ms']:>8.3f} {r['codec_ms']:>9.3f} {r['calls_per_s']:>8.1f}")
    print(json.dumps({"bench": "protocols", "quick": args.quick, "policy": "echo",
                      "machine": f"{platform.machine()} {os.cpu_count()} cpu",
                      "python": platform.python_version(), "rows": rows}))


if __name__ == "__main__":
    main()
