"""Recognition speed: one T=32 window at batch 1 (latency), and training seconds per epoch.

    .venv/bin/python benchmarks/bench_recognition.py [--quick] [--threads N]

Latency is measured for the whole ``Recognizer.predict_proba`` path (input checks, torch
forward, softmax) and, side by side in the same run, for the bare ``model(x, mask)`` forward,
so the ratio is the overhead of the seam. A mixture of two live-size models (gate + expert of
the command signs, rule ``poe``, ``expert_glosses="commands"``; docs/training.md, "Two
checkpoints read as one") is timed beside one of them, so its cost per window is a ratio from
one run. Training time is one epoch over a 921-clip training
set (the paper's train split size) of toy SYNTHETIC clips (``signvla.recognition.toydata``),
with the default augmentation, plus the validation pass over 224 clips.
Target from issue 4: median latency <= 2 ms on this CPU.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np


def _latency(fn, reps: int, warmup: int = 30) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1000.0)
    ts.sort()
    return {"median_ms": statistics.median(ts), "p95_ms": ts[int(0.95 * (len(ts) - 1))],
            "min_ms": ts[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions, one epoch")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="torch thread counts to measure latency with (default 1 2)")
    ap.add_argument("--train-threads", type=int, default=1,
                    help="torch threads for the training measurement (default 1)")
    args = ap.parse_args()

    import torch

    from signvla.features import FEATURES_V1
    from signvla.recognition.data import ClipSet
    from signvla.recognition.models import ModelConfig, build_model, count_parameters
    from signvla.recognition.predict import TorchRecognizer
    from signvla.recognition.sequence import to_window
    from signvla.recognition.toydata import toy_clip
    from signvla.recognition.train import fit, get_preset
    from signvla.vocab import get_vocabulary

    vocab = get_vocabulary("commands+idle")
    rng = np.random.default_rng(0)
    feats = FEATURES_V1.compute(toy_clip(3, rng, length=45))
    w, m = to_window(feats)
    reps = 200 if args.quick else 1000
    models = {
        "attn-lstm h128 bi (default)": ModelConfig(kind="attn-lstm", num_classes=len(vocab)),
        "attn-lstm h64 bi (embedded)": ModelConfig(kind="attn-lstm", num_classes=len(vocab),
                                                   hidden=64),
        "lstm h128 bi (baseline)": ModelConfig(kind="lstm", num_classes=len(vocab)),
    }
    lat_rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name, cfg in models.items():
            torch.manual_seed(0)
            model = build_model(cfg).eval()
            rec = TorchRecognizer(model, vocab, 32)
            xt, mt = torch.from_numpy(w[None]), torch.from_numpy(m[None])

            def bare(model=model, xt=xt, mt=mt):
                with torch.inference_mode():
                    model(xt, mt)

            full = _latency(lambda rec=rec: rec.predict_proba(w, m), reps)
            raw = _latency(bare, reps)
            lat_rows.append({"model": name, "threads": threads, "params": count_parameters(model),
                             "predict_median_ms": round(full["median_ms"], 3),
                             "predict_p95_ms": round(full["p95_ms"], 3),
                             "forward_median_ms": round(raw["median_ms"], 3),
                             "overhead_ratio": round(full["median_ms"] / raw["median_ms"], 3)})

    # a mixture of two live-size models against one of them, side by side
    from signvla.recognition.mixture import MixtureRecognizer

    live = get_vocabulary("signs+idle")
    mix_rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        recs = []
        for seed in (0, 1):
            torch.manual_seed(seed)
            cfg = ModelConfig(kind="attn-lstm", num_classes=len(live), hidden=64)
            recs.append(TorchRecognizer(build_model(cfg).eval(), live, 32))
        mix = MixtureRecognizer(recs[0], recs[1], "poe", expert_glosses="commands")
        one = _latency(lambda r=recs[0]: r.predict_proba(w, m), reps)
        two = _latency(lambda r=mix: r.predict_proba(w, m), reps)
        mix_rows.append({"threads": threads, "one_model_median_ms": round(one["median_ms"], 3),
                         "mixture_median_ms": round(two["median_ms"], 3),
                         "mixture_p95_ms": round(two["p95_ms"], 3),
                         "ratio": round(two["median_ms"] / one["median_ms"], 3)})

    # training time per epoch on 921 train / 224 val toy clips (33 classes), one torch thread
    # (the training default: more threads thrash when the CPU is shared)
    torch.set_num_threads(args.train_threads)
    n_train, n_val, c = 921, 224, 33
    train_rng = np.random.default_rng(1)

    def clips(n: int) -> ClipSet:
        labels = np.arange(n) % c
        seqs = [toy_clip(int(y), train_rng) for y in labels]
        from signvla.data.dataset import Sample

        samples = [Sample(participant="toy", video="", gloss=vocab.glosses[y]) for y in labels]
        return ClipSet([FEATURES_V1.compute(s) for s in seqs], labels.astype(np.int64), samples,
                       [FEATURES_V1.compute(s.mirrored()) for s in seqs])

    t0 = time.perf_counter()
    tr, va = clips(n_train), clips(n_val)
    feat_s = time.perf_counter() - t0
    import tempfile
    from pathlib import Path

    epochs = 1 if args.quick else 3
    train_rows = []
    v33 = get_vocabulary("commands")
    for kind in ("attn-lstm", "lstm"):
        cfg = get_preset("default").with_overrides(model=kind, epochs=epochs, patience=99,
                                                   threads=args.train_threads)
        with tempfile.TemporaryDirectory() as d:
            res = fit(tr, va, v33, cfg, Path(d) / "m.pt")
        train_rows.append({"model": f"{kind} h128 bi", "epochs": epochs,
                           "threads": args.train_threads,
                           "seconds_per_epoch": round(res.metrics["seconds_per_epoch"], 2),
                           "train_clips": n_train, "val_clips": n_val})

    print(f"\nRecognition benchmark on {platform.processor() or platform.machine()}, "
          f"torch {torch.__version__}, {reps} reps")
    print(f"{'model':<30} {'thr':>3} {'params':>8} {'predict med':>12} {'p95':>7} "
          f"{'forward med':>12} {'ratio':>6}")
    for r in lat_rows:
        print(f"{r['model']:<30} {r['threads']:>3} {r['params']:>8} "
              f"{r['predict_median_ms']:>10.3f}ms {r['predict_p95_ms']:>5.2f}ms "
              f"{r['forward_median_ms']:>10.3f}ms {r['overhead_ratio']:>6.2f}")
    print("\nlive-size mixture (gate + command expert, poe) against one live-size model")
    for r in mix_rows:
        print(f"  threads {r['threads']}: one {r['one_model_median_ms']:.3f} ms, mixture "
              f"{r['mixture_median_ms']:.3f} ms (p95 {r['mixture_p95_ms']:.2f}), "
              f"ratio {r['ratio']:.2f}")
    print(f"\ntraining ({n_train} train + {n_val} val toy SYNTHETIC clips, default augmentation, "
          f"threads {args.train_threads}; features for all clips took {feat_s:.1f} s once)")
    for r in train_rows:
        print(f"{r['model']:<30} {r['seconds_per_epoch']:>8.2f} s/epoch (median of {r['epochs']})")
    print(json.dumps({"bench": "recognition", "latency": lat_rows, "mixture": mix_rows,
                      "training": train_rows,
                      "feature_seconds": round(feat_s, 2), "target_median_ms": 2.0}))


if __name__ == "__main__":
    main()
