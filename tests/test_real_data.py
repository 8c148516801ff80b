"""Real public MediaPipe-landmark data (issue 18), where it has been brought in.

Third-party data is never committed. Bring it in with ``git archive`` from a clone (see
docs/datasets.md, "Real public landmark data") into ``$SIGNVLA_REAL_DATA`` (default
``runs/real`` of the checkout):

    asl_tester/   MP_Data of github:Adarsha16/ASL_tester   (per-frame .npy, 170 values)
    gislr/        github:jojangandha-saha/asl_signs_isl    (GISLR parquet + train_new_csv.csv)
    aslai/        github:borisgraudt/asl-ai's data/raw_gestures (63-value frames, A-Z)

Each test skips, saying which folder is missing, where the data is absent (the default CI
machine has none of it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from signvla.data.adapters import AdapterConfig, convert
from signvla.data.dataset import SignDataset
from signvla.features import FEATURES_V1
from signvla.recognition.ood import check_clip
from signvla.recognition.predict import load_recognizer

REAL = Path(os.environ.get("SIGNVLA_REAL_DATA", Path(__file__).resolve().parents[1] / "runs" / "real"))


def need(name: str) -> Path:
    p = REAL / name
    if not p.is_dir():
        pytest.skip(f"real data {p} not present (bring it in as docs/datasets.md says)")
    return p


def test_asl_tester_real_sequences_only(tmp_path):
    root = need("asl_tester")
    rep = convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="APPLE,BOOK,NO,YES"))
    # 30 sequence folders per gloss, the rest jittered copies made by the repo's own script
    assert rep["layouts"] == {"npy-mediapipe-vectors-holistic-reduced": rep["samples"]}
    assert rep["samples"] == 31 and rep["skipped_implausible"] == 4 * 30 - 31
    ds = SignDataset.open(tmp_path / "ds")
    rec = load_recognizer("commands")
    for s in ds.samples[:8]:
        seq = ds.load(s)
        assert seq.meta["convention"]["steps"] == []  # already MediaPipe's convention
        assert check_clip(rec, FEATURES_V1.compute(seq)).ok


def test_gislr_repo_with_its_csv(tmp_path):
    root = need("gislr")
    rep = convert("gislr", root / "asl_dataset_new" / "kaggle" / "new_asl_signs",
                  tmp_path / "ds", AdapterConfig(vocabulary="all", limit_per_gloss=60,
                                                 csv=str(root / "train_new_csv.csv")))
    assert rep["failed"] == 0 and rep["signer_disjoint"] and rep["glosses"] == 2
    ds = SignDataset.open(tmp_path / "ds")
    for sp in ("train", "val", "test"):
        assert {s.gloss for s in ds.split(sp)} == {"HELLO", "THANKYOU"}
    seq = ds.load(ds.samples[0])
    assert np.isfinite(seq.landmarks).all() and seq.present.any()


def test_aslai_fingerspelling_frames(tmp_path):
    root = need("aslai") / "data" / "raw_gestures"
    rep = convert("npy", root, tmp_path / "ds",
                  AdapterConfig(vocabulary="alphabet", mirrored=True, limit_per_gloss=2))
    assert rep["samples"] == 52 and rep["layouts"] == {"npy-mediapipe-vectors-one-hand": 52}
    ds = SignDataset.open(tmp_path / "ds")
    rec = load_recognizer("alphabet")
    reports = [check_clip(rec, FEATURES_V1.compute(ds.load(s))) for s in ds.samples]
    assert all(r.ok for r in reports)
