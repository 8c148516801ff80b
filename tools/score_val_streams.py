#!/usr/bin/env python
"""Score live recognizers commit by commit on the live recipe's VALIDATION streams: random gloss
scripts signed by the validation signers (synthetic 40..43, never a test signer), landmark-only
with MediaPipe-like tracking noise, read through the same SignPipeline the demo uses.

    .venv/bin/python tools/score_val_streams.py --checkpoint signs [--checkpoint other.pt ...]

Why: the live recipe picks its epoch by window-level validation top-1, while what a user gets is
the committed gloss sequence; the 12 test commands of tests/test_live_model.py and the 11
rendered streams of tools/eval_rendered_streams.py are too few to rank models that are close
(docs/training.md, "The live model and real STOP"). Prints, per checkpoint, the gloss error
rate (Levenshtein distance between script and commits over the script length, in %) and how
many streams were read exactly. The defaults are the shipped recipe's validation streams
(``LiveRecipe().val_streams`` of seed ``LiveRecipe().seed + 1``); ``--render-val DIR`` renders
streams of the same validation signers through the lens and reads them with the real
MediaPipe (what ``render_mp_streams`` writes), ``--rendered DIR`` scores such renders: where
live models differ most.

A measurement probe, not a command (it imports only signvla's public names); smoke-tested by
tests/test_tools.py.
"""

from __future__ import annotations

import argparse
import json
import sys


def val_streams(n: int, seed: int, noise: str) -> list[tuple[list[str], object]]:
    """(script, landmark sequence) of ``n`` validation streams, as the live recipe draws them."""
    from signvla.recognition.recipes import LIVE_VAL_SIGNERS
    from signvla.recognition.streamdata import random_streams
    from signvla.vocab import get_vocabulary

    return [(script, st.truth) for _, script, st in
            random_streams(get_vocabulary("signs+idle"), n, list(LIVE_VAL_SIGNERS), seed, noise)]


def validation_render_recipe():
    """The live recipe's render step pointed at its validation signers (40..43) instead of its
    training signers: command and letter scripts through the lens, as the training renders
    are, with seeds of their own (the shipped recipe's render jobs use 11, 12 and 14)."""
    from dataclasses import replace

    from signvla.recognition.recipes import LIVE_VAL_SIGNERS, LiveRecipe, RenderJob

    first, n = LIVE_VAL_SIGNERS[0], len(LIVE_VAL_SIGNERS)
    return replace(LiveRecipe(real=()), looks=("lens",), render=(
        RenderJob("VA", "commands+idle", 24, first, n, 21),
        RenderJob("VL", "alphabet+idle", 6, first, n, 24)))


def rendered_streams(folders: list[str]) -> list[tuple[list[str], object]]:
    """(script, landmark sequence) of the rendered streams in ``folders``: what the real
    MediaPipe read off rendered video (``render_mp_streams``; ``meta.glosses`` is the script)."""
    from pathlib import Path

    from signvla.landmarks.sequence import LandmarkSequence

    paths = sorted(p for d in folders for p in Path(d).glob("stream_*.npz"))
    if not paths:
        raise SystemExit(f"error: no rendered streams (stream_*.npz) in {', '.join(folders)}")
    out = []
    for p in paths:
        seq = LandmarkSequence.load(p)
        script = seq.meta.get("glosses")
        if not isinstance(script, list):
            raise SystemExit(f"error: {p} has no meta.glosses (not written by render_mp_streams)")
        out.append(([str(g) for g in script], seq))
    return out


def score(streams: list, checkpoint: str) -> dict:
    from signvla.language.session import ControlSession
    from signvla.language.spelling import edit_distance
    from signvla.recognition.predict import load_recognizer
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer(checkpoint, threads=1)
    rows = []
    for script, seq in streams:
        pipe = SignPipeline(None, rec, get_preset("live"), ControlSession("object"),
                            aspect=seq.aspect)
        pipe.process_sequence(seq)
        got = [c.gloss for c in pipe.commits]
        errors = edit_distance(script, got, limit=len(script) + len(got) + 1)
        rows.append({"signed": " ".join(script), "read": " ".join(got), "errors": errors})
    glosses = sum(len(r["signed"].split()) for r in rows)
    errors = sum(r["errors"] for r in rows)
    return {"checkpoint": checkpoint, "streams": len(rows), "glosses": glosses,
            "errors": errors, "gloss_error_rate": round(100.0 * errors / max(glosses, 1), 2),
            "exact": sum(r["errors"] == 0 for r in rows), "rows": rows}


def main() -> int:
    from signvla.recognition.recipes import LiveRecipe

    live = LiveRecipe(real=())
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", action="append", default=[], required=True)
    ap.add_argument("--streams", type=int, default=live.val_streams,
                    help="how many validation streams (default: the recipe's, %(default)s)")
    ap.add_argument("--seed", type=int, default=live.seed + 1,
                    help="stream seed (default: the shipped recipe's validation seed, %(default)s)")
    ap.add_argument("--noise", default=live.noise, help="tracking-noise preset (default %(default)s)")
    ap.add_argument("--rendered", action="append", metavar="DIR",
                    help="score the rendered streams in DIR instead (stream_*.npz of "
                         "render_mp_streams, e.g. the validation signers' renders); repeatable")
    ap.add_argument("--render-val", metavar="DIR",
                    help="render the validation signers' streams into DIR first (24 command and "
                         "6 letter scripts through the lens, read by the real MediaPipe; ~5-10 "
                         "min with 2 processes, resumable) and score those")
    ap.add_argument("--json", metavar="FILE", help="also write the scores here")
    args = ap.parse_args()
    if args.streams < 1:
        ap.error(f"--streams must be >= 1, got {args.streams}")
    from signvla.errors import InputError
    from signvla.recognition.predict import resolve_checkpoint

    for ck in args.checkpoint:  # a bad name fails now, not after minutes of rendering
        try:
            resolve_checkpoint(ck)
        except InputError as exc:
            ap.error(f"--checkpoint {ck}: {exc}")
    if args.render_val:
        from signvla.recognition.recipes import render_live_streams

        dirs = render_live_streams(validation_render_recipe(), args.render_val)
        args.rendered = (args.rendered or []) + [str(d) for d in dirs]
    streams = (rendered_streams(args.rendered) if args.rendered
               else val_streams(args.streams, args.seed, args.noise))
    results = []
    for ck in args.checkpoint:
        res = score(streams, ck)
        results.append(res)
        print(f"{ck}: gloss error rate {res['gloss_error_rate']:.1f} % ({res['errors']} of "
              f"{res['glosses']}), exact {res['exact']}/{res['streams']}", flush=True)
    if args.json:
        from signvla.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
