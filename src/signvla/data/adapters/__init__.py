"""Dataset adapters: real sign-language corpora in their upstream layouts -> the dataset contract.

``KIND`` names (``signvla dataset KIND ROOT --out DIR``): ``asl-citizen``, ``wlasl``, ``gislr``,
``folder``, ``npy``. Each adapter's module docstring describes the exact upstream layout it reads.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from signvla.data.adapters.common import AdapterConfig, load_gloss_map, normalize_gloss

ADAPTERS: dict[str, tuple[str, str]] = {
    "asl-citizen": ("signvla.data.adapters.asl_citizen", "ASL Citizen: splits/{train,val,test}.csv + videos/"),
    "wlasl": ("signvla.data.adapters.wlasl", "WLASL: WLASL_v0.3.json + videos/{video_id}.mp4"),
    "gislr": ("signvla.data.adapters.gislr", "Kaggle GISLR: train.csv + Holistic landmark parquet files"),
    "folder": ("signvla.data.adapters.folder", "a folder of GLOSS/clip.mp4 or a flat folder of "
               "GLOSS_*.mp4 / *_GLOSS.mp4 clips"),
    "npy": ("signvla.data.adapters.npy", "per-frame MediaPipe vectors GLOSS/SEQ/FRAME.npy "
            "(1662, 258, 170, 126 or 63 values)"),
}

# Split handling when the user does not choose: keep corpora's signer-disjoint splits (ASL
# Citizen); make signer-disjoint ones where the corpus has none or they share signers.
DEFAULT_SPLITS = {"asl-citizen": "keep", "wlasl": "signer", "gislr": "signer", "folder": "signer",
                  "npy": "signer"}


def convert(kind: str, root: str | Path, out: str | Path,
            config: AdapterConfig | None = None) -> dict[str, Any]:
    """Run adapter ``kind`` on ``root``, writing the dataset to ``out``; the report dict."""
    if kind not in ADAPTERS:
        raise KeyError(f"unknown dataset kind {kind!r}; choose one of: {', '.join(ADAPTERS)}")
    mod = importlib.import_module(ADAPTERS[kind][0])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return mod.convert(Path(root), out, config or AdapterConfig(splits=DEFAULT_SPLITS[kind]))


__all__ = ["ADAPTERS", "AdapterConfig", "DEFAULT_SPLITS", "convert", "load_gloss_map",
           "normalize_gloss"]


_VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")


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
        if {"path", "participant_id", "sequence_id", "sign"} <= {h.strip() for h in head.split(",")}:
            return "gislr"
    if (root / "train_landmark_files").is_dir():
        return "gislr"
    children = sorted(d for d in root.iterdir() if d.is_dir())[:20]
    for d in children:
        if next(d.glob("*.npy"), None) or next(d.glob("*/*.npy"), None):
            return "npy"
    if any(f.suffix.lower() in _VIDEO_SUFFIXES for f in root.iterdir() if f.is_file()) or any(
            f.suffix.lower() in _VIDEO_SUFFIXES for d in children for f in d.iterdir()):
        return "folder"
    return None


def convert_hint(root: str | Path) -> str:
    """``" (it looks like ...: convert it with 'signvla dataset KIND ROOT --out DIR')"`` where
    :func:`guess_kind` recognises the layout, else the generic advice."""
    kind = guess_kind(root)
    if kind is None:
        return "(create one with 'signvla synth' or 'signvla dataset')"
    what = {"npy": "the per-frame .npy layout", "folder": "a folder of sign videos"}.get(
        kind, ADAPTERS[kind][1].split(":")[0])
    return f"(it looks like {what}: convert it with 'signvla dataset {kind} {root} --out DIR')"
