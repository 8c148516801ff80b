"""Real still photos of signs -> SignVLA landmark clips, for held-out evaluation.

Some public sign sets are photos (``Image/GLOSS/N.png``), not videos: each photo becomes a clip of
``--frames`` copies of itself (an image folder of symlinks), read by ``signvla extract``
(MediaPipe Hands, in its video mode as for any clip), and the landmark files are laid out as
``OUT/clips/GLOSS/PREFIX_N.npz`` for ``signvla dataset folder``. A held photo is what
fingerspelling of a static letter looks like to the model: the same hand in every frame, no
movement. Resumable: extract skips the clips already done.

    .venv/bin/python tools/stills_to_clips.py runs/real/grp_stills/Image runs/real/grp_stills_lm \\
        --prefix grp --only A,B,C --frames 16
    signvla dataset folder runs/real/grp_stills_lm/clips --vocab alphabet --out runs/data/grp_letters
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def _key(p: Path):
    return (0, int(p.stem), "") if p.stem.isdigit() else (1, 0, p.stem)


def plan(src: Path, out: Path, frames: int, only: set[str] | None) -> list[tuple[str, Path]]:
    """(gloss, clip folder) for every photo, the clip folders made (symlinks) where missing."""
    if not src.is_dir():
        raise SystemExit(f"error: {src} is not a folder of GLOSS/ image folders")
    jobs = []
    for gdir in sorted(p for p in src.iterdir() if p.is_dir()):
        gloss = gdir.name.strip().upper()
        if only is not None and gloss not in only:
            continue
        for img in sorted((p for p in gdir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                          key=_key):
            clip = out / "frames" / f"{gloss}__{img.stem}"
            if not clip.is_dir():
                tmp = clip.with_name(f".{clip.name}.tmp")
                tmp.mkdir(parents=True, exist_ok=True)
                for k in range(frames):
                    link = tmp / f"{k:03d}{img.suffix.lower()}"
                    if not link.exists():
                        os.symlink(img.resolve(), link)
                tmp.rename(clip)
            jobs.append((gloss, clip))
    if not jobs:
        raise SystemExit(f"error: no images under {src}/GLOSS/"
                         + (f" for {', '.join(sorted(only))}" if only else ""))
    return jobs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="folder of GLOSS/ folders of photos")
    ap.add_argument("out", type=Path, help="output folder (frames/, landmarks/, clips/)")
    ap.add_argument("--frames", type=int, default=16, help="copies of each photo per clip")
    ap.add_argument("--only", default="", help="comma-separated glosses to keep (default all)")
    ap.add_argument("--prefix", default="still", help="file-name prefix of the clips")
    ap.add_argument("--workers", type=int, default=1, help="MediaPipe processes")
    ap.add_argument("--signvla", default=None, help="the signvla command (default: this Python's)")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error(f"--frames must be >= 1, got {args.frames}")
    only = {g.strip().upper() for g in args.only.split(",") if g.strip()} or None
    jobs = plan(args.src, args.out, args.frames, only)
    cmd = ([args.signvla] if args.signvla else [sys.executable, "-m", "signvla.cli"])
    lm = args.out / "landmarks"
    lm.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([*cmd, "extract", *[str(c) for _, c in jobs], "--out", str(lm), "-q",
                        "--workers", str(args.workers), "--json"], capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        return r.returncode
    made = 0
    for gloss, clip in jobs:
        npz = lm / f"{clip.name}.npz"
        if not npz.is_file():
            continue
        dst = args.out / "clips" / gloss / f"{args.prefix}_{clip.name.split('__', 1)[1]}.npz"
        dst.parent.mkdir(parents=True, exist_ok=True)
        if not dst.exists():
            os.symlink(npz.resolve(), dst)
        made += 1
    summary = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}
    print(json.dumps({"photos": len(jobs), "clips": made, "out": str(args.out / "clips"),
                      "failed": summary.get("failed"), "hands0_frames": summary.get("hands0")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
