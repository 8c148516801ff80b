"""``signvla extract`` (videos / image folders / webcam -> landmark .npz) and ``signvla pose``.

Extraction is a long batch job, so it is built to be interrupted and rerun: every clip's file is
written atomically, a rerun skips clips whose file exists and was made by the same extractor
settings, and a clip that cannot be read is reported by name with the reason while the others
finish. ``--workers N`` runs clips in N worker processes, each with its own MediaPipe graph.
"""

from __future__ import annotations

import argparse
import itertools
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from signvla.argtypes import int_at_least
from signvla.console import info, progress, warn
from signvla.errors import InputError, SignVLAError
from signvla.files import atomic_write_json

SUMMARY_NAME = "summary.json"
PREFETCH_FRAMES = 4  # frames decoded ahead on a thread while MediaPipe works


@dataclass(frozen=True)
class Job:
    """One clip to extract."""

    input: str  # what open_source() gets: a video path, an image folder, or webcam:N
    output: str  # the .npz to write
    meta: dict = field(default_factory=dict)  # stored in the file's meta (gloss, signer, ...)
    max_frames: int | None = None  # webcam only: stop after this many frames


# ---- planning -------------------------------------------------------------------------------

def _is_video(p: Path) -> bool:
    from signvla.sources import VIDEO_EXTENSIONS

    return p.suffix.lower() in VIDEO_EXTENSIONS


def _has_images(d: Path) -> bool:
    from signvla.sources import IMAGE_EXTENSIONS

    return any(p.suffix.lower() in IMAGE_EXTENSIONS for p in d.iterdir() if p.is_file())


def plan_inputs(inputs: Iterable[str], out: Path) -> list[Job]:
    """Jobs for the command-line inputs.

    A folder that holds images is one clip (its frames). A folder without images is searched
    recursively for video files, and the outputs mirror its sub-folders (``GLOSS/clip.mp4`` ->
    ``OUT/GLOSS/clip.npz``). Clips whose names collide get their parent folder prefixed.
    """
    from signvla.landmarks.base import source_label
    from signvla.sources import is_webcam

    pairs: list[tuple[str, str]] = []  # (input, relative output without suffix)
    for raw in inputs:
        s = str(raw)
        if is_webcam(s):  # a recording is never "already done": a new file per run
            pairs.append((s, f"{source_label(s)}_{time.strftime('%Y%m%d-%H%M%S')}"))
            continue
        p = Path(s)
        if p.is_dir() and not _has_images(p):
            vids = sorted(v for v in p.rglob("*") if v.is_file() and _is_video(v)
                          and not v.name.startswith("."))  # temporaries, macOS ._ files
            if not vids:
                raise InputError(f"folder {p} holds neither images nor video files")
            for v in vids:
                pairs.append((str(v), str(v.relative_to(p).with_suffix(""))))
        else:
            pairs.append((s, source_label(s)))  # a missing file fails later, by name
    seen: dict[str, int] = {}
    jobs = []
    for src, rel in pairs:
        name = rel
        if name in seen:
            parent = Path(src).parent.name or "clip"
            name = f"{parent}_{rel}"
            k = 2
            while name in seen:
                name = f"{parent}_{rel}_{k}"
                k += 1
        seen[name] = 1
        jobs.append(Job(src, str(out / f"{name}.npz")))
    return jobs


# ---- work -----------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _init_worker(config, quiet: bool) -> None:
    os.environ["SIGNVLA_NO_PROGRESS"] = "1"
    from signvla.landmarks.extractors import make_extractor

    _WORKER["extractor"] = make_extractor(config)


def _existing(path: Path, name: str) -> dict | None:
    """Counts of a finished clip made by extractor ``name``; None if it must be (re)made."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["extractor"]) != name:
                return None
            n = z["present"].astype(bool).sum(axis=1)
    except Exception:  # unreadable or foreign: redo it (the new file replaces it atomically)
        return None
    return {"frames": int(len(n)), "hands0": int((n == 0).sum()), "hands1": int((n == 1).sum()),
            "hands2": int((n == 2).sum())}


def run_job(job: Job, extractor=None, expected_name: str = "", force: bool = False,
            on_frame=None) -> dict:
    """Extract one clip (or skip it when done); never raises for a bad clip."""
    from signvla.landmarks.base import extract_clip
    from signvla.sources import is_webcam, open_source, partial_decode

    extractor = extractor or _WORKER["extractor"]
    out = Path(job.output)
    res: dict[str, Any] = {"input": job.input, "output": job.output}
    if not force:
        have = _existing(out, expected_name or extractor.name)
        if have is not None:
            return {**res, "status": "skipped", **have}
    t0 = time.perf_counter()
    try:
        src = open_source(job.input, max_frames=job.max_frames)
        live = is_webcam(job.input)
        expected = None if live else getattr(src, "num_frames", None)
        try:
            seq = extract_clip(src, extractor, on_frame=on_frame, meta=job.meta,
                               prefetch_frames=PREFETCH_FRAMES, stop_on_interrupt=live)
        finally:
            src.close()
        partial = partial_decode(len(seq), expected)
        if partial:
            seq.meta["partial_decode"] = partial
        seq.save(out)
    except SignVLAError as exc:
        return {**res, "status": "failed", "reason": str(exc)}
    except Exception as exc:  # a decoder or MediaPipe failure on one clip must not stop the rest
        return {**res, "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    done = {**res, "status": "done", "seconds": time.perf_counter() - t0, **seq.hand_counts()}
    if partial:
        done["partial_decode"] = partial
    return done




def run_jobs(jobs: list[Job], config, workers: int = 1, force: bool = False) -> list[dict]:
    """Run all jobs, in-process (workers=1) or in worker processes; results in job order.

    Finished clips are skipped before any MediaPipe graph starts, so a rerun of a finished job
    costs only a directory scan."""
    from signvla.landmarks.extractors import extractor_name, make_extractor
    from signvla.sources import is_webcam

    name = extractor_name(config)
    results: list[dict | None] = [None] * len(jobs)
    bar = (progress(range(len(jobs)), total=len(jobs), desc="extract", unit="clip")
           if len(jobs) > 1 else iter(range(len(jobs))))  # one clip: frames are counted instead

    def record(i: int, r: dict) -> None:
        results[i] = r
        next(bar, None)
        if r["status"] == "failed":
            warn(f"{r['input']}: {r['reason']}")

    todo = []
    for i, j in enumerate(jobs):
        have = None if force else _existing(Path(j.output), name)
        if have is not None:
            record(i, {"input": j.input, "output": j.output, "status": "skipped", **have})
        else:
            todo.append(i)
    local = [i for i in todo if workers <= 1 or is_webcam(jobs[i].input)]
    remote = [i for i in todo if i not in set(local)]
    if local:
        ex = make_extractor(config)
        # one clip (a webcam, a long video): a frame counter is the useful progress
        fbar = progress(itertools.count(), desc="frames", unit="frame") if len(jobs) == 1 else None
        try:
            for i in local:
                record(i, run_job(jobs[i], ex, name, force=True,
                                  on_frame=(lambda _i: next(fbar)) if fbar is not None else None))
        finally:
            ex.close()
            if fbar is not None:
                fbar.close()  # type: ignore[attr-defined]
    if remote:
        from signvla.procs import process_pool

        n = min(workers, len(remote))
        with process_pool(n, _init_worker, (config, True)) as pool:
            futs = {pool.submit(run_job, jobs[i], None, name, True): i for i in remote}
            for f in as_completed(futs):
                i = futs[f]
                try:
                    r = f.result()
                except Exception as exc:  # a worker died (e.g. killed): report, keep going
                    r = {"input": jobs[i].input, "output": jobs[i].output, "status": "failed",
                         "reason": f"worker failed: {type(exc).__name__}: {exc}"}
                record(i, r)
    for _ in bar:  # drain and close the bar
        pass
    return [r for r in results if r is not None]


def summarize(results: list[dict], seconds: float) -> dict:
    s: dict[str, Any] = {"clips": len(results)}
    for k in ("done", "skipped", "failed"):
        s[{"done": "extracted"}.get(k, k)] = sum(r["status"] == k for r in results)
    for k in ("frames", "hands0", "hands1", "hands2"):
        s[k] = int(sum(r.get(k, 0) for r in results))
    new_frames = sum(r.get("frames", 0) for r in results if r["status"] == "done")
    s["seconds"] = round(seconds, 3)
    s["extracted_frames"] = int(new_frames)
    s["frames_per_second"] = round(new_frames / seconds, 2) if seconds > 0 and new_frames else 0.0
    s["failures"] = [{"input": r["input"], "reason": r["reason"]} for r in results
                     if r["status"] == "failed"]
    # extracted, but only partly decodable: kept (the frames are real) and named
    s["partial"] = [{"input": r["input"], **r["partial_decode"]} for r in results
                    if r.get("partial_decode")]
    return s


# ---- signvla extract ------------------------------------------------------------------------

# The command itself (``add_extract_args`` / ``cmd_extract``) lives in ``signvla.data.extract``:
# its ``--dataset`` mode reads and rewrites a dataset folder, a later stage than landmarks. The
# parts here are what extraction needs without any dataset: inputs -> jobs -> files + summary.

def add_input_args(p: argparse.ArgumentParser) -> None:
    """``INPUT...`` and ``--out``: the clips to extract and where their files go."""
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="video files, image folders (one clip each), folders of videos "
                        "(searched recursively), or webcam:N")
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder for the .npz files and summary.json "
                                            "(default with --dataset: DATASET/landmarks)")


def add_extractor_args(p: argparse.ArgumentParser) -> None:
    """The extractor's settings, workers, ``--max-frames`` and ``--force``."""
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="parallel worker processes (default 1)")
    p.add_argument("--holistic", action="store_true",
                   help="MediaPipe Holistic (body pose + hands) instead of Hands")
    p.add_argument("--task-model", metavar="PATH",
                   help="use the Tasks API HandLandmarker with this .task model file")
    p.add_argument("--mirrored", action="store_true",
                   help="the frames are selfie-mirrored (flipped left-right); default: an "
                        "ordinary camera/video (see docs/landmarks.md)")
    p.add_argument("--model-complexity", type=int, default=1, metavar="{0,1,2}",
                   help="0 (lite) or 1 (full, default); Holistic also 2 (heavy)")
    p.add_argument("--min-detection-confidence", type=float, default=0.5, metavar="P",
                   help="palm/pose detector threshold (default 0.5)")
    p.add_argument("--min-tracking-confidence", type=float, default=0.3, metavar="P",
                   help="below this the detector runs again instead of tracking (default 0.3)")
    p.add_argument("--static-image-mode", action="store_true",
                   help="detect on every frame instead of tracking (slower; for unrelated images)")
    p.add_argument("--max-frames", type=int_at_least(1), metavar="N",
                   help="stop a webcam recording after N frames")
    p.add_argument("--force", action="store_true", help="re-extract clips that are already done")


def config_from_args(args: argparse.Namespace):
    from signvla.landmarks.extractors import ExtractorConfig

    if args.holistic and args.task_model:
        raise InputError("choose one of --holistic and --task-model, not both")
    kind = "holistic" if args.holistic else "tasks" if args.task_model else "hands"
    try:
        return ExtractorConfig(kind=kind, mirrored=args.mirrored,
                               model_complexity=args.model_complexity,
                               min_detection_confidence=args.min_detection_confidence,
                               min_tracking_confidence=args.min_tracking_confidence,
                               static_image_mode=args.static_image_mode,
                               task_model=args.task_model or "")
    except (KeyError, ValueError) as exc:
        raise InputError(str(exc)) from None


def check_workers(workers: int) -> None:
    """Refuse fewer than one worker; warn about more workers than CPUs."""
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if workers > (os.cpu_count() or 1):
        warn(f"--workers {workers} exceeds this machine's {os.cpu_count()} CPUs; "
             f"extra workers only compete for them")


def plan_from_args(args: argparse.Namespace) -> tuple[list[Job], Path]:
    """Jobs and output folder for ``INPUT...`` with ``--out``."""
    if not args.inputs:
        raise InputError("nothing to extract: give INPUT files/folders/webcam:N or --dataset DIR")
    if args.out is None:
        raise InputError("--out DIR is required (where the .npz files go)")
    # nothing there at all is a typo: say so before any extractor starts or a bar is drawn (a
    # missing clip among others is one failure in the summary, and the rest are extracted)
    missing = [i for i in args.inputs if not str(i).startswith("webcam") and not Path(i).exists()]
    if missing and len(missing) == len(args.inputs):
        raise InputError(f"input not found: {', '.join(map(str, missing))} (expected video files, "
                         f"image folders, folders of videos or webcam:N)")
    return plan_inputs(args.inputs, args.out), args.out


def run_extract(args: argparse.Namespace, config, jobs: list[Job], out: Path,
                after: Callable[[list[dict]], dict] | None = None) -> dict:
    """Run ``jobs``, write ``OUT/summary.json`` and return the command's summary.

    ``after(results)`` runs once all clips are done (the dataset mode fills splits.csv there);
    its dict joins the summary, before the summary file is written."""
    if args.max_frames is not None:
        from signvla.sources import is_webcam

        if not any(is_webcam(j.input) for j in jobs):
            raise InputError(f"--max-frames {args.max_frames} stops a webcam recording; the "
                             f"inputs are files, read whole")
        jobs = [replace(j, max_frames=args.max_frames) for j in jobs]
    out.mkdir(parents=True, exist_ok=True)
    from signvla.landmarks.extractors import extractor_name

    info(f"extracting {len(jobs)} clip(s) with {extractor_name(config)} "
         f"({args.workers} worker{'s' if args.workers > 1 else ''}) -> {out}")
    t0 = time.perf_counter()
    results = run_jobs(jobs, config, args.workers, args.force)
    summary = summarize(results, time.perf_counter() - t0)
    summary.update({"out": str(out), "extractor": extractor_name(config),
                    "workers": args.workers, "mirrored": config.mirrored})
    if after is not None:
        summary.update(after(results))
    detail = [{k: r.get(k) for k in ("input", "output", "status", "frames", "hands0", "hands1",
                                     "hands2", "partial_decode") if k in r or k != "partial_decode"}
              for r in results]
    # the per-clip list goes to the file only: a corpus of 80k clips would flood stdout
    atomic_write_json(out / SUMMARY_NAME, {**summary, "clips_detail": detail})
    summary["summary_file"] = str(out / SUMMARY_NAME)
    summary["ok"] = summary["failed"] == 0
    info(f"{summary['clips']} clips: {summary['extracted']} extracted, {summary['skipped']} "
         f"skipped (already done), {summary['failed']} failed; {summary['frames']} frames "
         f"(0 hands: {summary['hands0']}, 1: {summary['hands1']}, 2: {summary['hands2']})")
    for p in summary.get("partial", []):
        warn(f"{p['input']}: only {p['frames']} of its {p['expected_frames']} frames could be "
             f"decoded (truncated or damaged file); the landmarks cover those frames only")
    if summary["failed"]:
        summary["_exit_code"] = 1
    return summary


# ---- signvla pose ---------------------------------------------------------------------------

def add_pose_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="FILE",
                   help=".npz landmark files (-> .pose) or .pose files (-> .npz)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--width", type=int_at_least(0), default=0,
                   help="image width for .npz files that do not record it (pose-format stores pixels)")
    p.add_argument("--height", type=int_at_least(0), default=0, help="image height, as --width")


def cmd_pose(args: argparse.Namespace) -> dict:
    from signvla.landmarks.pose_format import read_pose, write_pose
    from signvla.landmarks.sequence import LandmarkSequence

    converted, failures, kept = [], [], []
    for f in args.inputs:
        p = Path(f)
        try:
            if p.suffix not in (".pose", ".npz"):
                raise InputError(f"{p}: expected a .npz or .pose file")
            dst = args.out / (p.stem + (".npz" if p.suffix == ".pose" else ".pose"))
            if dst.exists():
                # never replaced: it may be the recording this file was made from (a .pose
                # converted back next to its .npz), which holds more than the conversion
                info(f"{p}: {dst} exists, kept (delete it to convert again)")
                kept.append({"input": str(p), "output": str(dst)})
                continue
            if p.suffix == ".pose":
                read_pose(p).save(dst)
            else:
                seq = LandmarkSequence.load(p)
                size = (args.width, args.height) if args.width and args.height else None
                write_pose(seq, dst, image_size=size)
        except SignVLAError as exc:
            warn(str(exc))
            failures.append({"input": str(p), "reason": str(exc)})
            continue
        info(f"{p} -> {dst}")
        converted.append({"input": str(p), "output": str(dst)})
    res: dict[str, Any] = {"ok": not failures, "converted": converted, "kept": kept,
                           "failures": failures}
    if failures:
        res["_exit_code"] = 1
    return res
