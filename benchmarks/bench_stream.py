"""Streaming speed: the whole sign side, sequential and pipelined, from memory and from a video
file, beside bare MediaPipe Hands on the same frames; per-frame latency; sign-end -> commit.

    .venv/bin/python benchmarks/bench_stream.py [--quick] [--rounds N] [--checkpoint signs]

Frames: a rendered SYNTHETIC-signer stream (signvla.data.synth), 640x480, held in memory and
also written to an MP4 (mp4v) so decoding is measured too. Every path runs in this one process;
each round runs every path once, in an order rotated from round to round, so load from other
processes on the machine hits all paths alike; each path's frames/s is reported as the median
and the spread (min-max) over the rounds, and its ratio to bare MediaPipe as the median of the
per-round ratios (each against the same round's bare pass).

Paths:
  bare MediaPipe      ``mp.solutions.hands.Hands.process`` on each in-memory RGB frame
  bare + decode       the same, reading and decoding each frame from the MP4 first (one thread)
  sequential          ``SignPipeline.run(frames, SEQUENTIAL)``: extractor seam (MediaPipe + hand
                      slots), features, sliding-window model, buffer, YES/NO/STOP session, one
                      frame after another on one thread
  pipelined           ``SignPipeline.run(frames, LOSSLESS)``: landmarks on their own thread,
                      overlapping the previous frame's features / model / buffer (file: a decode
                      thread feeds the landmark thread)
  pipelined GIL 0.5ms the same with the interpreter's thread switch interval at 0.5 ms instead
                      of Python's 5 (``PipelineConfig.gil_switch_ms``), to show what it buys
  pipelined, no grid  ``pipelined`` without the rate adapter every live driver has
                      (``build_pipeline(grid_fps=None)``): what putting frames on the 30 Hz grid
                      costs (docs/streaming.md, "Any frame rate")

Latency per frame = the frame leaving the source -> its commit decision made (the buffer and the
session have seen it). At full throughput it includes the time a frame waits in a queue; the
"camera-paced" rows release frames at the stream's own 30 frames/s, like a camera, and count from
the moment the camera had the frame: the latency a signer sees (when the machine cannot keep
30 frames/s the backlog is in it, for either path). Target (issue 22): pipelined >= 97 % of bare MediaPipe's frames/s.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _spread(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, float)
    return {"median": float(np.median(a)), "min": float(a.min()), "max": float(a.max()),
            "n": int(a.size)}


def _pct(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {}
    a = np.asarray(xs, float)
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95))}


class _Paced:
    """Frames released at their own timestamps, like a camera delivering them."""

    def __init__(self, frames) -> None:
        self.frames = frames
        self.name = "paced"
        self.t0 = 0.0

    def __iter__(self):
        t0 = self.t0 = time.perf_counter()
        for f in self.frames:
            delay = t0 + f.t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            yield f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 rounds, 1 camera-paced round")
    ap.add_argument("--rounds", type=int, default=5, help="full-speed rounds (default 5)")
    ap.add_argument("--paced-rounds", type=int, default=2, help="camera-paced rounds (default 2)")
    ap.add_argument("--checkpoint", default="signs", help="recognizer (embedded name or path)")
    ap.add_argument("--command", default="PICK BUTTER PUT IN BASKET YES")
    args = ap.parse_args()
    rounds = 2 if args.quick else max(1, args.rounds)
    paced_rounds = 1 if args.quick else max(0, args.paced_rounds)

    import torch

    torch.set_num_threads(1)
    from signvla.app.pipeline import build_pipeline
    from signvla.data.synth import generate_stream, write_mp4
    from signvla.landmarks.extractors import ExtractorConfig, _mediapipe, quiet_native_logs
    from signvla.sources import Frame, VideoFileSource
    from signvla.stream.pipelining import LOSSLESS, SEQUENTIAL

    stream = generate_stream(args.command, signer=7, seed=1, render=True)
    images = stream.frames
    n = len(images)
    h, w = images.shape[1:3]
    fps = float(stream.truth.fps)
    frames = [Frame(img, i / fps, i) for i, img in enumerate(images)]
    tmp = tempfile.TemporaryDirectory(prefix="bench_stream_")
    clip = write_mp4(images, Path(tmp.name) / "signer.mp4", fps)
    mp = _mediapipe()
    cfg = ExtractorConfig()  # the same MediaPipe settings the pipeline's extractor uses

    def new_hands():
        with quiet_native_logs():
            hands = mp.solutions.hands.Hands(
                static_image_mode=False, max_num_hands=2, model_complexity=cfg.model_complexity,
                min_detection_confidence=cfg.min_detection_confidence,
                min_tracking_confidence=cfg.min_tracking_confidence)
            hands.process(np.zeros((64, 64, 3), np.uint8))  # started, as the extractor is
        return hands

    def bare(from_file: bool) -> dict:
        hands = new_hands()
        per = []
        src = VideoFileSource(clip) if from_file else frames
        t_start = time.perf_counter()
        it = iter(src)
        while True:
            t0 = time.perf_counter()
            try:
                f = next(it)
            except StopIteration:
                break
            hands.process(f.image)
            per.append((time.perf_counter() - t0) * 1000.0)
        wall = time.perf_counter() - t_start
        hands.close()
        if from_file:
            src.close()
        return {"fps": len(per) / wall, "latency": per}

    last = {}

    def full(config, from_file: bool, paced: bool = False, grid: bool = True) -> dict:
        pipe = build_pipeline(args.checkpoint, "object", "paper", "yes", aspect=w / h,
                              **({} if grid else {"grid_fps": None}))
        src = VideoFileSource(clip) if from_file else (_Paced(frames) if paced else frames)
        t_start = time.perf_counter()
        captured = []  # paced: capture time (when the camera had the frame) -> decision
        with pipe.run(src, config) as run:
            for frame, _ in run:
                if paced:
                    captured.append((time.perf_counter() - src.t0 - frame.t) * 1000.0)
        wall = time.perf_counter() - t_start
        if from_file:
            src.close()
        pipe.extractor.close()
        st = run.stats()
        last["pipe"] = pipe
        return {"fps": run.frames_done / wall, "latency": captured or list(run.latency_ms),
                "commits": [(c.gloss, c.frame) for c in pipe.commits],
                "dropped": st["dropped_total"], "timing": pipe.timer.summary()}

    paths = {
        "bare MediaPipe": lambda: bare(False),
        "bare + decode": lambda: bare(True),
        "sequential": lambda: full(SEQUENTIAL, False),
        "pipelined": lambda: full(LOSSLESS, False),
        "pipelined GIL 0.5ms": lambda: full(replace(LOSSLESS, gil_switch_ms=0.5), False),
        "pipelined, no grid": lambda: full(LOSSLESS, False, grid=False),
        "sequential file": lambda: full(SEQUENTIAL, True),
        "pipelined file": lambda: full(LOSSLESS, True),
    }
    names = list(paths)
    runs: dict[str, list[dict]] = {k: [] for k in names}
    for r in range(rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        for k in order:
            runs[k].append(paths[k]())
    paced_names = ("sequential paced", "pipelined paced")
    for r in range(paced_rounds):
        for k in (paced_names if r % 2 == 0 else paced_names[::-1]):
            runs.setdefault(k, []).append(full(SEQUENTIAL if k.startswith("seq") else LOSSLESS,
                                               False, paced=True))

    bare_fps = [x["fps"] for x in runs["bare MediaPipe"]]
    table = {}
    for k, xs in runs.items():
        if not xs:
            continue
        row = {"fps": _spread([x["fps"] for x in xs]),
               "latency_ms": _pct([v for x in xs for v in x["latency"]])}
        if "paced" not in k:
            ratios = [x["fps"] / b for x, b in zip(xs, bare_fps, strict=True)]
            row["vs_bare_pct"] = _spread([100.0 * (q - 1.0) for q in ratios])
        if "commits" in xs[0]:
            row["dropped"] = int(sum(x["dropped"] for x in xs))
        table[k] = row
    # The MP4 is lossy (its frames are not the in-memory ones): compare within each source.
    mem = [x for k, xs in runs.items()
           if k in ("sequential", "pipelined", "pipelined, no grid") or "paced" in k for x in xs]
    fil = runs["sequential file"] + runs["pipelined file"]
    same_commits = all(x["commits"] == grp[0]["commits"] for grp in (mem, fil) for x in grp)
    stages = runs["sequential file"][-1]["timing"]

    pipe = last["pipe"]
    # sign end -> commit, in frames, for each ground-truth sign that was committed in order
    segs = list(stream.sign_segments())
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
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    lm_lat = []
    rec = pipe.streamer.recognizer
    for signer in (100, 101, 102, 103):
        st = generate_stream(args.command, signer=signer, seed=0, noise="mediapipe")
        p2 = SignPipeline(None, rec, get_preset("live"), None, aspect=st.truth.aspect)
        p2.process_sequence(st.truth)
        cs, k = list(p2.commits), 0
        for sgm in st.sign_segments():
            while k < len(cs) and cs[k].gloss != sgm["gloss"]:
                k += 1
            if k < len(cs):
                lm_lat.append(cs[k].frame - sgm["end"])
                k += 1
    tmp.cleanup()
    result = {
        "bench": "stream", "machine": platform.machine(), "frames": n, "size": [int(w), int(h)],
        "checkpoint": args.checkpoint, "rounds": rounds, "paced_rounds": paced_rounds,
        "paths": table, "commits_identical_within_source": same_commits,
        "stages_ms_sequential_file": stages,
        "signed": [s["gloss"] for s in segs], "committed": [c.gloss for c in commits],
        "sign_end_to_commit_frames": {
            "values": lat, "p50": float(np.median(lat)) if lat else None,
            "max": int(max(lat)) if lat else None},
        "landmark_streams_sign_end_to_commit_frames": {
            "values": lm_lat, "p50": float(np.median(lm_lat)) if lm_lat else None,
            "p95": float(np.percentile(lm_lat, 95)) if lm_lat else None},
    }
    print(f"{n} frames {w}x{h} (synthetic signer), checkpoint {args.checkpoint}, {rounds} "
          f"rounds + {paced_rounds} camera-paced")
    print(f"{'path':<20}{'fps med':>8}{'(min-max)':>14}{'vs bare':>9}{'(min-max)':>16}"
          f"{'lat p50':>9}{'p95 ms':>8}{'dropped':>8}")
    for k, row in table.items():
        f = row["fps"]
        v = row.get("vs_bare_pct")
        vs = f"{v['median']:+8.1f}%" if v else f"{'':>9}"
        vr = f"  ({v['min']:+.1f}..{v['max']:+.1f})" if v else f"{'':>16}"
        lat_ = row["latency_ms"]
        print(f"{k:<20}{f['median']:>8.1f}{'(' + format(f['min'], '.1f') + '-' + format(f['max'], '.1f') + ')':>14}"
              f"{vs}{vr:>16}{lat_.get('p50', float('nan')):>9.1f}{lat_.get('p95', float('nan')):>8.1f}"
              f"{row.get('dropped', ''):>8}")
    print("stages (sequential, file), mean ms: " + ", ".join(
        f"{k} {v['mean_ms']:.2f}" for k, v in stages.items()))
    print(f"commits identical across paths and rounds (memory paths; file paths): {same_commits}")
    print(f"signed:    {' '.join(result['signed'])}")
    print(f"committed: {' '.join(result['committed'])}")
    print(f"sign end -> commit (frames), rendered video: {lat}")
    print(f"sign end -> commit (frames), landmark streams of 4 held-out signers: p50 "
          f"{result['landmark_streams_sign_end_to_commit_frames']['p50']}, p95 "
          f"{result['landmark_streams_sign_end_to_commit_frames']['p95']} ({len(lm_lat)} signs)")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
