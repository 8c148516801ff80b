"""``signvla synth``: synthetic-signer data sets, continuous streams, and the render check.

    signvla synth --out DIR [--vocab commands] [--signers 44] [--reps 1] [--video] [--seed 0]
    signvla synth --stream "PICK BUTTER PUT IN BASKET YES" [--video] --out DIR [--signer 3]
    signvla synth --check-render --out DIR [--signers 2] [--check-stride 1]

Everything it writes is SYNTHETIC (see docs/synthetic.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from signvla.argtypes import float_in, int_at_least
from signvla.console import info, progress
from signvla.errors import InputError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} must look like 640x480") from None
    return w, h


def add_synth_args(p: argparse.ArgumentParser) -> None:
    from signvla.data.synth.dataset import DEFAULT_REPS, DEFAULT_SIGNERS
    from signvla.vocab import VOCABULARIES

    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--vocab", default="commands", choices=list(VOCABULARIES),
                   help="which glosses to generate (default: the 33 command signs)")
    p.add_argument("--signers", type=int_at_least(1), default=None,
                   help=f"number of synthetic signers (data set default {DEFAULT_SIGNERS}, "
                        f"giving 924/231/297 samples; render check default 2)")
    p.add_argument("--reps", type=int, default=DEFAULT_REPS, help="repetitions per gloss and signer")
    p.add_argument("--seed", type=int, default=0, help="seed of the signer population and samples")
    p.add_argument("--video", action="store_true", help="also render MP4 clips (slow: MuJoCo on CPU)")
    from signvla.data.synth.variation import NOISE_PRESETS

    p.add_argument("--noise", default="mediapipe",
                   help=f"tracking-noise preset of landmark files: {', '.join(NOISE_PRESETS)} "
                        f"(mediapipe-flatz: also MediaPipe's flat z of camera video; "
                        f"docs/synthetic.md)")
    p.add_argument("--real-hands", nargs="+", metavar="DATASET", default=(),
                   help="converted real data sets whose hands (train split) replace the synthetic "
                        "fingers: each frame gets the nearest real articulation in the synthetic "
                        "palm's place (docs/synthetic.md)")
    p.add_argument("--real-hands-p", type=float, default=1.0, metavar="P",
                   help="with --real-hands: the fraction of clips that get real hands (default 1)")
    p.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (default 640x480)")
    p.add_argument("--stream", metavar="GLOSSES", default=None,
                   help="write one continuous stream of these signs (with idle gaps) instead of a data set")
    p.add_argument("--signer", type=int, default=0, help="signer index of a --stream")
    p.add_argument("--y4m", action="store_true", help="with --stream --video: also write stream.y4m")
    p.add_argument("--check-render", action="store_true",
                   help="render the command lexicon and measure the real MediaPipe on it")
    p.add_argument("--check-stride", type=int_at_least(1), default=1,
                   help="score every N-th frame in --check-render (all frames are still tracked)")
    p.add_argument("--min-tracking-confidence", type=float_in(0, 1), default=0.5, metavar="P",
                   help="MediaPipe's tracking threshold in --check-render (default 0.5, MediaPipe's "
                        "own default; SignVLA's extractor runs at 0.3)")
    p.add_argument("--camera-blur", action=argparse.BooleanOptionalAction, default=None,
                   help="in --check-render, render through (or without) each signer's camera lens "
                        "blur (Signer.camera_blur; default: the renderer's default, docs/synthetic.md)")


def _stream(args, root: Path) -> dict:
    from signvla.data.synth.streams import generate_stream, write_mp4, write_y4m
    from signvla.data.synth.variation import make_signer

    w, h = args.size
    signer = make_signer(args.signer, args.seed, w, h)
    bank = None
    if args.real_hands:
        from signvla.data.synth.dataset import check_real_hands
        from signvla.data.synth.realhands import HandBank

        check_real_hands(tuple(args.real_hands), args.video)
        bank = HandBank.from_datasets(args.real_hands)
    st = generate_stream(args.stream, signer, seed=args.seed, render=args.video,
                         noise=None if args.noise == "none" else args.noise, real_hands=bank)
    root.mkdir(parents=True, exist_ok=True)
    st.truth.save(root / "stream.npz")
    files = {"landmarks": "stream.npz", "timings": "stream.json"}
    if st.frames is not None:
        write_mp4(st.frames, root / "stream.mp4", fps=st.fps)
        files["video"] = "stream.mp4"
        if args.y4m:
            write_y4m(st.frames, root / "stream.y4m", fps=int(st.fps))
            files["y4m"] = "stream.y4m"
    doc = {"synthetic": True, "glosses": list(st.glosses), "signer": signer.signer_id,
           "left_handed": signer.left_handed, "seed": args.seed, "fps": st.fps,
           "frames": len(st.truth), "segments": st.segments, "files": files,
           "landmark_noise": args.noise}
    if args.real_hands:
        doc["real_hands"] = list(args.real_hands)
    from signvla.files import atomic_write_text

    atomic_write_text(root / "stream.json", json.dumps(doc, indent=1))
    signs = st.sign_segments()
    info(f"synthetic stream of {len(signs)} signs, {len(st.truth)} frames "
         f"({len(st.truth) / st.fps:.1f} s) -> {root}")
    for s in signs:
        info(f"  {s['gloss']:<8} frames {s['start']:>4}-{s['end']:<4} ({s['start_s']:.2f}-{s['end_s']:.2f} s)")
    return {"out": str(root), **doc}


def _check(args, root: Path) -> dict:
    from signvla.data.synth.check import check_render, format_table
    from signvla.data.synth.render import DEFAULT_OPTICS
    from signvla.vocab import COMMAND_SIGNS

    n = args.signers or 2
    summary = check_render(list(COMMAND_SIGNS), list(range(n)), seed=args.seed, reps=args.reps,
                           stride=max(1, args.check_stride),
                           min_tracking_confidence=args.min_tracking_confidence,
                           optics=args.camera_blur,
                           progress=lambda it: progress(it, desc="render check"))
    table = format_table(summary)
    from signvla.files import atomic_write_text

    atomic_write_text(root / "render_check.txt", table + "\n")
    atomic_write_text(root / "render_check.json", json.dumps({"synthetic": True, "signers": n,
                                                        "seed": args.seed,
                                                        "min_tracking_confidence":
                                                            args.min_tracking_confidence,
                                                        "camera_blur": (DEFAULT_OPTICS if args.camera_blur
                                                                        is None else args.camera_blur),
                                                        **summary}, indent=1))
    info(table)
    out = {"out": str(root), "overall": summary["overall"], "files": ["render_check.txt", "render_check.json"]}
    if not summary["overall"]["meets_targets"]:
        out["_exit_code"] = 1
    return out


def cmd_synth(args) -> dict:
    from signvla.data.synth.dataset import DEFAULT_SIGNERS, SynthConfig, generate_dataset

    root = Path(args.out)
    if args.stream is not None and args.check_render:
        raise InputError("choose one of --stream and --check-render")
    if args.real_hands and args.check_render:
        raise InputError("--real-hands changes landmark files; --check-render reads rendered "
                         "video, which keeps the synthetic hands")
    if args.real_hands_p != 1.0 and not args.real_hands:
        raise InputError(f"--real-hands-p {args.real_hands_p} needs --real-hands DATASET")
    # an option of one mode given for another would be ignored: say so
    for flag, given, mode, on in (
            ("--check-stride", args.check_stride != 1, "--check-render", args.check_render),
            ("--min-tracking-confidence", args.min_tracking_confidence != 0.5, "--check-render",
             args.check_render),
            ("--camera-blur", args.camera_blur is not None, "--check-render", args.check_render),
            ("--signer", args.signer != 0, "--stream", args.stream is not None),
            ("--y4m", args.y4m, "--stream --video", args.stream is not None and args.video)):
        if given and not on:
            raise InputError(f"{flag} applies with {mode}")
    if args.stream is not None:
        if args.real_hands_p != 1.0:
            raise InputError(f"--real-hands-p {args.real_hands_p} applies to data sets; a "
                             f"--stream gets real hands throughout")
        return _stream(args, root)
    if args.check_render:
        return _check(args, root)
    w, h = args.size
    cfg = SynthConfig(vocab=args.vocab, signers=args.signers or DEFAULT_SIGNERS, reps=args.reps,
                      seed=args.seed, video=args.video, noise=args.noise, width=w, height=h,
                      real_hands=tuple(args.real_hands), real_hands_p=args.real_hands_p)
    res = generate_dataset(root, cfg, progress=lambda it: progress(it, desc="synth"))
    c = res["counts"]
    info(f"synthetic data set: {res['samples']} samples ({res['generated']} new, {res['kept']} kept) "
         f"of {res['glosses']} glosses by {res['signers']} signers; train/val/test "
         f"{c['train']}/{c['val']}/{c['test']} -> {root}")
    return res
