#!/usr/bin/env python
"""How well does the aspect estimate of signvla.landmarks.aspect find the frame aspect of real
MediaPipe recordings whose frame size IS known (``.pose`` files carry it)?

    .venv/bin/python tools/check_aspect.py FILE.pose [FILE.pose ...]

For each recording: its true aspect, the estimate with the palm reference ratio measured on
the *other* recordings (leave-one-out: the recording never calibrates itself), the error, and
the estimate with the shipped PALM_RATIO. docs/landmarks.md ("Files without a frame size")
ran it on the 8 MediaPipe test recordings of github:sign-language-processing/pose at commit
7a36fcfab24c6cf137dfad1e5d00b3854fc6c1d5 (src/python/tests/data/*.pose and
src/js/pose_viewer/src/sample-data/example.pose).

A measurement probe, not a command (it imports only signvla's public names); smoke-tested by
tests/test_tools.py.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from signvla.landmarks import aspect as A
from signvla.landmarks.pose_format import read_pose


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", help=".pose recordings with their frame size")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    recs = {}
    for f in args.files:
        try:
            seq = read_pose(f)
        except Exception as exc:  # a probe: name the file and go on
            print(f"skip {f}: {exc}", file=sys.stderr)
            continue
        if min(seq.image_size) <= 0:
            print(f"skip {f}: no frame size", file=sys.stderr)
            continue
        recs[f] = seq
    # per hand-frame palm width / length at each recording's true aspect
    ratios = {f: A.palm_ratios(A.hand_frames([s]), s.aspect) for f, s in recs.items()}
    ratios = {f: r for f, r in ratios.items() if len(r)}
    recs = {f: recs[f] for f in ratios}
    rows = []
    for f, seq in recs.items():
        others = [r for g, r in ratios.items() if g != f]
        if not others:
            continue
        ref = float(np.median(np.concatenate(others)))
        loo = A.estimate_aspect([seq], min_frames=1, palm_ratio=ref)
        shipped = A.estimate_aspect([seq], min_frames=1)
        if loo is None or shipped is None:
            continue
        rows.append({"file": f, "size": list(seq.image_size), "true": round(seq.aspect, 4),
                     "estimate": round(loo.aspect, 4), "hand_frames": loo.frames,
                     "error_pct": round(100 * (loo.aspect / seq.aspect - 1), 1),
                     "reference": round(ref, 4), "estimate_shipped_ratio": round(shipped.aspect, 4)})
    pooled = float(np.median(np.concatenate(list(ratios.values())))) if ratios else float("nan")
    if args.json:
        print(json.dumps({"ok": True, "pooled_palm_ratio": pooled, "recordings": rows}))
    else:
        for r in rows:
            print(f"{r['file']}: {r['size'][0]}x{r['size'][1]} true {r['true']:.3f} estimate "
                  f"{r['estimate']:.3f} ({r['hand_frames']} hand-frames, {r['error_pct']:+.0f} %)"
                  f"; with PALM_RATIO {A.PALM_RATIO}: {r['estimate_shipped_ratio']:.3f}")
        print(f"pooled palm ratio at the true aspects: {pooled:.3f} (PALM_RATIO {A.PALM_RATIO})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
