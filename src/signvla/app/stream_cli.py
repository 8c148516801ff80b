"""`signvla stream`: live or recorded video -> committed glosses -> instructions.

In the app layer (not ``signvla.stream``) because the pipeline it drives includes the language
stage's YES/NO/STOP session (:func:`signvla.app.pipeline.build_pipeline`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from signvla.app.checks import FPS_HELP
from signvla.argtypes import int_at_least
from signvla.console import info, to_json, warn
from signvla.errors import InputError
from signvla.landmarks.base import FrameLandmarks
from signvla.recognition.handedness import LEFT_HANDED_HELP
from signvla.recognition.predict import DEFAULT_CHECKPOINT, checkpoint_help, is_landmark_input


def add_stream_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--source", default="webcam:0",
                   help="webcam:N, a video file, an image folder, or landmarks another tool "
                        "wrote (.npz, .pose, .parquet, per-frame .npy: read as they are, no "
                        "MediaPipe) (default webcam:0)")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help=checkpoint_help())
    p.add_argument("--scene", default="object",
                   help="scene whose objects and tasks commands are validated against")
    p.add_argument("--preset", default="live",
                   help="stability buffer preset: live (paper + no double commits; default), paper, responsive, strict")
    p.add_argument("--threshold", type=float, default=None,
                   help="override the buffer's confidence threshold")
    p.add_argument("--stride", type=int_at_least(1), default=1, help="run the model every N frames")
    p.add_argument("--confirm", choices=("yes", "none"), default="yes",
                   help="'yes': commands wait for the YES sign; 'none': execute at once")
    p.add_argument("--mirrored", action="store_true",
                   help="the frames are selfie-mirrored (most webcam previews are not)")
    p.add_argument("--left-handed", action="store_true",
                   help=LEFT_HANDED_HELP)
    p.add_argument("--top", type=int_at_least(1), default=3, help="probabilities shown per frame")
    p.add_argument("--headless", action="store_true", help="no window (for servers)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the annotated video to this file (.mp4)")
    p.add_argument("--record-probs", default=None,
                   help="save the probability stream (.npz) for exact offline replay")
    p.add_argument("--fps", type=float, default=None,
                   help=FPS_HELP.format(extra=", a landmark file by the rate it stores"))
    p.add_argument("--max-frames", type=int_at_least(1), default=None, help="stop after N frames")
    p.add_argument("--sequential", action="store_true",
                   help="every stage on one thread, one frame after another (default: decoding "
                        "and MediaPipe on threads of their own, overlapping the rest)")


def _frames_in(pipe) -> int:
    """Frames the source gave (a rate adapter's grid may hold more or fewer)."""
    return int(getattr(pipe, "camera_frames", pipe.frames))


def _on_grid(fps: float, pipe) -> str:
    """How the source's frame rate reaches the model, for the start line."""
    grid = getattr(pipe, "fps", None)
    if grid is None or abs(float(fps) - grid) < 1e-6:
        return ""
    return f", resampled to the model's {grid:g} Hz"


class _Reporter:
    """What a stream tells the user as it goes (commits, confirmed instructions, STOP, pending
    and rejected commands), and the status line the video overlay shows."""

    def __init__(self, json_lines: bool) -> None:
        self.json_lines = json_lines
        self.instruction = ""
        self.status = ""

    def __call__(self, out) -> None:
        from signvla.stream.live import event_to_dict

        if out.commit is not None:
            c = out.commit
            info(f"commit {c.gloss} at frame {c.frame} (t={c.t:.2f}s, p={c.confidence:.2f})")
            if self.json_lines:
                sys.stdout.write(to_json({"event": "commit", **c.to_dict()}) + "\n")
                sys.stdout.flush()
        for ev in out.events:
            d = event_to_dict(ev)
            if d["event"] in ("InstructionConfirmed",):
                self.instruction = d.get("instruction", "")
                info(f"instruction confirmed: {self.instruction!r}")
            elif d["event"] == "Stop":
                self.instruction = ""
                info("STOP")
            elif d["event"] == "CommandPending":
                self.status = f"pending: {d.get('instruction', '')} (YES / NO?)"
                info(self.status)
            elif d["event"] == "Rejected":
                self.status = f"rejected: {d.get('reason', '')}"
                info(self.status)


def _stream_video(args: argparse.Namespace):
    """A webcam, video or image folder through MediaPipe and the sign side (optionally shown
    and written as an annotated video); (source name, start time, pipeline)."""
    from signvla.app.pipeline import build_pipeline
    from signvla.sources import open_source
    from signvla.stream.overlay import draw_hands, draw_panel

    src = open_source(args.source, fps=args.fps)
    w, h = src.size
    pipe = build_pipeline(args.checkpoint, args.scene, args.preset, args.confirm, args.stride,
                          args.threshold, args.mirrored, aspect=(w / h) if w and h else 1.0,
                          pipelined=not args.sequential, left_handed=args.left_handed)
    show = not args.headless
    if show and not os.environ.get("DISPLAY"):
        warn("no DISPLAY: running headless (use --out to write the annotated video)")
        show = False
    cv2 = None
    writer = None
    if show or args.out:
        from signvla._optional import require

        cv2 = require("cv2")
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        writer = cv2.VideoWriter(args.out, cv2.VideoWriter_fourcc(*"mp4v"), src.fps or 30.0, (w, h))
    info(f"streaming {src.name} ({w}x{h} @ {src.fps:g} fps{_on_grid(src.fps, pipe)}) with "
         f"{args.checkpoint}")
    t_start = time.perf_counter()
    report = _Reporter(args.json)
    # Decoding and MediaPipe run ahead on their own threads (lossless for a file; a webcam drops
    # its oldest waiting frame when we fall behind); frames still arrive here in order.
    try:
        with pipe.run(src) as run:
            for frame, out in run:
                report(out)
                if cv2 is not None:
                    img = frame.image.copy()
                    draw_hands(img, out.hands.landmarks, out.hands.present)
                    draw_panel(img, pipe.top(args.top), [c.gloss for c in pipe.commits],
                               report.status, report.instruction)
                    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
                    if writer is not None:
                        writer.write(bgr)
                    if show:
                        cv2.imshow("SignVLA", bgr)
                        if cv2.waitKey(1) & 0xFF in (27, ord("q")):
                            break
                if args.max_frames and _frames_in(pipe) >= args.max_frames:
                    break
    finally:
        src.close()
        if writer is not None:
            writer.release()
        if show and cv2 is not None:
            cv2.destroyAllWindows()
        pipe.extractor.close()
    return src.name, t_start, pipe


def cmd_stream(args: argparse.Namespace) -> dict:
    from signvla.app.checks import (
        check_app_names,
        check_file_out,
        check_fps,
        check_preset,
        check_scene,
    )
    from signvla.app.pipeline import build_pipeline

    check_file_out("--out", args.out, (".mp4",))
    check_scene(args.scene)
    check_preset(args.preset, threshold=args.threshold)
    landmarks = is_landmark_input(args.source)
    check_fps(args.fps, args.source)
    if landmarks and args.out:
        raise InputError(f"--out writes the annotated video; {args.source} holds landmarks, no "
                         f"frames to draw on (leave --out off)")
    check_app_names(checkpoint=args.checkpoint, preset=args.preset,
                    **({} if landmarks else {"source": args.source}))
    if landmarks:
        from signvla.recognition.predict import load_clip

        seq = load_clip(args.source, mirrored=args.mirrored)
        if args.fps is not None:
            seq.fps = float(args.fps)
        pipe = build_pipeline(args.checkpoint, args.scene, args.preset, args.confirm,
                              args.stride, args.threshold, aspect=seq.aspect,
                              left_handed=args.left_handed, extractor=False)
        info(f"streaming the landmarks of {args.source} ({len(seq)} frames @ {seq.fps:g} fps"
             f"{_on_grid(seq.fps, pipe)}) with {args.checkpoint}")
        t_start = time.perf_counter()
        report = _Reporter(args.json)
        for i in range(len(seq)):
            out = pipe.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i],
                                                        seq.score[i]), i / seq.fps)
            report(out)
            if args.max_frames and _frames_in(pipe) >= args.max_frames:
                break
        name = str(args.source)
    else:
        name, t_start, pipe = _stream_video(args)
    wall = time.perf_counter() - t_start
    if args.record_probs:
        pipe.probability_stream().save(args.record_probs)
    s = pipe.summary()
    cur = pipe.session.current if pipe.session is not None else None
    result = {"ok": True, "source": name, "checkpoint": args.checkpoint, **s,
              "instruction": cur.instruction if cur else None,
              "wall_s": wall, "fps": _frames_in(pipe) / wall if wall > 0 else 0.0,
              "annotated_video": args.out}
    info(f"{_frames_in(pipe)} frames in {wall:.1f}s ({result['fps']:.1f} fps); glosses: "
         f"{' '.join(s['glosses']) or '(none)'}; instruction: {result['instruction']!r}")
    dropped = s.get("pipeline", {}).get("dropped_total", 0)
    if dropped:
        warn(f"{dropped} camera frames dropped: the sign side fell behind the camera "
             f"({s['pipeline']['dropped']})")
    return result
