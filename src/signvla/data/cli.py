"""``signvla dataset KIND ROOT --out DIR``: a real corpus -> a SignVLA dataset folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from signvla.console import info
from signvla.errors import InputError


def add_dataset_args(p: argparse.ArgumentParser) -> None:
    from signvla.data.adapters import ADAPTERS

    kinds = "; ".join(f"{k}: {h}" for k, (_, h) in ADAPTERS.items())
    p.add_argument("kind", metavar="KIND", help=f"corpus layout ({kinds})")
    p.add_argument("root", type=Path, metavar="ROOT", help="where the corpus lies")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    p.add_argument("--vocab", default="commands",
                   help="keep these glosses: a vocabulary name (commands = the paper's 33 signs, "
                        "alphabet, ...), 'all', or a comma-separated list (default: commands)")
    p.add_argument("--gloss-map", metavar="FILE",
                   help="JSON object or 2-column CSV mapping upstream glosses to ours (wins first)")
    p.add_argument("--exact-glosses", action="store_true",
                   help="do not fold variant digits (APPLE1 stays APPLE1)")
    p.add_argument("--splits", choices=("keep", "signer"),
                   help="keep the corpus's splits or make signer-disjoint ones (default: keep for "
                        "asl-citizen, signer for the others)")
    p.add_argument("--fractions", default="0.64,0.16,0.20",
                   help="train,val,test signer fractions when making splits")
    p.add_argument("--seed", type=int, default=0, help="seed of the signer shuffle")
    p.add_argument("--link", choices=("symlink", "copy", "none"), default="symlink",
                   help="put clips into OUT/videos as symlinks (default), copies, or refer to "
                        "them where they are")
    p.add_argument("--limit-per-gloss", type=int, help="keep at most N clips per gloss")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate to record for GISLR clips")
    p.add_argument("--mirrored", action="store_true",
                   help="gislr, npy: recordings were selfie-mirrored (swap hands, flip x)")
    p.add_argument("--csv", help="gislr: the clip table, if not ROOT/train.csv")
    p.add_argument("--hand", choices=("left", "right"), default="right",
                   help="npy: which hand 63-value one-hand vectors are (default: right)")
    p.add_argument("--clip-frames", type=int, default=16,
                   help="npy: frames per clip in a flat GLOSS/FRAME.npy folder (default 16)")
    p.add_argument("--keep-implausible", action="store_true",
                   help="npy: keep sequences that are not MediaPipe output (augmented copies)")
    p.add_argument("--signer-ranges", metavar="NAME:FIRST-LAST,...",
                   help="npy: the sequence numbers each signer recorded (e.g. "
                        "alex:0-29,danial:30-59); makes the splits signer-disjoint and leaves "
                        "out sequences outside every range")
    p.add_argument("--image-size", default="keep", metavar="keep|estimate|WxH",
                   help="landmark files the corpus stores without a frame size (npy, gislr): "
                        "keep them so (read at aspect 1), estimate the camera's aspect from the "
                        "data set's hands, or give the size (e.g. 1280x720); default: keep")
    p.add_argument("--signer-pattern",
                   help="folder: regex with a (?P<signer>...) group matched at the file name start")


def cmd_dataset(args: argparse.Namespace) -> dict:
    from signvla.data.adapters import DEFAULT_SPLITS, AdapterConfig, convert, load_gloss_map

    if args.kind not in DEFAULT_SPLITS:
        from signvla.data.adapters import ADAPTERS

        raise InputError(f"unknown dataset kind {args.kind!r}; choose one of: {', '.join(ADAPTERS)}")
    import math

    try:
        fractions = tuple(float(x) for x in args.fractions.split(","))
        if not all(math.isfinite(f) and f >= 0 for f in fractions):
            raise ValueError
    except ValueError:
        raise InputError(f"--fractions must be three numbers >= 0 like 0.64,0.16,0.20, got "
                         f"{args.fractions!r}") from None
    # an option of one layout given for another would be ignored: say so
    for flag, given, kinds in (("--csv", args.csv is not None, ("gislr",)),
                               ("--mirrored", args.mirrored, ("gislr", "npy")),
                               ("--hand", args.hand != "right", ("npy",)),
                               ("--clip-frames", args.clip_frames != 16, ("npy",)),
                               ("--keep-implausible", args.keep_implausible, ("npy",))):
        if given and args.kind not in kinds:
            raise InputError(f"{flag} applies to the {' and '.join(kinds)} layout"
                             f"{'s' if len(kinds) > 1 else ''}, not {args.kind!r}")
    kw = {}
    if args.signer_pattern:
        kw["signer_pattern"] = args.signer_pattern
    if args.signer_ranges is not None:
        if args.kind != "npy":
            raise InputError(f"--signer-ranges applies to the npy layout, not {args.kind!r}")
        from signvla.data.adapters.common import parse_signer_ranges

        kw["signer_ranges"] = parse_signer_ranges(args.signer_ranges)
    try:
        config = AdapterConfig(
            vocabulary=args.vocab, gloss_map=load_gloss_map(args.gloss_map),
            strip_variants=not args.exact_glosses,
            splits=args.splits or DEFAULT_SPLITS[args.kind],
            fractions=fractions,  # type: ignore[arg-type]
            seed=args.seed, link=args.link, limit_per_gloss=args.limit_per_gloss, fps=args.fps,
            mirrored=args.mirrored, csv=args.csv, hand=args.hand, clip_frames=args.clip_frames,
            keep_implausible=args.keep_implausible, image_size=args.image_size, **kw)
    except (KeyError, ValueError) as exc:
        raise InputError(str(exc).strip('"')) from None
    rep = convert(args.kind, args.root, args.out, config)
    info(f"{rep['kind']}: {rep['samples']} clips of {rep['glosses']} glosses from "
         f"{rep['signers']} signers -> {rep['out']}/splits.csv "
         f"(train {rep['per_split']['train']}, val {rep['per_split']['val']}, "
         f"test {rep['per_split']['test']}; signer-disjoint: {rep['signer_disjoint']})")
    if rep["image_size"].get("files"):
        info(f"frame size {rep['image_size']['image_size'][0]}x{rep['image_size']['image_size'][1]}"
             f" written into {rep['image_size']['files']} landmark files "
             f"({rep['image_size']['source']})")
    if rep.get("missing_glosses"):
        info(f"not found in the corpus: {', '.join(rep['missing_glosses'])}")
    if rep["kind"] not in ("gislr", "npy"):
        info(f"next: signvla extract --dataset {rep['out']}")
    rep["ok"] = True
    return rep
