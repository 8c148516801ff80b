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
import json
import os
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

from signvla.errors import InputError
from signvla.files import atomic_write_text
from signvla.landmarks.sequence import LandmarkSequence

COLUMNS = ("Participant ID", "Video file", "Gloss", "ASL-LEX Code", "split", "Landmarks file")
SPLITS = ("train", "val", "test")
# the videos of a data set that `signvla extract --dataset` could not read, and why (JSON object)
UNREADABLE = "unreadable_videos.json"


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
        if not root.is_dir():
            raise InputError(f"no such folder: {root} (a SignVLA dataset folder with splits.csv; "
                             f"create one with 'signvla synth' or 'signvla dataset')")
        if not path.is_file():
            from signvla.data.layouts import convert_hint

            raise InputError(f"{root} is not a SignVLA dataset: {path} not found "
                             f"{convert_hint(root)}")
        try:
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
        except (UnicodeDecodeError, csv.Error) as exc:
            raise InputError(f"{path} is not a readable CSV text file ({exc})") from None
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

    def unreadable_videos(self) -> dict[str, str]:
        """Video file -> why ``signvla extract --dataset`` could not read it (recorded by the
        extraction in :data:`UNREADABLE`), so later steps can tell a clip that failed from one
        never extracted."""
        path = self.root / UNREADABLE
        if not path.is_file():
            return {}
        try:
            got = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise InputError(f"{path} is not readable JSON ({exc}); delete it and run "
                             f"'signvla extract --dataset {self.root}' again") from None
        return {str(k): str(v) for k, v in got.items()} if isinstance(got, dict) else {}

    def landmark_path(self, s: Sample) -> Path:
        if not s.landmarks:
            raise InputError(f"sample {s.video!r} has no landmark file yet; run 'signvla extract'")
        return self.root / s.landmarks

    def load(self, s: Sample) -> LandmarkSequence:
        from signvla.landmarks.convention import canonicalize

        path = self.landmark_path(s)
        if path.suffix.lower() == ".pose":  # pose-format files may stand in for .npz ones
            from signvla.landmarks.pose_format import read_pose

            return read_pose(path)
        return canonicalize(LandmarkSequence.load(path))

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
    return atomic_write_text(root / "splits.csv", buf.getvalue())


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


def _repair(table: dict, per: dict, have: dict, size: dict, gloss_total: dict) -> None:
    """Fill (gloss, split) holes by moving a signer who has the gloss from a split that keeps
    it without them (and keeps at least one signer), while that helps."""
    for _ in range(4 * len(table)):
        holes = [(g, sp) for g in gloss_total if gloss_total[g] >= len(SPLITS)
                 for sp in SPLITS if have[sp][g] == 0]
        if not holes:
            return
        moved = False
        for g, sp in holes:
            for name in sorted(table, key=lambda n: -per[n][g]):
                src = table[name]
                if src == sp or per[name][g] == 0:
                    continue
                if sum(1 for n in table if table[n] == src) < 2:
                    continue
                after = have[src] - per[name]
                if any(after[h] == 0 and have[src][h] > 0 for h in per[name]):
                    continue  # would open a hole where the signer leaves
                table[name] = sp
                have[src] -= per[name]
                have[sp].update(per[name])
                size[src] -= sum(per[name].values())
                size[sp] += sum(per[name].values())
                moved = True
                break
            if moved:
                break
        if not moved:
            return


def stratified_signer_splits(samples: Iterable[Sample],
                             fractions: tuple[float, float, float] = (0.64, 0.16, 0.20),
                             seed: int = 0, tries: int = 400) -> dict[str, str]:
    """Signer-disjoint splits in which every gloss is in every split where the counts allow.

    Whole signers are assigned, so a split can only hold a gloss some of its signers signed.
    ``tries`` seeded signer orders are each filled greedily (every signer goes to the split
    that most lacks its glosses, then its clip count); the order with the fewest (gloss,
    split) holes, then the smallest deviation from ``fractions``, wins. Plain shuffling
    (:func:`assign_signer_splits`) left a gloss with no training clip on real folders."""
    import random
    from collections import Counter, defaultdict

    per: dict[str, Counter] = defaultdict(Counter)
    for smp in samples:
        per[smp.participant][smp.gloss] += 1
    names = sorted(per)
    if len(names) < 3:
        raise InputError(f"need at least 3 signers for signer-disjoint splits, got {len(names)}")
    total = sum(sum(c.values()) for c in per.values())
    glosses = sorted({g for c in per.values() for g in c})
    gloss_total = Counter()
    for c in per.values():
        gloss_total.update(c)
    rng = random.Random(seed)
    best, best_key = None, None
    for _ in range(max(1, tries)):
        order = names[:]
        rng.shuffle(order)
        have = {sp: Counter() for sp in SPLITS}
        size = dict.fromkeys(SPLITS, 0)
        table: dict[str, str] = {}
        for k, name in enumerate(order):
            left = len(order) - k
            empty = [sp for sp in SPLITS if size[sp] == 0]
            if len(empty) >= left:  # the last signers must give each split someone
                choice = empty[0]
            else:
                def need(sp: str, name: str = name, have: dict = have,
                         size: dict = size) -> tuple[float, float]:
                    target = fractions[SPLITS.index(sp)] * total
                    gain = sum(1 for g in per[name] if have[sp][g] == 0)
                    room = (target - size[sp]) / max(target, 1.0)
                    return (gain * (room > 0) + room, room)
                choice = max(SPLITS, key=need)
            table[name] = choice
            have[choice].update(per[name])
            size[choice] += sum(per[name].values())
        _repair(table, per, have, size, gloss_total)
        holes = sum(1 for g in glosses for sp in SPLITS
                    if have[sp][g] == 0 and gloss_total[g] >= len(SPLITS))
        dev = sum(abs(size[sp] / total - fractions[i]) for i, sp in enumerate(SPLITS))
        key = (holes, round(dev, 6))
        if best_key is None or key < best_key:
            best, best_key = table, key
    assert best is not None
    return best


__all__ = ["COLUMNS", "SPLITS", "Sample", "SignDataset", "assign_signer_splits", "replace",
           "stratified_signer_splits", "write_splits"]
