"""``signvla train | evaluate | ablate | recognize``.

Only argparse and light modules at import time; torch and matplotlib load when a command runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from signvla.argtypes import int_at_least
from signvla.console import info, warn
from signvla.errors import InputError
from signvla.recognition.handedness import LEFT_HANDED_HELP
from signvla.recognition.predict import DEFAULT_CHECKPOINT, checkpoint_help

# The paper's Table I (top-1 / top-5 %), keyed by vocabulary size.
PAPER_TABLE1: dict[tuple[str, int], tuple[str, float, float]] = {
    ("lstm", 200): ("LSTM (200-word)", 25.93, 60.36),
    ("lstm", 33): ("LSTM (LIBERO)", 34.72, 75.35),
    ("attn-lstm", 200): ("Attn-LSTM (200-word)", 67.01, 89.23),
    ("attn-lstm", 33): ("Attn-LSTM (LIBERO)", 88.89, 96.53),
}
MODEL_LABEL = {"lstm": "LSTM", "attn-lstm": "Attn-LSTM"}


# ---- shared options ------------------------------------------------------------------------
def _add_train_options(p: argparse.ArgumentParser) -> None:
    from signvla.recognition.train import PRESETS

    g = p.add_argument_group("training (override the preset)")
    g.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="named training recipe (default: %(default)s; 'paper' = only the paper's "
                        "augmentations)")
    g.add_argument("--vocab", default="auto",
                   help="vocabulary: commands, commands+idle, alphabet, alphabet+idle, or auto "
                        "(= the data set's glosses; default)")
    g.add_argument("--epochs", type=int, help="maximum epochs")
    g.add_argument("--batch-size", type=int, help="clips per step")
    g.add_argument("--lr", type=float, help="peak learning rate")
    g.add_argument("--hidden", type=int, help="LSTM hidden units per direction")
    g.add_argument("--layers", type=int, help="stacked LSTM layers")
    g.add_argument("--bidirectional", action=argparse.BooleanOptionalAction, default=None,
                   help="bidirectional LSTM")
    g.add_argument("--dropout", type=float, help="dropout before the classifier")
    g.add_argument("--patience", type=int, help="early-stopping patience (epochs)")
    g.add_argument("--seed", type=int_at_least(0), help="random seed (default 0)")
    g.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    g.add_argument("--restart", action="store_true",
                   help="ignore an existing resume file / finished checkpoint and train anew")


def _config(args: argparse.Namespace, model: str | None = None):
    from signvla.recognition.train import get_preset

    return get_preset(args.preset).with_overrides(
        model=model if model is not None else getattr(args, "model", None), epochs=args.epochs,
        batch_size=args.batch_size, lr=args.lr, hidden=args.hidden, layers=args.layers,
        bidirectional=args.bidirectional, dropout=args.dropout, patience=args.patience,
        seed=args.seed, threads=args.threads)


def _load_data(paths: list[str], vocab_name: str, mirror: bool):
    from signvla.recognition.data import (
        dataset_fingerprint,
        load_clips,
        merge_clips,
        open_dataset,
        resolve_vocab,
    )

    dss = [open_dataset(p) for p in paths]
    vocab = resolve_vocab(dss, vocab_name)
    sets = {sp: merge_clips([load_clips(d, sp, vocab, mirror=mirror and sp == "train")
                             for d in dss]) for sp in ("train", "val", "test")}
    data_id = "+".join(dataset_fingerprint(d) for d in dss)
    return dss, vocab, sets, data_id


def _data_meta(dss: list, sets: dict) -> dict[str, Any]:
    from signvla.recognition.data import generation_record, is_synthetic

    return {"data": {"paths": [str(Path(d.root).resolve()) for d in dss],
                     "synthetic": [is_synthetic(d) for d in dss],
                     "generated": [generation_record(d) for d in dss],
                     "counts": {sp: len(cs) for sp, cs in sets.items()},
                     "signers": {sp: sorted({s.participant for s in cs.samples})
                                 for sp, cs in sets.items()}},
            "synthetic": any(is_synthetic(d) for d in dss)}


# ---- train ---------------------------------------------------------------------------------
def add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, nargs="+", metavar="DIR",
                   help="data set folder(s) with splits.csv (several are merged)")
    p.add_argument("--out", required=True, metavar="CKPT", help="checkpoint file to write (.pt)")
    p.add_argument("--model", choices=("attn-lstm", "lstm"), default=None,
                   help="architecture (default: the preset's, attn-lstm)")
    _add_train_options(p)
    p.add_argument("--report", metavar="DIR",
                   help="after training, evaluate on the test split and write the report here")


def _check_replaceable(out: str) -> None:
    """``--out`` may replace an earlier checkpoint, never another file (a video or a data file
    named by mistake): that one is refused before training."""
    from signvla.recognition.checkpoint import read_header

    p = Path(out)
    if not p.is_file():
        return
    try:
        read_header(p)
    except InputError:
        raise InputError(f"--out {out} exists and is not a SignVLA checkpoint; it would be "
                         f"replaced: give another --out") from None


def cmd_train(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.recognition.train import fit

    cfg = _config(args)
    _check_replaceable(args.out)
    dss, vocab, sets, data_id = _load_data(args.data, args.vocab, cfg.augment.mirror_p > 0)
    info(f"training {cfg.model} on {len(sets['train'])} train / {len(sets['val'])} val clips, "
         f"vocabulary {vocab.name!r} ({len(vocab)} classes), preset {args.preset!r}")
    res = fit(sets["train"], sets["val"], vocab, cfg, args.out, data_id=data_id,
              meta=_data_meta(dss, sets), resume=not args.restart)
    m = res.metrics
    info(f"best val top-1 {100 * m['val_top1']:.2f} %  top-5 {100 * m['val_top5']:.2f} % "
         f"(epoch {m['best_epoch'] + 1}) -> {args.out}")
    out = {"ok": True, **res.to_dict(), "vocab": vocab.name, "model": cfg.model}
    if args.report and len(sets["test"]):
        out["test"] = _evaluate_and_report(args.out, sets["test"], args.report,
                                           synthetic=_data_meta(dss, {})["synthetic"])
    return out


# ---- evaluate ------------------------------------------------------------------------------
def _evaluate_and_report(ckpt: str, clips, report: str | None, title: str = "",
                         synthetic: bool | None = None, left_handed: bool = False
                         ) -> dict[str, Any]:
    from signvla.recognition.evaluate import evaluate_clips, table2, write_report
    from signvla.recognition.predict import load_recognizer

    rec = load_recognizer(ckpt, left_handed=left_handed)
    ev = evaluate_clips(rec, clips)
    res = {**ev.to_dict(), "checkpoint": str(rec.path), "model": rec.kind,
           "vocab": rec.vocab.name}
    if synthetic is not None:
        res["synthetic"] = synthetic
        if synthetic:
            title = f"{title or rec.kind} [SYNTHETIC data]"
    info(f"{title or rec.kind}: top-1 {ev.top1:.2f} %  top-5 {ev.top5:.2f} %  "
         f"({ev.samples} test samples, signers {', '.join(ev.signers[:6])})")
    info(table2(ev.per_class))
    if ev.per_signer and 1 < len(ev.per_signer) <= 12:
        info("per signer: " + ", ".join(f"{r['signer']} {r['top1']:.1f} % ({r['correct']}/"
                                        f"{r['total']})" for r in ev.per_signer))
    from signvla.recognition.ood import check_clip, summarize, summary_warnings

    res["ood"] = summarize([check_clip(rec, f) for f in clips.features])
    if res["ood"]["statistics"] == "none":
        info("out-of-distribution check: no statistics (the checkpoint stores no training "
             "feature statistics)")
    for w in summary_warnings(res["ood"]):
        warn(w)
    if report:
        res["files"] = write_report(report, res, rec.vocab.glosses,
                                    title or f"{rec.kind} on {rec.vocab.name}")
        info(f"report written to {report}/ (report.json, table2.md, per_class.csv, confusion.png)")
    return res


def add_evaluate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, metavar="DIR", help="data set folder with splits.csv")
    p.add_argument("--checkpoint", required=True, metavar="CKPT",
                   help=checkpoint_help(None))
    p.add_argument("--split", default="test", choices=("train", "val", "test", "all"),
                   help="split to evaluate, or all of them (default: %(default)s)")
    p.add_argument("--report", metavar="DIR",
                   help="write report.json, table2.md, per_class.csv, confusion.png here")
    p.add_argument("--left-handed", action="store_true",
                   help=LEFT_HANDED_HELP)


def cmd_evaluate(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.recognition.data import load_clips, merge_clips, open_dataset
    from signvla.recognition.predict import checkpoint_vocab, resolve_checkpoint

    path = resolve_checkpoint(args.checkpoint)
    vocab = checkpoint_vocab(path)
    ds = open_dataset(args.data)
    splits = ("train", "val", "test") if args.split == "all" else (args.split,)
    clips = merge_clips([load_clips(ds, sp, vocab) for sp in splits])
    if not len(clips):
        raise InputError(f"{args.data}: split {args.split!r} has no samples in vocabulary "
                         f"{vocab.name!r}")
    from signvla.recognition.data import is_synthetic

    res = _evaluate_and_report(str(path), clips, args.report, synthetic=is_synthetic(ds),
                               left_handed=args.left_handed)
    res["split"] = args.split
    res["left_handed"] = args.left_handed
    # clips whose videos extraction could not read are not in the numbers: say how many
    res["unreadable_videos"] = sorted(ds.unreadable_videos())
    return {"ok": True, **res}


# ---- ablate --------------------------------------------------------------------------------
def add_ablate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, nargs="+", metavar="DIR",
                   help="one data set folder per vocabulary setting (e.g. the 33 signs, 200 words)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for checkpoints, reports and table1.md (rerun resumes)")
    p.add_argument("--models", nargs="+", default=["lstm", "attn-lstm"],
                   choices=("lstm", "attn-lstm"), help="models to compare (default: both)")
    _add_train_options(p)


def table1(rows: list[dict[str, Any]]) -> str:
    """The paper's Table I layout (Model | Top-1 | Top-5) with the paper's figures beside ours."""
    w = max(24, max(len(r["label"]) for r in rows) + 2)
    head = f"{'Model':<{w}} {'Top-1':>7} {'Top-5':>7}   | {'paper row':<22} {'Top-1':>7} {'Top-5':>7}"
    lines = [head, "-" * len(head)]
    for kind in ("lstm", "attn-lstm"):
        for r in [r for r in rows if r["model"] == kind]:
            ref = PAPER_TABLE1.get((kind, r["classes"]))
            refs = (f"{ref[0]:<22} {ref[1]:>7.2f} {ref[2]:>7.2f}" if ref
                    else f"{'(no paper row)':<22} {'-':>7} {'-':>7}")
            lines.append(f"{r['label']:<{w}} {r['top1']:>7.2f} {r['top5']:>7.2f}   | {refs}")
    return "\n".join(lines)


def cmd_ablate(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.files import atomic_write_text
    from signvla.recognition.train import fit

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    base = _config(args, model="attn-lstm")
    for data in args.data:
        dss, vocab, sets, data_id = _load_data([data], args.vocab, base.augment.mirror_p > 0)
        if not len(sets["test"]):
            raise InputError(f"{data}: no test split to evaluate on")
        setting = f"{vocab.name}-{len(vocab)}"
        synthetic = bool(_data_meta(dss, {})["synthetic"])
        for kind in args.models:
            cfg = _config(args, model=kind)
            ckpt = out / setting / f"{kind}.pt"
            label = f"{MODEL_LABEL[kind]} ({vocab.name}, {len(vocab)}{', SYNTHETIC' if synthetic else ''})"
            info(f"== {label}: training on {data}")
            fit(sets["train"], sets["val"], vocab, cfg, ckpt, data_id=data_id,
                meta=_data_meta(dss, sets), resume=not args.restart)
            res = _evaluate_and_report(str(ckpt), sets["test"], str(out / setting / kind), label,
                                       synthetic=synthetic)
            rows.append({"label": label, "model": kind, "vocab": vocab.name,
                         "synthetic": synthetic,
                         "classes": len(vocab), "data": str(data), "top1": res["top1"],
                         "top5": res["top5"], "test_samples": res["samples"],
                         "test_signers": res["signers"], "checkpoint": str(ckpt)})
    text = table1(rows)
    atomic_write_text(out / "table1.md", "Top-1 / top-5 accuracy (%) on the test split, "
                 "next to the paper's Table I (the paper's figures are on real ASL Citizen "
                 "signers; data here may be synthetic: see each row's data set)\n\n```\n"
                 + text + "\n```\n")
    atomic_write_text(out / "ablation.json", json.dumps(rows, indent=1) + "\n")
    info("\n" + text)
    return {"ok": True, "rows": rows, "table1": str(out / "table1.md")}


# ---- recognize -----------------------------------------------------------------------------
def add_recognize_args(p: argparse.ArgumentParser) -> None:
    from signvla.recognition.predict import LANDMARK_INPUTS

    p.add_argument("clip", metavar="CLIP", help=f"a video file, an image folder, {LANDMARK_INPUTS}")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, metavar="CKPT",
                   help=checkpoint_help())
    p.add_argument("--top", type=int, default=5, help="how many classes to list (default 5)")
    p.add_argument("--extractor", default="hands", choices=("hands", "holistic"),
                   help="MediaPipe solution for videos (default: %(default)s)")
    p.add_argument("--mirrored", action="store_true",
                   help="the video or landmark file is selfie-mirrored (flipped left-right)")
    p.add_argument("--left-handed", action="store_true",
                   help=LEFT_HANDED_HELP)
    p.add_argument("--hand", choices=("left", "right"), default="right",
                   help="whose hand one-hand (63-value) .npy vectors hold (default: %(default)s)")
    p.add_argument("--image-size", metavar="WxH",
                   help="the camera's frame size for a landmark file that stores none (e.g. "
                        "1280x720; default: read at aspect 1); docs/landmarks.md")


def cmd_recognize(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.recognition.predict import load_clip, load_recognizer

    if args.top < 1:
        raise InputError(f"--top must be >= 1, got {args.top}")
    from signvla.recognition.predict import is_landmark_input

    if args.extractor != "hands" and is_landmark_input(args.clip):
        raise InputError(f"--extractor applies to videos; {args.clip} holds landmarks already")
    if args.hand != "right" and not str(args.clip).endswith(".npy") and \
            not (Path(args.clip).is_dir() and any(Path(args.clip).glob("*.npy"))):
        raise InputError(f"--hand applies to one-hand .npy vectors; {args.clip} is not one")
    size = None
    if args.image_size is not None:
        from signvla.data.adapters.common import frame_size
        from signvla.recognition.predict import is_landmark_input

        size = frame_size(args.image_size)
        if size is None:
            raise InputError(f"--image-size must be WxH (e.g. 1280x720), got {args.image_size!r}")
        if not is_landmark_input(args.clip):
            raise InputError(f"--image-size applies to landmark files; {args.clip} is read by "
                             f"MediaPipe, which knows its frame size")
    rec = load_recognizer(args.checkpoint, left_handed=args.left_handed)
    seq = load_clip(args.clip, args.extractor, args.mirrored, args.hand)
    if size is not None:
        if seq.image_size[0] > 0 and seq.image_size[1] > 0 and seq.image_size != size:
            warn(f"{args.clip} stores its frame size {seq.image_size[0]}x{seq.image_size[1]}; "
                 f"--image-size {size[0]}x{size[1]} is ignored")
        else:
            seq.image_size = size
    counts = seq.hand_counts()
    if counts["hands0"] == counts["frames"]:
        raise InputError(f"{args.clip}: no hand was detected in any of its {counts['frames']} "
                         f"frames; nothing to recognize")
    from signvla.recognition.ood import check_clip

    feats = rec.spec.compute(seq)
    ood = check_clip(rec, feats)
    probs = rec.predict_features(feats)
    top = rec.top_k(probs, args.top)
    for i, (g, p) in enumerate(top, 1):
        info(f"{i}. {g:<10} {100 * p:6.2f} %")
    if ood.statistics == "none":
        info("out-of-distribution check: no statistics (the checkpoint stores no training "
             "feature statistics)")
    for w in ood.warnings():
        warn(w)
    return {"ok": True, "clip": str(args.clip), "checkpoint": str(rec.path),
            "gloss": top[0][0], "confidence": top[0][1],
            "top": [{"gloss": g, "prob": p} for g, p in top], "frames": counts,
            "convention": seq.meta.get("convention"), "ood": ood.to_dict(),
            "image_size": list(seq.image_size), "left_handed": args.left_handed}
