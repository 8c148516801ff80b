"""Kaggle "Google - Isolated Sign Language Recognition" (GISLR): ``train.csv`` + parquet files.

``train.csv`` has ``path, participant_id, sequence_id, sign``; each parquet file (one clip) has
rows ``frame, row_id, type, landmark_index, x, y, z`` with ``type`` in face (468), left_hand
(21), pose (33), right_hand (21) - MediaPipe Holistic output, NaN where a part was not found.
These are landmarks already, so they become LandmarkSequence files directly (no video, no
re-extraction): slot 0 = ``left_hand``. Holistic names hands by the body, so they are the
signer's hands for an un-mirrored recording; if the recordings were selfie-mirrored, pass
``mirrored`` and the hands are swapped and x flipped (we could not check which holds for GISLR:
see docs/datasets.md). The image size is not published; it is recorded as unknown.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.data.adapters.common import AdapterConfig, GlossMapper, finish
from signvla.data.dataset import Sample
from signvla.data.layouts import GISLR_CSV_COLUMNS
from signvla.errors import InputError
from signvla.landmarks.sequence import NUM_HAND_LANDMARKS, NUM_POSE_LANDMARKS, LandmarkSequence

CSV_COLUMNS = GISLR_CSV_COLUMNS
PARQUET_COLUMNS = ("frame", "type", "landmark_index", "x", "y", "z")
EXTRACTOR = "kaggle-gislr-mediapipe-holistic"


def read_parquet_clip(path: Path, fps: float = 30.0, mirrored: bool = False,
                      meta: dict | None = None) -> LandmarkSequence:
    """One GISLR parquet file as a LandmarkSequence (hands + body pose)."""
    pq = require("pyarrow.parquet", extra="sim", purpose="reading GISLR parquet files")
    try:
        table = pq.read_table(path, columns=list(PARQUET_COLUMNS))
    except FileNotFoundError:
        raise InputError(f"parquet file not found: {path}") from None
    except Exception as exc:  # pyarrow raises ArrowInvalid & co for a bad file
        raise InputError(f"cannot read parquet file {path}: {exc}") from None
    frame = table.column("frame").to_numpy().astype(np.int64)
    kind = np.asarray(table.column("type").to_pylist(), dtype=object)
    idx = table.column("landmark_index").to_numpy().astype(np.int64)
    xyz = np.stack([table.column(c).to_numpy(zero_copy_only=False).astype(np.float64)
                    for c in ("x", "y", "z")], axis=1)
    if len(frame) == 0:
        raise InputError(f"{path}: no rows")
    frames, t_index = np.unique(frame, return_inverse=True)
    t = len(frames)
    hands = np.full((t, 2, NUM_HAND_LANDMARKS, 3), np.nan)
    pose = np.full((t, NUM_POSE_LANDMARKS, 3), np.nan)
    for slot, name in ((0, "left_hand"), (1, "right_hand")):
        m = (kind == name) & (idx >= 0) & (idx < NUM_HAND_LANDMARKS)
        hands[t_index[m], slot, idx[m]] = xyz[m]
    m = (kind == "pose") & (idx >= 0) & (idx < NUM_POSE_LANDMARKS)
    pose[t_index[m], idx[m]] = xyz[m]
    present = np.isfinite(hands).all(axis=(2, 3))
    lm = np.where(present[:, :, None, None], hands, 0.0)
    pvis = np.isfinite(pose).all(axis=2)
    pose4 = np.zeros((t, NUM_POSE_LANDMARKS, 4), np.float32)
    pose4[..., :3] = np.where(pvis[..., None], pose, 0.0)
    pose4[..., 3] = pvis.astype(np.float32)
    seq = LandmarkSequence(lm.astype(np.float32), present, present.astype(np.float32), None,
                           fps, str(path), EXTRACTOR, (0, 0), dict(meta or {}), pose4)
    if mirrored:
        seq = seq.mirrored()
    seq.meta["frames"] = [int(frames[0]), int(frames[-1])]
    from signvla.landmarks.convention import canonicalize

    return canonicalize(seq)


def convert(root: Path, out: Path, config: AdapterConfig) -> dict[str, Any]:
    root = Path(root)
    csv_path = root / (config.csv or "train.csv")
    if not csv_path.is_file():
        found = sorted(p.name for p in root.glob("*.csv")) if root.is_dir() else []
        raise InputError(f"{root} is not GISLR: {config.csv or 'train.csv'} not found"
                         f"{f' (csv files there: {found}; pass --csv NAME)' if found else ''}")
    try:
        with open(csv_path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise InputError(f"{csv_path}: missing columns {missing}; expected "
                                 f"{', '.join(CSV_COLUMNS)}")
            rows = list(reader)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{csv_path} is not a readable CSV text file ({exc})") from None
    mapper = GlossMapper(config)
    samples: list[Sample] = []
    failures, converted, reused = [], 0, 0
    for row in rows:
        gloss = mapper(row["sign"])
        if gloss is None:
            continue
        src = root / row["path"]
        rel = Path("landmarks") / row["participant_id"] / f"{row['sequence_id']}.npz"
        dst = out / rel
        if not mapper.admit(gloss):
            continue
        if dst.is_file():  # resumable: files are written atomically, so one that exists is whole
            reused += 1
        else:
            try:
                seq = read_parquet_clip(src, config.fps, config.mirrored,
                                        {"gloss": gloss, "participant": row["participant_id"],
                                         "sequence_id": row["sequence_id"]})
            except InputError as exc:
                failures.append({"input": str(src), "reason": str(exc)})
                mapper.kept[gloss] -= 1
                continue
            seq.save(dst)
            converted += 1
        samples.append(Sample(participant=row["participant_id"], video="", gloss=gloss,
                              split="train", landmarks=rel.as_posix()))
    # GISLR has no published splits: make signer-disjoint ones
    from dataclasses import replace

    cfg = replace(config, splits="signer")
    rep = finish("gislr", root, out, samples, mapper, cfg,
                 {"converted": converted, "reused": reused, "failed": len(failures),
                  "failures": failures[:20], "mirrored": config.mirrored})
    return rep
