"""A plain folder of clips: ``ROOT/GLOSS/clip.mp4`` (the sub-folder name is the gloss), or a
flat folder ``ROOT/clip.mp4`` whose file names hold the gloss (:func:`flat_gloss`). Landmark
files (pose-format ``.pose``, SignVLA ``.npz``) may stand in for the videos: they fill the
``Landmarks file`` column directly, so ``signvla evaluate`` reads ``.pose`` recordings without
any extraction.

A signer id is read from each file name with ``signer_pattern`` (default: the part before the
first ``_`` or ``-`` when it holds a number, e.g. ``p07_apple_3.mp4`` -> ``p07``), and signer-disjoint splits are made
from it. A folder whose file names carry no signer cannot be split by signer; each clip is then
its own "signer" and the report says ``signer_disjoint: false``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from signvla.console import warn
from signvla.data.adapters.common import AdapterConfig, GlossMapper, finish, place_video
from signvla.data.dataset import Sample
from signvla.errors import InputError
from signvla.sources import VIDEO_EXTENSIONS

#: landmark files a folder may hold instead of videos (no extraction needed)
LANDMARK_EXTENSIONS = (".pose", ".npz")
_CLIP_EXTENSIONS = tuple(VIDEO_EXTENSIONS) + LANDMARK_EXTENSIONS


def flat_gloss(name: str, signer_match: re.Match | None) -> str:
    """The gloss in a flat folder's file name: the first run of letters after the signer id
    (``p07_apple_3.mp4`` -> ``apple``, ``apple_03.mp4`` -> ``apple``, ``07-book.mp4`` ->
    ``book``)."""
    rest = name[signer_match.end():] if signer_match else name
    m = re.search(r"[A-Za-z]+", Path(rest).stem)
    return m.group(0) if m else ""


def convert(root: Path, out: Path, config: AdapterConfig) -> dict[str, Any]:
    from dataclasses import replace

    root = Path(root)
    if not root.is_dir():
        raise InputError(f"folder not found: {root}")
    pat = re.compile(config.signer_pattern)
    mapper = GlossMapper(config)
    samples: list[Sample] = []
    found: list[tuple[Path, str, str, str]] = []  # (clip, its place under videos/, signer, gloss)
    named = 0
    gloss_dirs = sorted(d for d in root.iterdir() if d.is_dir() and d.resolve() != out.resolve())
    flat = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in _CLIP_EXTENSIONS)
    if not gloss_dirs and not flat:
        raise InputError(f"{root} has no GLOSS/ sub-folders and no videos (expected "
                         f"ROOT/GLOSS/clip.mp4 or ROOT/GLOSS_*.mp4)")
    groups: list[tuple[str | None, list[Path]]] = [
        (d.name, sorted(p for p in d.iterdir() if p.is_file()
                        and p.suffix.lower() in _CLIP_EXTENSIONS)) for d in gloss_dirs]
    if not gloss_dirs:
        groups = [(None, flat)]  # a flat folder: the gloss is in each file name
    for dname, videos in groups:
        gloss = mapper(dname) if dname is not None else None
        if dname is not None and gloss is None:
            continue
        for v in videos:
            m = pat.match(v.name)
            g = gloss if dname is not None else mapper(flat_gloss(v.name, m))
            if g is None or not mapper.admit(g):
                continue
            if m:
                signer = m.groupdict().get("signer") or (m.group(1) if m.groups() else m.group(0))
                named += 1
            else:
                signer = f"clip:{dname or ''}/{v.stem}"
            rel = f"{dname}/{v.name}" if dname is not None else f"{g}/{v.name}"
            found.append((v, rel, str(signer), g))
    # the splits need 3 signers: know that before a single clip is linked into OUT
    signers = sorted({f[2] for f in found})
    if found and len(signers) < 3:
        raise InputError(f"only {len(signers)} signer(s) ({', '.join(signers[:5])}) among "
                         f"{len(found)} clips: signer-disjoint splits need at least 3")
    for v, rel, signer, g in found:
        placed = place_video(v, out, rel, config.link)
        if v.suffix.lower() in LANDMARK_EXTENSIONS:  # .pose / .npz: already landmarks
            samples.append(Sample(participant=signer, video="", gloss=g, landmarks=placed))
        else:
            samples.append(Sample(participant=signer, video=placed, gloss=g))
    by_name = bool(samples) and named == len(samples)
    if samples and not by_name:
        warn(f"{len(samples) - named} of {len(samples)} file names carry no signer id "
             f"(pattern {config.signer_pattern!r}); their splits are not signer-disjoint")
    rep = finish("folder", root, out, samples, mapper, replace(config, splits="signer"),
                 {"signers_from_file_names": named})
    rep["signer_disjoint"] = by_name
    return rep
