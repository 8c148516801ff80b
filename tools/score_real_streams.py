#!/usr/bin/env python
"""Score live recognizers on REAL signers' isolated clips played as a live stream: a second
without hands, the clip, a second without hands, through the same SignPipeline (sliding window,
live buffer) the demo and the web app use. Is the clip's sign committed, and is it the only
commit?

    .venv/bin/python tools/score_real_streams.py --data runs/data/asl4 --data runs/data/claira \\
        --checkpoint signs [--checkpoint other.pt ...] [--split val] [--concat 40] [--json FILE]

With ``--concat N`` each set also gives N *concatenated* streams: 3-5 of its clips of one split
in a row (0-10 hand-less frames between them, seeded), scored by gloss error (edit distance of
the commits to the clips' glosses / their number). Real continuous signing from these signers
does not exist here; their isolated clips one after another are the nearest thing, and they
show what one clip at a time cannot: a held sign committed twice, a sign swallowed by the
next (docs/streaming.md, "The live preset's repeat gap").

Why: ``signvla evaluate`` scores a clip by the argmax of one window; what a real user gets
from the live model is a commit, which needs the sign's probability above the buffer's
threshold for 3 frames in a row. A model can be right by argmax on a real clip and still never
commit it (docs/training.md, "Real signers in the live stream"). Clips whose gloss is not in
the checkpoint's vocabulary are left out. The data sets are the converted real sets of
scripts/real_data.sh (never committed).

With ``--confirm`` each clip is instead played while the session already holds a complete
command (PICK BUTTER PUT IN BASKET, object scene): once while it waits for YES/NO (``wait``: a
YES clip must confirm it, NO discard it, STOP stop; any other clip must do none of the three)
and once while it runs (``exec``: a STOP clip must stop it, no other clip may). That is the
step where a real signer's YES, NO or STOP decides what the robot does. ``--unexpected-weight W``
turns on the buffer's grammar prior there (docs/streaming.md, "A grammar prior").

A measurement probe, not a command (it imports only signvla's public names); smoke-tested by
tests/test_tools.py.
"""

from __future__ import annotations

import argparse
import json
import sys


def padded(seq, pad: int):
    """The clip with ``pad`` hand-less frames before and after it."""
    return joined([seq], [], pad)


def joined(seqs, gaps, pad: int):
    """Clips one after another, ``gaps[i]`` hand-less frames after clip i, ``pad`` before the
    first and after the last (the first clip's frame rate and size)."""
    import numpy as np

    from signvla.landmarks.sequence import LandmarkSequence

    lm, present, score = [], [], []

    def blank(n):
        lm.append(np.zeros((n, 2, 21, 3), np.float32))
        present.append(np.zeros((n, 2), bool))
        score.append(np.zeros((n, 2), np.float32))

    blank(pad)
    for i, seq in enumerate(seqs):
        lm.append(seq.landmarks.astype(np.float32))
        present.append(seq.present.astype(bool))
        score.append(seq.score.astype(np.float32) if seq.score is not None
                     else seq.present.astype(np.float32))
        if i < len(seqs) - 1:
            blank(int(gaps[i]))
    blank(pad)
    return LandmarkSequence(landmarks=np.concatenate(lm), present=np.concatenate(present),
                            score=np.concatenate(score), fps=seqs[0].fps,
                            image_size=seqs[0].image_size,
                            source=seqs[0].source if len(seqs) == 1 else "concatenated clips")


def score(data: list[str], checkpoint: str, pad: int, left_handed: bool = False,
          split: str | None = None, concat: int = 0, seed: int = 0,
          repeat_gap: int | None = None, confirm: bool = False,
          unexpected_weight: float = 1.0) -> dict:
    import random

    from signvla.data.dataset import SignDataset
    from signvla.language.session import ControlSession
    from signvla.language.spelling import edit_distance
    from signvla.recognition.predict import load_recognizer
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset
    from signvla.vocab import IDLE

    rec = load_recognizer(checkpoint, threads=1, left_handed=left_handed)
    overrides = {"unexpected_weight": unexpected_weight}
    if repeat_gap is not None:
        overrides["repeat_gap"] = repeat_gap
    buffer = get_preset("live", **overrides)

    def commits(seq):
        pipe = SignPipeline(None, rec, buffer, ControlSession("object"),
                            aspect=seq.aspect)
        pipe.process_sequence(seq)
        return [c.gloss for c in pipe.commits]

    if confirm:
        return {"checkpoint": checkpoint, "split": split, "repeat_gap": buffer.repeat_gap,
                "unexpected_weight": unexpected_weight,
                "confirm": _confirm_probes(data, rec, buffer, pad, split)}
    sets, cats = {}, {}
    for d in data:
        ds = SignDataset.open(d)
        samples = [s for s in ds.samples
                   if s.gloss in rec.vocab.glosses and (split is None or s.split == split)]
        per: dict[str, dict[str, int]] = {}
        for s in samples:
            got = commits(padded(ds.load(s), pad))
            row = per.setdefault(s.gloss, {"clips": 0, "committed": 0, "only": 0, "wrong": 0})
            row["clips"] += 1
            row["committed"] += s.gloss in got
            row["only"] += got == ([] if s.gloss == IDLE else [s.gloss])
            row["wrong"] += any(g != s.gloss for g in got)
        sets[d] = per
        signs = [s for s in samples if s.gloss != IDLE]
        if concat and signs:
            rng = random.Random(seed)
            err = n = exact = 0
            for _ in range(concat):
                pick = rng.sample(signs, min(len(signs), rng.randint(3, 5)))
                gaps = [rng.randint(0, 10) for _ in pick]
                want = [s.gloss for s in pick]
                got = commits(joined([ds.load(s) for s in pick], gaps, pad))
                e = edit_distance(want, got, limit=len(want) + len(got) + 1)
                err, n, exact = err + e, n + len(want), exact + (e == 0)
            cats[d] = {"streams": concat, "glosses": n, "errors": err, "exact": exact,
                       "gloss_error": err / n}
    return {"checkpoint": checkpoint, "split": split, "repeat_gap": buffer.repeat_gap,
            "sets": sets, "concatenated": cats}


PROBE_COMMAND = ("PICK", "BUTTER", "PUT", "IN", "BASKET")


def _outcome(events) -> dict[str, bool]:
    from signvla.language.session import Discarded, InstructionConfirmed, Stop

    return {"confirmed": any(isinstance(e, InstructionConfirmed) for e in events),
            "discarded_by_no": any(isinstance(e, Discarded) and e.reason == "NO" for e in events),
            "discarded": any(isinstance(e, Discarded) for e in events),
            "stopped": any(isinstance(e, Stop) for e in events)}


def probe_is_right(gloss: str, state: str, o: dict[str, bool]) -> bool:
    """What the clip must do in the probe's state (see the module docstring)."""
    if state == "exec":
        return o["stopped"] == (gloss == "STOP")
    if gloss == "YES":
        return o["confirmed"] and not o["stopped"]
    if gloss == "NO":
        return o["discarded_by_no"] and not o["confirmed"]
    if gloss == "STOP":
        return o["stopped"]
    return not (o["confirmed"] or o["discarded"] or o["stopped"])


def _confirm_probes(data, rec, buffer, pad: int, split) -> dict:
    from signvla.data.dataset import SignDataset
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline

    out: dict = {}
    for d in data:
        ds = SignDataset.open(d)
        per: dict[str, dict[str, dict[str, int]]] = {"wait": {}, "exec": {}}
        for s in ds.samples:
            if s.gloss not in rec.vocab.glosses or (split is not None and s.split != split):
                continue
            seq = padded(ds.load(s), pad)
            for state in ("wait", "exec"):
                session = ControlSession("object")
                session.feed_all([(g, -5.0) for g in PROBE_COMMAND])
                if state == "exec":
                    session.feed("YES", -4.0)
                pipe = SignPipeline(None, rec, buffer, session, aspect=seq.aspect)
                pipe.process_sequence(seq)
                o = _outcome(pipe.events)
                row = per[state].setdefault(s.gloss, {"clips": 0, "right": 0, "confirmed": 0,
                                                      "discarded": 0, "stopped": 0})
                row["clips"] += 1
                row["right"] += probe_is_right(s.gloss, state, o)
                for k in ("confirmed", "discarded", "stopped"):
                    row[k] += o[k]
        out[d] = per
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", action="append", required=True, metavar="DIR",
                    help="a converted data set folder (splits.csv); repeat for several")
    ap.add_argument("--checkpoint", action="append", required=True)
    ap.add_argument("--pad", type=int, default=30,
                    help="hand-less frames before and after each clip (default %(default)s)")
    ap.add_argument("--left-handed", action="store_true",
                    help="read the signers as left-handed (signvla.recognition.handedness)")
    ap.add_argument("--split", choices=("train", "val", "test"),
                    help="only the clips of this split (default: every clip)")
    ap.add_argument("--concat", type=int, default=0, metavar="N",
                    help="also score N streams per set of 3-5 clips in a row (default 0: none)")
    ap.add_argument("--seed", type=int, default=0, help="which clips --concat joins")
    ap.add_argument("--repeat-gap", type=int, metavar="STEPS",
                    help="the live buffer's repeat_gap for this run (default: the live "
                         "preset's), to compare buffers on the same clips")
    ap.add_argument("--confirm", action="store_true",
                    help="play each clip at the confirmation step instead: while a complete "
                         "command waits for YES/NO, and while it runs (see above)")
    ap.add_argument("--unexpected-weight", type=float, default=1.0, metavar="W",
                    help="the buffer's grammar prior while a command waits, 0..1 (default 1: "
                         "off, as shipped)")
    ap.add_argument("--json", metavar="FILE", help="also write the scores here")
    args = ap.parse_args()
    if args.pad < 0:
        ap.error(f"--pad must be >= 0, got {args.pad}")
    if args.concat < 0:
        ap.error(f"--concat must be >= 0, got {args.concat}")
    if not 0.0 <= args.unexpected_weight <= 1.0:
        ap.error(f"--unexpected-weight must be in [0, 1], got {args.unexpected_weight}")
    if args.repeat_gap is not None and args.repeat_gap < 0:
        ap.error(f"--repeat-gap must be >= 0, got {args.repeat_gap}")
    from pathlib import Path

    missing = [d for d in args.data if not (Path(d) / "splits.csv").is_file()]
    if missing:
        ap.error(f"--data {missing[0]}: no splits.csv there (convert it with signvla dataset, "
                 f"or bring the real sets in with scripts/real_data.sh)")
    results = []
    for ck in args.checkpoint:
        res = score(args.data, ck, args.pad, args.left_handed, args.split, args.concat,
                    args.seed, args.repeat_gap, args.confirm, args.unexpected_weight)
        results.append(res)
        for d, per in res.get("confirm", {}).items():
            for state, rows in per.items():
                right = sum(r["right"] for r in rows.values())
                n = sum(r["clips"] for r in rows.values())
                false_yes = sum(r["confirmed"] for g, r in rows.items() if g != "YES")
                cells = ", ".join(f"{g} {r['right']}/{r['clips']}" for g, r in sorted(rows.items()))
                print(f"{ck} on {d}, {state} (weight {args.unexpected_weight:g}): right "
                      f"{right}/{n}, false confirmations {false_yes} ({cells})", flush=True)
        for d, per in res.get("sets", {}).items():
            cells = ", ".join(f"{g} {r['committed']}/{r['clips']}" for g, r in sorted(per.items()))
            n = sum(r["clips"] for r in per.values())
            hit = sum(r["committed"] for r in per.values())
            wrong = sum(r["wrong"] for r in per.values())
            print(f"{ck} on {d}: committed {hit}/{n}, a wrong commit in {wrong} ({cells})",
                  flush=True)
            cat = res.get("concatenated", {}).get(d)
            if cat:
                print(f"{ck} on {d}, {cat['streams']} concatenated streams: gloss error "
                      f"{100 * cat['gloss_error']:.1f} % ({cat['errors']} of {cat['glosses']}), "
                      f"{cat['exact']} exact", flush=True)
    if args.json:
        from signvla.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
