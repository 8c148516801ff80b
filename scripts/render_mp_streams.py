#!/usr/bin/env python
"""Render SYNTHETIC-signer streams and read them with the real MediaPipe Hands, for training the
live recognizer on the landmarks it will really see (MediaPipe's misses, handedness flips and
landmark error on rendered hands), not only on the signer's ground truth.

    .venv/bin/python scripts/render_mp_streams.py --out runs/live/mp --streams 12 --first-signer 10

Writes DIR/stream_NNN.npz (MediaPipe landmarks; meta.segments = ground-truth timings).
Resumes: streams already written are skipped. Signers >= 100 are reserved for evaluation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--streams", type=int, default=12)
    ap.add_argument("--first-signer", type=int, default=10)
    ap.add_argument("--signers", type=int, default=12)
    ap.add_argument("--vocab", default="signs+idle")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--camera-blur", action=argparse.BooleanOptionalAction, default=None,
                    help="render through (or without) the signers' camera lens blur (default: the "
                         "renderer's default)")
    ap.add_argument("--mp4", action="store_true",
                    help="encode each stream as MP4 and decode it before MediaPipe reads it")
    args = ap.parse_args()
    if args.first_signer + args.signers > 100:
        raise SystemExit("signers >= 100 are held out for evaluation")

    import numpy as np

    from signvla.landmarks.extractors import make_extractor
    from signvla.recognition.streamdata import random_script, read_rendered_stream
    from signvla.vocab import get_vocabulary

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vocab = get_vocabulary(args.vocab)
    rng = np.random.default_rng(args.seed)
    ex = make_extractor("hands")
    for i in range(args.streams):
        script = random_script(vocab, rng)
        path = out / f"stream_{i:03d}.npz"
        if path.exists():
            continue
        signer = args.first_signer + i % args.signers
        seq = read_rendered_stream(" ".join(script), signer, args.seed, i, ex, f"synthetic:{i}",
                                   optics=args.camera_blur, via_mp4=args.mp4)
        seq.save(path)
        print(f"{path}: {' '.join(script)} (signer {signer}, {len(seq)} frames, "
              f"hands in {seq.present.any(axis=1).mean():.0%})", file=sys.stderr, flush=True)
    ex.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
