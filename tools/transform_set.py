"""A copy of a converted data set with every clip's hands changed in one geometric way, for
experiments on what separates real signers (docs/training.md, "Is it the depth of MediaPipe's
z?" and "Is it the hand's roll in the image?").

Two changes, each drawn once per clip (seeded by the clip's landmark path, so a copy is
reproducible and its validation clips stay the same across runs):

* ``--z-scale LO,HI``: z scaled about each hand's wrist by a factor drawn log-uniformly in
  [LO, HI] (LO = HI: one fixed factor, the read-time probe). MediaPipe's z is wrist-relative,
  so this changes how deep the hand looks and nothing else.
* ``--roll DEG``: the hands turned in the image plane about the clip's mean wrist by an angle
  drawn uniformly in [-DEG, DEG] (a camera or wrist rolled), in the aspect-corrected frame;
  z is kept.

The copy keeps the source's ``splits.csv`` (same clips, same splits, same mix), so an arm of
``tools/seed_sweep.py`` can train on it in place of the source:

    .venv/bin/python tools/transform_set.py runs/data/trad_letters runs/data/zr_trad_letters \\
        --z-scale 0.7,3
    .venv/bin/python tools/transform_set.py runs/data/jg_letters /tmp/jg-z0.6 --z-scale 0.6,0.6
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import zlib
from pathlib import Path

import numpy as np

from signvla.data.dataset import SignDataset


def _pair(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: write LO,HI (two numbers)") from None
    if not (0 < lo <= hi) or not math.isfinite(hi):
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 < LO <= HI")
    return lo, hi


def _roll(text: str) -> float:
    try:
        deg = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: write an angle in degrees") from None
    if not 0 <= deg <= 180:
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 <= DEG <= 180")
    return deg


def transform(lm: np.ndarray, present: np.ndarray, aspect: float, rng: np.random.Generator,
              z_scale: tuple[float, float] | None, roll: float | None) -> tuple[np.ndarray, dict]:
    """``(T, 2, 21, 3)`` landmarks changed as the module doc says; (landmarks, what was drawn)."""
    out = lm.astype(np.float64).copy()
    drawn: dict[str, float] = {}
    pres = present.astype(bool)
    if z_scale is not None:
        k = float(np.exp(rng.uniform(np.log(z_scale[0]), np.log(z_scale[1]))))
        wrist_z = out[:, :, :1, 2]
        out[..., 2] = np.where(pres[..., None], wrist_z + k * (out[..., 2] - wrist_z), out[..., 2])
        drawn["z_scale"] = k
    if roll is not None and pres.any():
        a = math.radians(float(rng.uniform(-roll, roll)))
        xy = out[..., :2].copy()
        xy[..., 0] *= aspect  # rotate where x and y have the same unit
        centre = xy[:, :, 0][pres].mean(axis=0)
        c, s = math.cos(a), math.sin(a)
        d = xy - centre
        turned = np.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]], -1)
        turned = turned + centre
        turned[..., 0] /= aspect
        out[..., :2] = np.where(pres[..., None, None], turned, out[..., :2])
        drawn["roll_deg"] = math.degrees(a)
    return out.astype(np.float32), drawn


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="a converted data set (splits.csv + landmark files)")
    ap.add_argument("out", type=Path, help="where the changed copy goes (a new folder)")
    ap.add_argument("--z-scale", type=_pair, metavar="LO,HI",
                    help="scale z about the wrist by a factor log-uniform in [LO, HI] per clip")
    ap.add_argument("--roll", type=_roll, metavar="DEG",
                    help="turn the hands in the image plane by up to DEG degrees per clip")
    ap.add_argument("--seed", type=int, default=0, help="added to each clip's seed (default 0)")
    args = ap.parse_args(argv)
    if args.z_scale is None and args.roll is None:
        ap.error("nothing to change: give --z-scale LO,HI and/or --roll DEG")
    if not (args.src / "splits.csv").is_file():
        ap.error(f"{args.src}: no splits.csv there (not a converted data set)")
    if args.out.exists():
        ap.error(f"{args.out} already exists; remove it or choose another folder")
    ds = SignDataset.open(args.src)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for smp in ds.samples:
        seq = ds.load(smp)
        rng = np.random.default_rng(zlib.crc32(smp.landmarks.encode()) + args.seed)
        seq.landmarks, drawn = transform(seq.landmarks, seq.present, seq.aspect, rng,
                                         args.z_scale, args.roll)
        seq.meta = {**seq.meta, "transform": drawn}
        seq.save(tmp / smp.landmarks)
    shutil.copy(args.src / "splits.csv", tmp / "splits.csv")
    tmp.rename(args.out)
    summary = {"src": str(args.src), "out": str(args.out), "clips": len(ds.samples),
               "z_scale": args.z_scale, "roll": args.roll, "seed": args.seed}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
