#!/usr/bin/env python
"""Does a live checkpoint read commands captured at other frame rates: the same synthetic
signing sampled as a 12, 15, 20, 25, 30, 50 or 60 fps camera would, through the bare sign side
(frames as they come) and through the rate adapter every live driver puts in front of it.

    .venv/bin/python tools/score_frame_rates.py --checkpoint signs [--fps 12,15,30,60] \\
        [--signers 2] [--json FILE]

Streams: the demo's command and every signable task of the object and goal suites, each signed
by held-out synthetic signers 100, 101, ... (landmark truth, no rendering), then YES. Each
stream's clean 30 fps truth is resampled to the camera rate
(:meth:`signvla.landmarks.sequence.LandmarkSequence.at_fps`) and then given MediaPipe-like
tracking noise at that rate (per-frame jitter as a tracker at that rate has it; dropout and
swap bursts are counted in frames, so they are shorter in time at 60 fps and longer at 12).
Scored: the confirmed instruction right, and never a wrong one.

Why: the recognizer's 32-frame window and the buffer's run lengths and cooldown count frames
at 30 Hz, the synthetic signer's rate, at which the live model's training windows are cut; a
laptop webcam in dim light gives 15 fps, a phone 60 (docs/streaming.md, "Any frame rate").

A measurement probe, not a command: it imports only signvla's public names and is smoke-tested
by tests/test_tools.py.
"""

from __future__ import annotations

import argparse
import json
import sys


def commands(signers: int) -> list[dict]:
    """(scene, glosses, wanted instruction, signer, seed) of every stream scored."""
    from signvla.app.scenario import command_task, task_glosses
    from signvla.language.scenes import get_scene

    demo = ["PICK", "BUTTER", "PUT", "IN", "BASKET"]
    out = [{"scene": "object", "glosses": " ".join(demo),
            "want": get_scene("object").task(command_task("object", demo)).instruction}]
    for suite in ("object", "goal"):
        for t in get_scene(suite).signable_tasks:
            out.append({"scene": suite, "glosses": " ".join(task_glosses(suite, t.task_id)),
                        "want": t.instruction})
    return [{**c, "signer": 100 + k, "seed": k} for k in range(signers) for c in out]


def captured(item: dict, fps: float, noise: str, noise_seed: int):
    """The stream's landmarks as a camera at ``fps`` with MediaPipe-like tracking noise."""
    import numpy as np

    from signvla.data.synth import generate_stream
    from signvla.data.synth.variation import apply_tracking_noise, get_noise
    from signvla.landmarks.sequence import LandmarkSequence

    truth = generate_stream(f"{item['glosses']} YES", signer=item["signer"], seed=item["seed"],
                            noise=None).truth.at_fps(fps)
    world = truth.world if truth.world is not None else np.zeros_like(truth.landmarks)
    lm, pr, wd, sc = apply_tracking_noise(truth.landmarks, truth.present, world,
                                          get_noise(noise), np.random.default_rng(noise_seed))
    return LandmarkSequence(lm, pr, sc, wd, truth.fps, truth.source, truth.extractor,
                            truth.image_size, truth.meta)


def read(rec, seq, scene: str, grid: bool) -> tuple[list[str], str | None]:
    """(committed glosses, confirmed instruction) of one stream through the live sign side."""
    from signvla.landmarks.base import FrameLandmarks
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.rate import RateAdapter
    from signvla.stream.stabilizer import get_preset

    pipe = SignPipeline(None, rec, get_preset("live"), ControlSession(scene), aspect=seq.aspect)
    feed = RateAdapter(pipe) if grid else pipe
    for i in range(len(seq)):
        feed.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i], seq.score[i]),
                               i / seq.fps)
    cur = pipe.session.current
    return [c.gloss for c in pipe.commits], (cur.instruction if cur else None)


def score(checkpoint: str, rates: list[float], signers: int, noise: str = "mediapipe",
          limit: int | None = None, progress=None) -> dict:
    from signvla.recognition.predict import load_recognizer

    rec = load_recognizer(checkpoint, threads=1)
    items = commands(signers)[:limit]
    cells = {f"{f:g}": {m: {"right": 0, "wrong": 0, "misses": []} for m in ("bare", "grid")}
             for f in rates}
    for n, it in enumerate(items):
        for f in rates:
            seq = captured(it, f, noise, 1000 + n)
            for mode in ("bare", "grid"):
                glosses, got = read(rec, seq, it["scene"], mode == "grid")
                c = cells[f"{f:g}"][mode]
                if got == it["want"]:
                    c["right"] += 1
                else:
                    c["wrong"] += got is not None
                    c["misses"].append({"glosses": it["glosses"], "signer": it["signer"],
                                        "read": " ".join(glosses), "instruction": got})
        if progress is not None:
            progress(n + 1, len(items))
    return {"checkpoint": checkpoint, "streams": len(items), "noise": noise, "rates": cells}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="signs")
    ap.add_argument("--fps", default="12,15,20,25,30,50,60",
                    help="camera rates to try, comma-separated")
    ap.add_argument("--signers", type=int, default=1, help="held-out signers 100.. per command")
    ap.add_argument("--noise", default="mediapipe", help="tracking-noise preset")
    ap.add_argument("--limit", type=int, default=None, help="only the first N streams (smoke)")
    ap.add_argument("--json", metavar="FILE", help="also write the scores here")
    a = ap.parse_args()
    try:
        rates = [float(x) for x in a.fps.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--fps must be numbers separated by commas, got {a.fps!r}")
    if not rates or not all(1 <= f <= 240 for f in rates):
        ap.error(f"--fps rates must lie in 1..240, got {a.fps!r}")
    if a.signers < 1 or a.signers > 100:
        ap.error(f"--signers must be in 1..100 (held-out signers 100..199), got {a.signers}")
    from signvla.data.synth.variation import get_noise
    from signvla.errors import InputError
    from signvla.recognition.predict import resolve_checkpoint

    try:  # a bad name fails now, not after the first streams
        resolve_checkpoint(a.checkpoint)
    except InputError as exc:
        ap.error(f"--checkpoint {a.checkpoint}: {exc}")
    try:
        get_noise(a.noise)
    except (InputError, KeyError, ValueError) as exc:
        ap.error(f"--noise {a.noise}: {exc.args[0] if exc.args else exc}")
    r = score(a.checkpoint, rates, a.signers, a.noise, a.limit,
              progress=lambda i, n: print(f"  {i}/{n} streams", file=sys.stderr, flush=True))
    print(f"{r['checkpoint']}: {r['streams']} commands, right instruction (wrong) per camera rate")
    print("| camera fps | bare sign side | with the rate adapter |")
    print("|---:|---:|---:|")
    for f, c in r["rates"].items():
        print(f"| {f} | {c['bare']['right']} ({c['bare']['wrong']}) | "
              f"{c['grid']['right']} ({c['grid']['wrong']}) |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(r, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
