#!/usr/bin/env python
"""Train the live (streaming) recognizer on windows cut from continuous SYNTHETIC signing.

    .venv/bin/python scripts/train_live_model.py [--vocab signs+idle] [--streams 400]
        [--out src/signvla/assets/checkpoints/signs+idle.pt] [--epochs 14]

Windows are labelled the way the stability buffer needs them (a sign right after it ends, IDLE
otherwise; see signvla.recognition.streamdata). Training signers 0..39, validation signers
40..43; the end-to-end evaluation uses signers from 100 up, so every number reported on those
is on signers the model never saw. Resumes after a kill (signvla.recognition.train.fit).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vocab", default="signs+idle")
    ap.add_argument("--streams", type=int, default=400, help="training streams")
    ap.add_argument("--val-streams", type=int, default=60)
    ap.add_argument("--epochs", type=int, default=14)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="src/signvla/assets/checkpoints/signs+idle.pt")
    ap.add_argument("--noise", default="mediapipe", help="tracking-noise preset of the signer")
    ap.add_argument("--mp-dir", nargs="*", default=[],
                    help="folders of MediaPipe-read rendered streams (scripts/render_mp_streams.py)"
                         " to mix into training")
    ap.add_argument("--mp-repeat", type=int, default=4,
                    help="how many times each MediaPipe window is repeated in the training set")
    ap.add_argument("--mp-val-dir", nargs="*", default=[],
                    help="MediaPipe-read rendered streams of validation signers (40..43) to add to "
                         "the validation set, so early stopping also watches rendered video")
    ap.add_argument("--init", help="fine-tune from this checkpoint instead of a fresh model")
    ap.add_argument("--lr", type=float, default=2e-3, help="peak learning rate")
    args = ap.parse_args()

    from signvla.recognition.augment import AugmentConfig
    from signvla.recognition.streamdata import StreamWindowConfig, build_stream_clipset
    from signvla.recognition.train import TrainConfig, fit
    from signvla.vocab import get_vocabulary

    vocab = get_vocabulary(args.vocab)
    wcfg = StreamWindowConfig(idle_stride=6, sign_stride=2)
    train = build_stream_clipset(vocab, args.streams, list(range(40)), seed=args.seed,
                                 noise=args.noise, config=wcfg, desc="train streams")
    val = build_stream_clipset(vocab, args.val_streams, list(range(40, 44)), seed=args.seed + 1,
                               noise=args.noise, config=wcfg, split="val", desc="val streams")
    if args.mp_dir:
        from signvla.recognition.data import merge_clips
        from signvla.recognition.streamdata import mediapipe_stream_clipset

        mp = mediapipe_stream_clipset(vocab, args.mp_dir, config=wcfg)
        print(f"{len(mp)} windows from {len(args.mp_dir)} MediaPipe stream folder(s), "
              f"x{args.mp_repeat}", file=sys.stderr)
        train = merge_clips([train] + [mp] * max(1, args.mp_repeat))
    if args.mp_val_dir:
        from signvla.recognition.data import merge_clips
        from signvla.recognition.streamdata import mediapipe_stream_clipset

        mv = mediapipe_stream_clipset(vocab, args.mp_val_dir, config=wcfg)
        val = merge_clips([val, mv])
    print(f"{len(train)} training windows, {len(val)} validation windows", file=sys.stderr)
    # No temporal crops: a window's end is what its label is about.
    aug = AugmentConfig(crop_p=0.0, mirror_p=0.0, swap_p=0.1, hand_drop_p=0.2)
    cfg = TrainConfig(hidden=args.hidden, epochs=args.epochs, patience=4, augment=aug,
                      seed=args.seed, lr=args.lr)
    meta = {"synthetic": True, "live": True, "streams": args.streams,
            "window_labels": wcfg.__dict__, "noise": args.noise,
            "recipe": "scripts/train_live_model.py"}
    data_id = (f"live-{args.vocab}-{args.streams}-{args.val_streams}-{args.seed}-{args.noise}"
               f"-mp{len(args.mp_dir)}x{args.mp_repeat}-mpval{len(args.mp_val_dir)}")
    meta["mediapipe_streams"] = [str(d) for d in args.mp_dir]
    meta["mediapipe_val_streams"] = [str(d) for d in args.mp_val_dir]
    if args.init:
        meta["fine_tuned_from"] = str(args.init)
    res = fit(train, val, vocab, cfg, args.out, data_id=data_id, meta=meta, init=args.init)
    print(res.metrics if hasattr(res, "metrics") else res, file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
