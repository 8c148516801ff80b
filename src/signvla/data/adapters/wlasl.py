"""WLASL (Li et al. 2020): ``WLASL_v0.3.json`` + ``videos/{video_id}.mp4``.

The JSON is a list of ``{"gloss": "book", "instances": [{"video_id", "signer_id", "split",
"frame_start", "frame_end", "fps", "bbox", "url", ...}]}``. ``frame_start`` is 1-based and
``frame_end`` -1 means "to the end"; an instance that is only part of its video is cut out into
its own clip (``OUT/videos/{video_id}_{start}-{end}.mp4``) so a dataset row is always one sign.
WLASL's own splits are *not* signer-disjoint, so by default new signer-disjoint ones are made
from ``signer_id`` (``--splits keep`` keeps WLASL's).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from signvla._optional import require
from signvla.data.adapters.common import AdapterConfig, GlossMapper, finish, place_video
from signvla.data.dataset import Sample
from signvla.errors import InputError
from signvla.files import atomic_path

JSON_NAME = "WLASL_v0.3.json"
_SPLIT = {"train": "train", "val": "val", "test": "test"}


def find_json(root: Path) -> Path:
    if root.is_file() and root.suffix == ".json":
        return root
    for cand in (root / JSON_NAME, *sorted(root.glob("WLASL_v*.json"))):
        if cand.is_file():
            return cand
    raise InputError(f"{root} is not WLASL: {JSON_NAME} not found")


def trim_video(src: Path, dst: Path, start: int, end: int) -> int:
    """Write frames start..end (1-based, inclusive; end -1 = last) of ``src`` to ``dst``."""
    cv2 = require("cv2", purpose="cutting WLASL instances out of their videos")
    cap = cv2.VideoCapture(str(src))
    if not cap.isOpened():
        raise InputError(f"cannot open video {src}")
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    cap.set(cv2.CAP_PROP_POS_FRAMES, max(0, start - 1))
    writer, n, i = None, 0, max(1, start)
    try:
        with atomic_path(dst, suffix=dst.suffix) as tmp:
            while end < 0 or i <= end:
                ok, frame = cap.read()
                if not ok:
                    break
                if writer is None:
                    h, w = frame.shape[:2]
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                             (w, h))
                writer.write(frame)
                n += 1
                i += 1
            if writer is None:
                raise InputError(f"{src}: no frames in range {start}..{end}")
            writer.release()
    finally:
        cap.release()
    return n


def _nested(entries: list, path: Path) -> list:
    """WLASL's nested list, also from a *flat* list of instances that each carry their gloss
    (``[{"gloss", "video_id", "signer_id", ...}]``, what many WLASL subsets ship)."""
    if not entries or not all(isinstance(e, dict) and "instances" not in e and "gloss" in e
                              and "video_id" in e for e in entries):
        return entries
    by: dict[str, list] = {}
    for e in entries:
        by.setdefault(str(e["gloss"]), []).append(
            {"signer_id": e.get("signer_id", f"video:{e['video_id']}"), **e})
    return [{"gloss": g, "instances": v} for g, v in by.items()]


def convert(root: Path, out: Path, config: AdapterConfig) -> dict[str, Any]:
    path = find_json(Path(root))
    base = path.parent
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(entries, list):
        raise InputError(f"{path}: expected a list of gloss entries")
    entries = _nested(entries, path)
    mapper = GlossMapper(config)
    samples: list[Sample] = []
    missing, trimmed = [], 0
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict) or "gloss" not in entry or "instances" not in entry:
            raise InputError(f"{path}: entry {k} lacks 'gloss'/'instances'")
        gloss = mapper(str(entry["gloss"]))
        if gloss is None:
            continue
        for inst in entry["instances"]:
            try:
                vid = str(inst["video_id"])
                signer = str(inst["signer_id"])
                split = _SPLIT.get(str(inst.get("split", "train")), "train")
                start, end = int(inst.get("frame_start", 1)), int(inst.get("frame_end", -1))
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{path}: bad instance of {entry['gloss']!r}: {exc}") from None
            src = base / "videos" / f"{vid}.mp4"
            if not src.is_file() and (base / f"{vid}.mp4").is_file():
                src = base / f"{vid}.mp4"  # a flat folder: the videos beside the JSON
            if not src.is_file():
                missing.append(vid)
                continue
            if not mapper.admit(gloss):
                continue
            if start <= 1 and end < 0:
                video = place_video(src, out, f"{vid}.mp4", config.link)
            else:
                rel = f"videos/{vid}_{start}-{end}.mp4"
                if not (out / rel).is_file():
                    trim_video(src, out / rel, start, end)
                trimmed += 1
                video = rel
            samples.append(Sample(participant=signer, video=video, gloss=gloss, split=split))
    return finish("wlasl", base, out, samples, mapper, config,
                  {"missing_videos": len(missing), "missing_video_examples": missing[:5],
                   "trimmed_instances": trimmed})
