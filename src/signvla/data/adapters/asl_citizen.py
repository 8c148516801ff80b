"""ASL Citizen (Desai et al. 2023): ``splits/{train,val,test}.csv`` + ``videos/*.mp4``.

The CSVs have the columns ``Participant ID, Video file, Gloss, ASL-LEX Code``; the splits are
already signer-disjoint, so they are kept by default. Glosses are upper case without spaces,
some with a variant digit (``REMEMBER2``); we fold variants into one gloss unless told not to
(the merged spellings are reported). The gloss comes from the CSV, never from the file name
(file names and glosses do not always match in this corpus).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from signvla.data.adapters.common import AdapterConfig, GlossMapper, finish, place_video
from signvla.data.dataset import Sample
from signvla.errors import InputError

COLUMNS = ("Participant ID", "Video file", "Gloss", "ASL-LEX Code")
SPLIT_FILES = {"train": "train.csv", "val": "val.csv", "test": "test.csv"}


def find_root(root: Path) -> Path:
    """The folder holding ``splits/`` (the given one, or an ``ASL_Citizen`` inside it)."""
    for cand in (root, root / "ASL_Citizen"):
        if (cand / "splits").is_dir():
            return cand
    raise InputError(f"{root} is not ASL Citizen: no splits/ folder (expected "
                     f"splits/train.csv, splits/val.csv, splits/test.csv and videos/)")


def read_split(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            cols = [c.strip() for c in (reader.fieldnames or [])]
            missing = [c for c in COLUMNS if c not in cols]
            if missing:
                raise InputError(f"{path}: missing columns {missing} (has {cols}); expected ASL "
                                 f"Citizen's {', '.join(COLUMNS)}")
            return [{k.strip(): (v or "").strip() for k, v in row.items() if k} for row in reader]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path} is not a readable CSV text file ({exc})") from None


def convert(root: Path, out: Path, config: AdapterConfig) -> dict[str, Any]:
    base = find_root(Path(root))
    mapper = GlossMapper(config)
    samples: list[Sample] = []
    missing_videos: list[str] = []
    found_splits = []
    for split, name in SPLIT_FILES.items():
        path = base / "splits" / name
        if not path.is_file():
            continue
        found_splits.append(split)
        for row in read_split(path):
            gloss = mapper(row["Gloss"])
            if gloss is None:
                continue
            src = base / "videos" / row["Video file"]
            if not src.is_file():
                missing_videos.append(row["Video file"])
                continue
            if not mapper.admit(gloss):
                continue
            video = place_video(src, out, row["Video file"], config.link)
            samples.append(Sample(participant=row["Participant ID"], video=video, gloss=gloss,
                                  asl_lex=row["ASL-LEX Code"], split=split))
    if not found_splits:
        raise InputError(f"{base / 'splits'}: none of {', '.join(SPLIT_FILES.values())} found")
    return finish("asl-citizen", base, out, samples, mapper, config,
                  {"splits_found": found_splits, "missing_videos": len(missing_videos),
                   "missing_video_examples": missing_videos[:5]})
