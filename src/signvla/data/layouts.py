"""Which upstream corpus layout a folder is in: what an error names when a raw corpus is given
where a converted data set goes. Apart from the adapters (signvla.data.adapters) because the
data set reader names it too, and the adapters build on that reader."""

from __future__ import annotations

from pathlib import Path

from signvla.sources import VIDEO_EXTENSIONS

#: adapter kind -> what its layout is called in messages
LAYOUT_NAMES = {"asl-citizen": "ASL Citizen", "wlasl": "WLASL", "gislr": "Kaggle GISLR",
                "npy": "the per-frame .npy layout", "folder": "a folder of sign videos"}

#: the columns of a Kaggle GISLR ``train.csv`` (signvla.data.adapters.gislr reads them)
GISLR_CSV_COLUMNS = ("path", "participant_id", "sequence_id", "sign")


def guess_kind(root: str | Path) -> str | None:
    """The adapter whose upstream layout ``root`` looks like (a few cheap file checks), or
    None: what an error names when a raw corpus is passed where a converted data set goes."""
    root = Path(root)
    if not root.is_dir():
        return None
    if (root / "splits" / "train.csv").is_file():
        return "asl-citizen"
    if any(root.glob("WLASL_v*.json")):
        return "wlasl"
    for c in sorted(root.glob("*.csv"))[:8]:
        try:
            with open(c, encoding="utf-8", errors="replace") as f:
                head = f.readline()
        except OSError:
            continue
        if set(GISLR_CSV_COLUMNS) <= {h.strip() for h in head.split(",")}:
            return "gislr"
    if (root / "train_landmark_files").is_dir():
        return "gislr"
    children = sorted(d for d in root.iterdir() if d.is_dir())[:20]
    for d in children:
        if next(d.glob("*.npy"), None) or next(d.glob("*/*.npy"), None):
            return "npy"
    if any(f.suffix.lower() in VIDEO_EXTENSIONS for f in root.iterdir() if f.is_file()) or any(
            f.suffix.lower() in VIDEO_EXTENSIONS for d in children for f in d.iterdir()):
        return "folder"
    return None


def convert_hint(root: str | Path) -> str:
    """``" (it looks like ...: convert it with 'signvla dataset KIND ROOT --out DIR')"`` where
    :func:`guess_kind` recognises the layout, else the generic advice."""
    kind = guess_kind(root)
    if kind is None and Path(root).is_dir() and next(Path(root).glob("*.npy"), None):
        return (f"(it holds one take's per-frame .npy vectors: read it with 'signvla recognize "
                f"{root}', or convert the folder above its gloss folders with 'signvla dataset "
                f"npy')")
    if kind is None:
        return "(create one with 'signvla synth' or 'signvla dataset')"
    what = LAYOUT_NAMES[kind]
    return f"(it looks like {what}: convert it with 'signvla dataset {kind} {root} --out DIR')"


__all__ = ["GISLR_CSV_COLUMNS", "LAYOUT_NAMES", "convert_hint", "guess_kind"]
