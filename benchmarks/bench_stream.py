"""Streaming speed: the whole sign side per frame at 640x480 versus bare MediaPipe on the same
frames, and sign-end -> commit latency in frames.

    .venv/bin/python benchmarks/bench_stream.py [--quick] [--checkpoint signs]

Frames are a rendered SYNTHETIC-signer stream (signvla.data.synth) held in memory, so decoding
is not measured. Both paths run in this one process, alternating passes (bare, full, bare,
full), so the ratio is measured side by side. "Bare" is ``mp.solutions.hands.Hands.process``
on the RGB frame; "full" is ``SignPipeline.process``: the extractor seam (MediaPipe + hand slot
resolution), FeatureStream, the sliding-window recognizer, the stability buffer and the
YES/NO/STOP session. Targets (issue 5): >= 25 frames/s, overhead <= 15 %.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"fps": 1000.0 / a.mean(), "mean_ms": float(a.mean()),
            "p50_ms": float(np.percentile(a, 50)), "p95_ms": float(np.percentile(a, 95))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one pass each instead of two")
    ap.add_argument("--checkpoint", default="signs", help="recognizer (embedded name or path)")
    ap.add_argument("--command", default="PICK BUTTER PUT IN BASKET YES")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from signvla.data.synth import generate_stream
    from signvla.landmarks.extractors import _mediapipe, quiet_native_logs
    from signvla.stream.cli import build_pipeline

    stream = generate_stream(args.command, signer=7, seed=1, render=True)
    frames = stream.frames
    h, w = frames.shape[1:3]
    fps = float(stream.truth.fps)
    mp = _mediapipe()

    from signvla.landmarks.extractors import ExtractorConfig

    cfg = ExtractorConfig()  # the same MediaPipe settings the pipeline's extractor uses

    def bare_pass() -> list[float]:
        with quiet_native_logs():
            hands = mp.solutions.hands.Hands(
                static_image_mode=False, max_num_hands=2, model_complexity=cfg.model_complexity,
                min_detection_confidence=cfg.min_detection_confidence,
                min_tracking_confidence=cfg.min_tracking_confidence)
        out = []
        for f in frames:
            t0 = time.perf_counter()
            hands.process(f)
            out.append((time.perf_counter() - t0) * 1000.0)
        hands.close()
        return out

    def full_pass():
        pipe = build_pipeline(args.checkpoint, "object", "paper", "yes", aspect=w / h)
        out = []
        for i, f in enumerate(frames):
            t0 = time.perf_counter()
            pipe.process(f, i / fps)
            out.append((time.perf_counter() - t0) * 1000.0)
        pipe.extractor.close()
        return out, pipe

    bare, full = [], []
    pipe = None
    for _ in range(1 if args.quick else 2):
        bare += bare_pass()
        ms, pipe = full_pass()
        full += ms
    b, f = _stats(bare), _stats(full)
    # sign end -> commit, in frames, for each ground-truth sign that was committed in order
    segs = [s for s in stream.sign_segments()]
    commits = list(pipe.commits)
    lat, j = [], 0
    for s in segs:
        while j < len(commits) and commits[j].gloss != s["gloss"]:
            j += 1
        if j < len(commits):
            lat.append(commits[j].frame - s["end"])
            j += 1
    # The same latency on landmark-level streams of held-out signers (synthetic ground truth with
    # MediaPipe-like tracking noise): what the buffer adds once recognition works.
    from signvla.data.synth import generate_stream as _gs
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    lm_lat = []
    rec = pipe.streamer.recognizer
    for signer in (100, 101, 102, 103):
        st = _gs(args.command, signer=signer, seed=0, noise="mediapipe")
        sq = st.truth
        p2 = SignPipeline(None, rec, get_preset("live"), None, aspect=sq.aspect)
        p2.process_sequence(sq)
        cs, k = list(p2.commits), 0
        for sgm in st.sign_segments():
            while k < len(cs) and cs[k].gloss != sgm["gloss"]:
                k += 1
            if k < len(cs):
                lm_lat.append(cs[k].frame - sgm["end"])
                k += 1
    result = {
        "bench": "stream", "machine": platform.machine(), "frames": len(frames),
        "size": [int(w), int(h)], "checkpoint": args.checkpoint,
        "bare_mediapipe": b, "full_stream": f,
        "overhead_pct": 100.0 * (f["mean_ms"] / b["mean_ms"] - 1.0),
        "stages_ms": pipe.timer.summary(),
        "signed": [s["gloss"] for s in segs], "committed": [c.gloss for c in commits],
        "sign_end_to_commit_frames": {
            "values": lat, "p50": float(np.median(lat)) if lat else None,
            "max": int(max(lat)) if lat else None},
        "landmark_streams_sign_end_to_commit_frames": {
            "values": lm_lat, "p50": float(np.median(lm_lat)) if lm_lat else None,
            "p95": float(np.percentile(lm_lat, 95)) if lm_lat else None},
    }
    print(f"{len(frames)} frames {w}x{h} (synthetic signer), checkpoint {args.checkpoint}")
    print(f"{'path':<16}{'fps':>8}{'p50 ms':>9}{'p95 ms':>9}")
    for name, s in (("bare MediaPipe", b), ("full stream", f)):
        print(f"{name:<16}{s['fps']:>8.1f}{s['p50_ms']:>9.1f}{s['p95_ms']:>9.1f}")
    print(f"overhead of the full path: {result['overhead_pct']:+.1f} %")
    print(f"signed:    {' '.join(result['signed'])}")
    print(f"committed: {' '.join(result['committed'])}")
    print(f"sign end -> commit (frames), rendered video: {lat}")
    print(f"sign end -> commit (frames), landmark streams of 4 held-out signers: p50 "
          f"{result['landmark_streams_sign_end_to_commit_frames']['p50']}, p95 "
          f"{result['landmark_streams_sign_end_to_commit_frames']['p95']} ({len(lm_lat)} signs)")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
