"""The dataset contract: a folder with ``splits.csv`` and the clips or their landmark files.

``splits.csv`` uses ASL Citizen's columns (``Participant ID, Video file, Gloss, ASL-LEX Code``)
plus ``split`` (train/val/test) and ``Landmarks file`` (path of the clip's ``.npz`` relative to
the dataset folder; empty until extracted). Paths are relative so a dataset folder can move.
Every adapter (ASL Citizen, WLASL, GISLR, plain folders) and the synthetic signer write this, and
training/evaluation read only this.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

from signvla.errors import InputError
from signvla.landmarks.sequence import LandmarkSequence

COLUMNS = ("Participant ID", "Video file", "Gloss", "ASL-LEX Code", "split", "Landmarks file")
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class Sample:
    """One row of ``splits.csv``."""

    participant: str  # signer id; splits are disjoint by signer
    video: str  # clip path relative to the dataset root ("" for landmark-only data)
    gloss: str  # the sign's gloss, upper case
    asl_lex: str = ""  # ASL-LEX code where known
    split: str = "train"  # train / val / test
    landmarks: str = ""  # .npz path relative to the dataset root ("" until extracted)

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise InputError(f"split must be one of {SPLITS}, got {self.split!r}")
        if not self.gloss:
            raise InputError(f"sample {self.video or self.landmarks!r} has an empty gloss")
        object.__setattr__(self, "gloss", self.gloss.strip().upper())

    def to_row(self) -> dict[str, str]:
        return dict(zip(COLUMNS, (self.participant, self.video, self.gloss, self.asl_lex,
                                  self.split, self.landmarks), strict=True))


class SignDataset:
    """Read access to a dataset folder."""

    def __init__(self, root: str | os.PathLike, samples: list[Sample]) -> None:
        self.root = Path(root)
        self.samples = samples

    @classmethod
    def open(cls, root: str | os.PathLike) -> SignDataset:
        root = Path(root)
        path = root / "splits.csv"
        if not path.is_file():
            raise InputError(f"{root} is not a SignVLA dataset: {path} not found "
                             f"(create one with 'signvla synth' or 'signvla dataset')")
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            need = {"Participant ID", "Gloss", "split"}
            if reader.fieldnames is None or need - set(reader.fieldnames):
                raise InputError(f"{path} lacks columns {sorted(need - set(reader.fieldnames or []))}")
            samples = []
            for i, row in enumerate(reader, start=2):
                try:
                    samples.append(Sample(
                        participant=row["Participant ID"], video=row.get("Video file") or "",
                        gloss=row["Gloss"], asl_lex=row.get("ASL-LEX Code") or "",
                        split=row["split"], landmarks=row.get("Landmarks file") or ""))
                except InputError as exc:
                    raise InputError(f"{path} line {i}: {exc}") from None
        return cls(root, samples)

    def __len__(self) -> int:
        return len(self.samples)

    def __iter__(self) -> Iterator[Sample]:
        return iter(self.samples)

    def split(self, name: str) -> list[Sample]:
        if name not in SPLITS:
            raise KeyError(f"unknown split {name!r}; choose one of: {', '.join(SPLITS)}")
        return [s for s in self.samples if s.split == name]

    def glosses(self) -> list[str]:
        """Glosses present, sorted."""
        return sorted({s.gloss for s in self.samples})

    def counts(self) -> dict[str, dict[str, int]]:
        """Samples per split and gloss."""
        out: dict[str, dict[str, int]] = {}
        for sp in SPLITS:
            out[sp] = dict(sorted(Counter(s.gloss for s in self.split(sp)).items()))
        return out

    def signers(self, split: str | None = None) -> set[str]:
        return {s.participant for s in self.samples if split is None or s.split == split}

    def check_signer_disjoint(self) -> None:
        """Raise when a signer appears in more than one split."""
        seen = {sp: self.signers(sp) for sp in SPLITS}
        for i, a in enumerate(SPLITS):
            for b in SPLITS[i + 1:]:
                both = seen[a] & seen[b]
                if both:
                    raise InputError(f"signers {sorted(both)[:5]} appear in both {a} and {b}")

    def landmark_path(self, s: Sample) -> Path:
        if not s.landmarks:
            raise InputError(f"sample {s.video!r} has no landmark file yet; run 'signvla extract'")
        return self.root / s.landmarks

    def load(self, s: Sample) -> LandmarkSequence:
        return LandmarkSequence.load(self.landmark_path(s))

    def with_samples(self, samples: Iterable[Sample]) -> SignDataset:
        return SignDataset(self.root, list(samples))


def write_splits(root: str | os.PathLike, samples: Iterable[Sample]) -> Path:
    """Write ``splits.csv`` atomically."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
    w.writeheader()
    for s in samples:
        w.writerow(s.to_row())
    fd, tmp = tempfile.mkstemp(dir=root, prefix=".splits.", suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
        f.write(buf.getvalue())
    os.replace(tmp, root / "splits.csv")
    return root / "splits.csv"


def assign_signer_splits(signers: Iterable[str], fractions: tuple[float, float, float] = (0.64, 0.16, 0.20),
                         seed: int = 0) -> dict[str, str]:
    """Map each signer to a split so that splits are signer-disjoint.

    Default fractions follow the paper's 921/224/288 (64/16/20 %)."""
    import random

    names = sorted(set(signers))
    if len(names) < 3:
        raise InputError(f"need at least 3 signers for signer-disjoint splits, got {len(names)}")
    random.Random(seed).shuffle(names)
    n = len(names)
    n_val = max(1, round(fractions[1] * n))
    n_test = max(1, round(fractions[2] * n))
    n_train = n - n_val - n_test
    if n_train < 1:
        raise InputError(f"{n} signers are too few for fractions {fractions}")
    out = {}
    for i, s in enumerate(names):
        out[s] = "train" if i < n_train else "val" if i < n_train + n_val else "test"
    return out


__all__ = ["COLUMNS", "SPLITS", "Sample", "SignDataset", "assign_signer_splits", "replace",
           "write_splits"]
