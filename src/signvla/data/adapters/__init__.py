"""Dataset adapters: real sign-language corpora in their upstream layouts -> the dataset contract.

``KIND`` names (``signvla dataset KIND ROOT --out DIR``): ``asl-citizen``, ``wlasl``, ``gislr``,
``folder``, ``npy``. Each adapter's module docstring describes the exact upstream layout it reads.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from signvla.data.adapters.common import AdapterConfig, load_gloss_map, normalize_gloss
from signvla.data.layouts import guess_kind
from signvla.files import check_output_kind

ADAPTERS: dict[str, tuple[str, str]] = {
    "asl-citizen": ("signvla.data.adapters.asl_citizen", "ASL Citizen: splits/{train,val,test}.csv + videos/"),
    "wlasl": ("signvla.data.adapters.wlasl", "WLASL: WLASL_v0.3.json + videos/{video_id}.mp4"),
    "gislr": ("signvla.data.adapters.gislr", "Kaggle GISLR: train.csv + Holistic landmark parquet files"),
    "folder": ("signvla.data.adapters.folder", "a folder of GLOSS/clip.mp4 or a flat folder of "
               "GLOSS_*.mp4 / *_GLOSS.mp4 clips"),
    "npy": ("signvla.data.adapters.npy", "per-frame MediaPipe vectors GLOSS/SEQ/FRAME.npy "
            "or whole takes GLOSS/TAKE.npy (1662, 258, 170, 126 or 63 values)"),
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
    check_output_kind(out, "--out", own=("splits.csv",))  # a converted set may be redone
    out.mkdir(parents=True, exist_ok=True)
    return mod.convert(Path(root), out, config or AdapterConfig(splits=DEFAULT_SPLITS[kind]))


__all__ = ["ADAPTERS", "AdapterConfig", "DEFAULT_SPLITS", "convert", "guess_kind", "load_gloss_map",
           "normalize_gloss"]

