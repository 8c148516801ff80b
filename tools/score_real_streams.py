#!/usr/bin/env python
"""Score live recognizers on REAL signers' isolated clips played as a live stream: a second
without hands, the clip, a second without hands, through the same SignPipeline (sliding window,
live buffer) the demo and the web app use. Is the clip's sign committed, and is it the only
commit?

    .venv/bin/python tools/score_real_streams.py --data runs/data/asl4 --data runs/data/claira \\
        --checkpoint signs [--checkpoint other.pt ...] [--json FILE]

Why: ``signvla evaluate`` scores a clip by the argmax of one window; what a real user gets
from the live model is a commit, which needs the sign's probability above the buffer's
threshold for 3 frames in a row. A model can be right by argmax on a real clip and still never
commit it (docs/training.md, "Real signers in the live stream"). Clips whose gloss is not in
the checkpoint's vocabulary are left out. The data sets are the converted real sets of
scripts/real_data.sh (never committed).

A measurement probe, not a command (it imports only signvla's public names); smoke-tested by
tests/test_tools.py.
"""

from __future__ import annotations

import argparse
import json
import sys


def padded(seq, pad: int):
    """The clip with ``pad`` hand-less frames before and after it."""
    import numpy as np

    from signvla.landmarks.sequence import LandmarkSequence

    n = len(seq)
    lm = np.zeros((n + 2 * pad, 2, 21, 3), np.float32)
    lm[pad:pad + n] = seq.landmarks
    present = np.zeros((n + 2 * pad, 2), bool)
    present[pad:pad + n] = seq.present
    score = np.zeros((n + 2 * pad, 2), np.float32)
    if seq.score is not None:
        score[pad:pad + n] = seq.score
    return LandmarkSequence(landmarks=lm, present=present, score=score, fps=seq.fps,
                            image_size=seq.image_size, source=seq.source)


def score(data: list[str], checkpoint: str, pad: int, left_handed: bool = False) -> dict:
    from signvla.data.dataset import SignDataset
    from signvla.language.session import ControlSession
    from signvla.recognition.predict import load_recognizer
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer(checkpoint, threads=1, left_handed=left_handed)
    sets = {}
    for d in data:
        ds = SignDataset.open(d)
        per: dict[str, dict[str, int]] = {}
        for s in ds.samples:
            if s.gloss not in rec.vocab.glosses:
                continue
            seq = padded(ds.load(s), pad)
            pipe = SignPipeline(None, rec, get_preset("live"), ControlSession("object"),
                                aspect=seq.aspect)
            pipe.process_sequence(seq)
            got = [c.gloss for c in pipe.commits]
            row = per.setdefault(s.gloss, {"clips": 0, "committed": 0, "only": 0})
            row["clips"] += 1
            row["committed"] += s.gloss in got
            row["only"] += got == [s.gloss]
        sets[d] = per
    return {"checkpoint": checkpoint, "sets": sets}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", action="append", required=True, metavar="DIR",
                    help="a converted data set folder (splits.csv); repeat for several")
    ap.add_argument("--checkpoint", action="append", required=True)
    ap.add_argument("--pad", type=int, default=30,
                    help="hand-less frames before and after each clip (default %(default)s)")
    ap.add_argument("--left-handed", action="store_true",
                    help="read the signers as left-handed (signvla.recognition.handedness)")
    ap.add_argument("--json", metavar="FILE", help="also write the scores here")
    args = ap.parse_args()
    if args.pad < 0:
        ap.error(f"--pad must be >= 0, got {args.pad}")
    from pathlib import Path

    missing = [d for d in args.data if not (Path(d) / "splits.csv").is_file()]
    if missing:
        ap.error(f"--data {missing[0]}: no splits.csv there (convert it with signvla dataset, "
                 f"or bring the real sets in with scripts/real_data.sh)")
    results = []
    for ck in args.checkpoint:
        res = score(args.data, ck, args.pad, args.left_handed)
        results.append(res)
        for d, per in res["sets"].items():
            cells = ", ".join(f"{g} {r['committed']}/{r['clips']}" for g, r in sorted(per.items()))
            n = sum(r["clips"] for r in per.values())
            hit = sum(r["committed"] for r in per.values())
            print(f"{ck} on {d}: committed {hit}/{n} ({cells})", flush=True)
    if args.json:
        from signvla.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
