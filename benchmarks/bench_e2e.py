"""Sign to robot: latency from the frame that confirms a command to the first robot action,
and the sign side's frames/s while the robot runs.

    .venv/bin/python benchmarks/bench_e2e.py [--quick]

The threaded runtime (`LiveRuntime`: control at 20 Hz of wall time in its own thread) runs the
object suite with the scripted expert; the sign side is fed, at 30 frames/s of wall time,
landmark streams of held-out SYNTHETIC signers (ids >= 100, MediaPipe-like tracking noise)
signing "PICK BUTTER PUT IN BASKET YES" through the embedded live recognizer, the live buffer and
the YES session. Landmark streams rather than rendered video, because on rendered video the
recognizer does not yet read the command (issue 3/5); MediaPipe's own cost per frame is
measured by bench_stream.py. Latency = wall time from the YES frame's processing to the
control step that first acts on the instruction.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 signers instead of 5")
    ap.add_argument("--command", default="PICK BUTTER PUT IN BASKET YES")
    args = ap.parse_args()

    from signvla.app.runtime import InstructionSlot, LiveRuntime, RobotController, RuntimeConfig
    from signvla.data.synth import generate_stream
    from signvla.landmarks.base import FrameLandmarks
    from signvla.language.session import ControlSession
    from signvla.recognition.predict import load_recognizer
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer("signs", threads=1)
    env = make_env("object", 6, SimConfig(render=False))
    lat_ms, fps, steps_hz, confirmed = [], [], [], 0
    signers = range(100, 102 if args.quick else 105)
    for signer in signers:
        seq = generate_stream(args.command, signer=signer, seed=0, noise="mediapipe").truth
        pipe = SignPipeline(None, rec, get_preset("live"), ControlSession("object"),
                            aspect=seq.aspect)
        ctrl = RobotController(env, make_policy("scripted"), InstructionSlot(),
                               RuntimeConfig(wait_steps=10))
        rt = LiveRuntime(pipe, ctrl, render_every=0)
        rt.start_control()
        t0 = time.monotonic()
        for i in range(len(seq)):
            rt.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i], seq.score[i]),
                                 i / seq.fps)
            delay = t0 + (i + 1) / seq.fps - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(1.0)  # let the control side pick up a late confirmation
        wall = time.monotonic() - t0
        n_steps = ctrl.index
        res = rt.close()
        fps.append(res.latency.get("perception_fps", 0.0))
        steps_hz.append(n_steps / wall)
        for v, tc in rt.commit_wall.items():
            if v in rt.action_wall:
                lat_ms.append((rt.action_wall[v] - tc) * 1000.0)
                confirmed += 1
    env.close()
    a = np.asarray(lat_ms)
    result = {
        "bench": "e2e", "signers": list(signers), "confirmed": confirmed,
        "confirm_to_first_action_ms": ({"p50": float(np.percentile(a, 50)),
                                        "p95": float(np.percentile(a, 95)),
                                        "values": a.round(1).tolist()} if a.size else None),
        "sign_side_capacity_fps": {"mean": float(np.mean(fps)), "min": float(np.min(fps))},
        "control_steps_per_s": {"mean": float(np.mean(steps_hz)), "min": float(np.min(steps_hz))},
    }
    print(f"confirmed {confirmed} of {len(signers)} commands (landmark streams, held-out signers)")
    if a.size:
        print(f"confirm -> first robot action: p50 {result['confirm_to_first_action_ms']['p50']:.1f}"
              f" ms, p95 {result['confirm_to_first_action_ms']['p95']:.1f} ms")
    print(f"sign side capacity while the robot runs: {result['sign_side_capacity_fps']['mean']:.0f}"
          f" frames/s (landmarks in; add MediaPipe's cost from bench_stream.py)")
    print(f"control rate: {result['control_steps_per_s']['mean']:.1f} steps/s (target 20)")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
