"""``signvla extract``: landmark extraction for loose clips or for a whole dataset folder.

The extraction itself (planning clips, worker processes, resuming, the summary) lives in
``signvla.landmarks.cli``; this module adds the ``--dataset DIR`` mode, which reads the
dataset's ``splits.csv`` for the videos and fills its ``Landmarks file`` column afterwards. It
sits in the data package because datasets are a later stage than landmarks: landmarks never
imports data.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import replace
from pathlib import Path

from signvla.data.dataset import UNREADABLE, SignDataset, write_splits
from signvla.errors import InputError
from signvla.files import atomic_write_json
from signvla.landmarks.cli import (
    Job,
    add_extractor_args,
    add_input_args,
    check_workers,
    config_from_args,
    plan_from_args,
    run_extract,
)


def plan_dataset(root: Path, out: Path | None) -> tuple[list[Job], SignDataset, Path]:
    """Jobs for every sample of a dataset folder that has a video."""
    ds = SignDataset.open(root)
    if out is None:
        # a synthetic set's landmarks/ holds the signer's ground truth: MediaPipe's readings of
        # its videos go beside it, never over it (the recipes read both)
        out = root / ("mediapipe" if (root / "synth.json").is_file() else "landmarks")
    jobs = []
    for s in ds.samples:
        if not s.video:
            continue
        rel = Path(s.video)
        rel = Path(*rel.parts[1:]) if rel.parts and rel.parts[0] == "videos" else rel
        jobs.append(Job(str(root / s.video), str(out / rel.with_suffix(".npz")),
                        {"gloss": s.gloss, "participant": s.participant, "split": s.split}))
    if not jobs:
        raise InputError(f"dataset {root} has no samples with a 'Video file' to extract")
    return jobs, ds, out


def fill_dataset(ds: SignDataset, jobs: list[Job], results: list[dict]) -> int:
    """Point each extracted sample's ``Landmarks file`` at its clip, and record the videos that
    could not be read (``UNREADABLE``: training and evaluation leave them out, saying so);
    rows changed."""
    by_video, failed = {}, {}
    for j, r in zip(jobs, results, strict=True):
        if r["status"] in ("done", "skipped"):
            by_video[j.input] = Path(os.path.relpath(j.output, ds.root)).as_posix()
        elif r["status"] == "failed":
            failed[Path(os.path.relpath(j.input, ds.root)).as_posix()] = r.get("reason", "")
    if failed:
        atomic_write_json(ds.root / UNREADABLE, failed)
    else:
        (ds.root / UNREADABLE).unlink(missing_ok=True)
    new, n = [], 0
    for s in ds.samples:
        lm = by_video.get(str(ds.root / s.video)) if s.video else None
        if lm is not None and lm != s.landmarks:
            s = replace(s, landmarks=lm)
            n += 1
        new.append(s)
    write_splits(ds.root, new)
    return n


def add_extract_args(p: argparse.ArgumentParser) -> None:
    add_input_args(p)
    p.add_argument("--dataset", type=Path, metavar="DIR",
                   help="extract every video of a dataset folder and fill the 'Landmarks file' "
                        "column of its splits.csv")
    add_extractor_args(p)


def cmd_extract(args: argparse.Namespace) -> dict:
    config = config_from_args(args)
    check_workers(args.workers)
    if args.dataset is None:
        jobs, out = plan_from_args(args)
        return run_extract(args, config, jobs, out)
    if args.inputs:
        raise InputError("give either INPUT files or --dataset DIR, not both")
    jobs, ds, out = plan_dataset(args.dataset, args.out)

    def after(results: list[dict]) -> dict:
        return {"dataset": str(args.dataset), "dataset_rows_updated": fill_dataset(ds, jobs, results)}

    return run_extract(args, config, jobs, out, after=after)
