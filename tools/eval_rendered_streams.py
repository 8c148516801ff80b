#!/usr/bin/env python
"""Score live recognizers on RENDERED synthetic-signer video read by the real MediaPipe: the
commands the demo and `signvla evaluate-e2e` sign, by held-out signers (ids >= 100).

    .venv/bin/python tools/eval_rendered_streams.py --cache runs/eval_rendered \\
        --checkpoint signs [--checkpoint other.pt ...] [--episodes 1]

The frames are rendered and read by MediaPipe once (the extractor's defaults, as the demo runs
it) and cached as landmark files in --cache, so checkpoints compare on identical inputs in
seconds; the scoring replays those landmarks through the same SignPipeline the demo uses
(landmarks -> features -> sliding window -> live buffer -> YES session), so a checkpoint that
reads a cached stream here reads the video in the demo. Streams: the demo's own (PICK BUTTER
PUT IN BASKET YES, signer 100, seed 0) and, for every signable task of --suite, the stream
`evaluate-e2e` renders for episode e (signer 100 + e, seed e).

A measurement probe, not a command: it imports only signvla's public names (run it with the
project's environment, where signvla is installed) and is smoke-tested by
tests/test_tools.py on a cache of ground-truth landmarks.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def streams(suite: str, episodes: int, first_signer: int = 100) -> list[dict]:
    """The streams to score; ``first_signer`` < 100 signs them with training-side signers (the
    live recipe's validation signers 40..43 for model selection; their names say so, so one
    cache never mixes the two)."""
    from signvla.app.scenario import command_task, task_glosses
    from signvla.language.scenes import get_scene

    tag = "" if first_signer == 100 else f"-s{first_signer}"
    demo = get_scene("object").task(command_task("object", ["PICK", "BUTTER", "PUT", "IN", "BASKET"]))
    out = [{"name": f"demo{tag}", "scene": "object", "glosses": "PICK BUTTER PUT IN BASKET YES",
            "signer": first_signer, "seed": 0, "want": demo.instruction}]
    for t in get_scene(suite).signable_tasks:
        for ep in range(episodes):
            out.append({"name": f"{suite}-task{t.task_id}-ep{ep}{tag}", "scene": suite,
                        "glosses": " ".join([*task_glosses(suite, t.task_id), "YES"]),
                        "signer": first_signer + ep, "seed": ep, "want": t.instruction})
    return out


def render(cache: Path, items: list[dict], optics: bool | None = None, via_mp4: bool = False) -> None:
    from signvla.landmarks.extractors import make_extractor
    from signvla.recognition.streamdata import read_rendered_stream

    cache.mkdir(parents=True, exist_ok=True)
    ex = None
    for it in items:
        path = cache / f"{it['name']}.npz"
        if path.exists():
            continue
        ex = ex or make_extractor("hands")
        seq = read_rendered_stream(it["glosses"], it["signer"], it["seed"], 0, ex, it["name"],
                                   optics=optics, via_mp4=via_mp4)
        seq.meta["extractor"] = ex.name
        seq.save(path)
        print(f"{path}: {it['glosses']} (hands in {seq.present.any(axis=1).mean():.0%} of "
              f"{len(seq)} frames)", file=sys.stderr, flush=True)
    if ex is not None:
        ex.close()


def score(cache: Path, items: list[dict], checkpoint: str) -> dict:
    from signvla.landmarks.sequence import LandmarkSequence
    from signvla.language.session import ControlSession
    from signvla.recognition.predict import load_recognizer
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer(checkpoint, threads=1)
    rows = []
    for it in items:
        seq = LandmarkSequence.load(cache / f"{it['name']}.npz")
        pipe = SignPipeline(None, rec, get_preset("live"), ControlSession(it["scene"]),
                            aspect=seq.aspect)
        pipe.process_sequence(seq)
        cur = pipe.session.current
        got = cur.instruction if cur else None
        want = it["want"]
        glosses = [c.gloss for c in pipe.commits]
        rows.append({"name": it["name"], "signed": it["glosses"], "read": " ".join(glosses),
                     "exact": glosses == it["glosses"].split(), "instruction": got,
                     "right": got == want, "wrong": got is not None and got != want})
    return {"checkpoint": checkpoint, "right": sum(r["right"] for r in rows),
            "wrong": sum(r["wrong"] for r in rows), "exact": sum(r["exact"] for r in rows),
            "total": len(rows), "rows": rows}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="runs/eval_rendered")
    ap.add_argument("--suite", default="object")
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--checkpoint", action="append", default=[])
    ap.add_argument("--first-signer", type=int, default=100,
                    help="episode e (and the demo stream) is signed by synthetic signer "
                         "FIRST + e (default 100: the held-out evaluation signers; 40: the live "
                         "recipe's validation signers 40..43, for choosing between models)")
    ap.add_argument("--json", metavar="FILE", help="also write the scores here")
    ap.add_argument("--camera-blur", action=argparse.BooleanOptionalAction, default=None,
                    help="render through (or without) the signers' camera lens blur (default: the "
                         "renderer's default); a cache holds one choice, so name the cache for it")
    ap.add_argument("--mp4", action="store_true",
                    help="encode each stream as MP4 and decode it before MediaPipe reads it, as "
                         "`signvla stream --source clip.mp4` does")
    args = ap.parse_args()
    if not (args.first_signer >= 0 and args.first_signer + args.episodes <= 200):
        ap.error(f"--first-signer {args.first_signer} with --episodes {args.episodes}: signers "
                 f"must lie in 0..199")
    from signvla.errors import InputError
    from signvla.recognition.predict import resolve_checkpoint

    for ck in args.checkpoint:  # a bad name fails now, not after minutes of rendering
        try:
            resolve_checkpoint(ck)
        except InputError as exc:
            ap.error(f"--checkpoint {ck}: {exc}")
    items = streams(args.suite, args.episodes, args.first_signer)
    render(Path(args.cache), items, args.camera_blur, args.mp4)
    results = []
    for ck in args.checkpoint:
        res = score(Path(args.cache), items, ck)
        results.append(res)
        print(f"\n{ck}: right instruction {res['right']}/{res['total']}, wrong {res['wrong']}, "
              f"exact glosses {res['exact']}/{res['total']}")
        for r in res["rows"]:
            mark = "ok " if r["right"] else ("BAD" if r["wrong"] else " - ")
            print(f"  {mark} {r['name']:<18} {r['signed']!r:<44} -> {r['read']!r}")
    if args.json:
        from signvla.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
