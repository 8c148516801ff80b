"""Per-frame ``.npy`` landmark vectors, the layout of the common MediaPipe tutorials.

``ROOT/GLOSS/SEQ/FRAME.npy`` (one sequence per SEQ folder, frames in natural order),
``ROOT/GLOSS/FRAME.npy`` (a flat folder of single frames, cut into clips of ``clip_frames``
consecutive frames), or ``ROOT/GLOSS/TAKE.npy`` (each file one take's ``(frames, values)``
array, as ``np.save(take)`` writes it, or ``(frames, 21, 3)`` points; a flat folder may hold
both kinds). Each frame is one vector, MediaPipe image coordinates:

===========  =================================================================================
values       layout
===========  =================================================================================
1662         Holistic: pose 33 x (x, y, z, visibility), face 468 x 3, left hand 21 x 3,
             right hand 21 x 3 (the "extract_keypoints" of the MediaPipe action tutorials)
170          reduced Holistic: 11 pose points (0, 11-16, 23-26) x 4, left hand, right hand
258          Holistic without the face: pose 33 x 4, left hand, right hand
126          left hand, right hand
63           one hand (``hand`` says which: right by default)
===========  =================================================================================

An absent hand is 63 zeros (that is how the tutorials write it). Holistic names the hands
by the body, the signer's own for an un-mirrored camera; ``mirrored`` swaps and flips
(x -> 1 - x) selfie recordings. All-zero frames at the end of a sequence are padding and are
dropped. A frame whose hand block is not MediaPipe output (exact zeros inside a found hand,
all 21 points at one place, most points outside the image, or a whole hand at the image's
corner, where jitter added to an absent hand's zeros puts it) marks a sequence as
*implausible*: such sequences come from augmentation scripts that write jittered copies into
the same layout, and are skipped (counted in the report) unless ``keep_implausible``.

No signer ids are stored in this layout: each sequence (each clip of a flat folder) is its
own group, and the report says ``signer_disjoint: false``. Where the collector numbered each
signer's takes from a start index (``## Alex - 0``, ``## Danial - 30`` in the tutorial
scripts), ``signer_ranges`` names them (``--signer-ranges alex:0-29,danial:30-59``): the
splits are then signer-disjoint, and sequences outside every range are left out (counted).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from signvla.data.adapters.common import AdapterConfig, GlossMapper, finish, signer_of
from signvla.data.dataset import Sample
from signvla.errors import InputError
from signvla.landmarks.convention import canonicalize
from signvla.landmarks.sequence import NUM_HAND_LANDMARKS, NUM_POSE_LANDMARKS, LandmarkSequence

EXTRACTOR = "npy-mediapipe-vectors"
#: pose points kept by the 170-value layout, in order
REDUCED_POSE = (0, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26)
LAYOUTS = {1662: "holistic", 258: "holistic-noface", 170: "holistic-reduced", 126: "hands",
           63: "one-hand"}


def _natural(p: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.stem))


def split_vector(frames: np.ndarray, hand: str = "right"
                 ) -> tuple[np.ndarray, np.ndarray | None]:
    """(T, D) vectors -> hands (T, 2, 21, 3) and pose (T, 33, 4) or None."""
    t, d = frames.shape
    if d not in LAYOUTS:
        raise InputError(f"frame vectors of {d} values; expected one of "
                         f"{', '.join(f'{k} ({v})' for k, v in LAYOUTS.items())}")
    hands = np.zeros((t, 2, NUM_HAND_LANDMARKS, 3))
    pose = None
    if d == 63:
        hands[:, 1 if hand == "right" else 0] = frames.reshape(t, 21, 3)
        return hands, None
    hands[:] = frames[:, -126:].reshape(t, 2, 21, 3)
    if d in (1662, 258):
        pose = frames[:, :132].reshape(t, NUM_POSE_LANDMARKS, 4)
    elif d == 170:
        pose = np.zeros((t, NUM_POSE_LANDMARKS, 4))
        pose[:, list(REDUCED_POSE)] = frames[:, :44].reshape(t, len(REDUCED_POSE), 4)
    if pose is not None:
        pose = pose.copy()
        pose[..., 3] = np.where(np.abs(pose[..., :3]).sum(-1) > 0, np.clip(pose[..., 3], 0, 1), 0)
    return hands, pose


def implausible_frames(hands: np.ndarray) -> int:
    """Frames with a hand block that MediaPipe cannot have written (see the module doc)."""
    absent = (hands == 0.0).all(axis=(2, 3))
    partly = (hands[..., :2] == 0.0).any(axis=(2, 3)) & ~absent  # a wrist z may be exactly 0
    pts = hands[..., :2]
    size = np.linalg.norm(pts[:, :, 9] - pts[:, :, 0], axis=-1)
    collapsed = ~absent & (np.ptp(pts, axis=2).max(axis=-1) < 1e-6)
    outside = ~absent & (((pts < -0.05) | (pts > 1.05)).any(axis=-1).sum(axis=-1) > 10)
    tiny = ~absent & (size < 1e-4)
    corner = ~absent & (np.abs(pts.mean(axis=2)) < 0.06).all(axis=-1)  # jitter around (0, 0)
    return int((partly | collapsed | outside | tiny | corner).any(axis=1).sum())


def read_npy_clip(files: list[Path], hand: str = "right", mirrored: bool = False,
                  fps: float = 30.0, meta: dict | None = None) -> tuple[LandmarkSequence, int]:
    """One sequence: per-frame vector files, or one file holding a take's ``(frames, values)``
    array; (sequence, implausible frame count)."""
    vecs = []
    for f in files:
        try:
            v = np.load(f, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:  # EOFError: an empty file
            raise InputError(f"cannot read {f}: {exc}") from None
        if v.ndim >= 2 and len(files) == 1:  # a whole take in one file
            return frames_to_sequence(as_take(v), str(f), hand, mirrored, fps, meta)
        if v.ndim >= 2:
            raise InputError(f"{f} holds a whole take {tuple(v.shape)} among per-frame files "
                             f"of {f.parent}; keep takes and single frames apart")
        vecs.append(np.asarray(v, np.float64).reshape(-1))
    if not vecs:
        raise InputError("no frames")
    if len({v.size for v in vecs}) > 1:
        raise InputError(f"frames of different lengths {sorted({v.size for v in vecs})} "
                         f"in {files[0].parent}")
    return frames_to_sequence(np.stack(vecs), str(files[0].parent), hand, mirrored, fps, meta)


def as_take(arr: np.ndarray) -> np.ndarray:
    """A whole take's array as ``(frames, values)``: ``(T, D)`` as it is; a batch of one take
    ``(1, T, D)``, as the tutorials' predict calls hold it; points ``(T, 21, 3)``,
    ``(T, 2, 21, 3)`` and the like, flattened per frame. :func:`frames_to_sequence` then
    checks that the values per frame are a layout's."""
    a = np.asarray(arr)
    if a.ndim == 3 and a.shape[0] == 1 and a.shape[2] in LAYOUTS:
        return a[0]
    if a.ndim >= 3 and a.shape[-1] == 3 and int(np.prod(a.shape[1:])) in LAYOUTS:
        return a.reshape(len(a), -1)
    return a  # anything else is named by its shape


def frames_to_sequence(frames: np.ndarray, source: str, hand: str = "right",
                       mirrored: bool = False, fps: float = 30.0, meta: dict | None = None
                       ) -> tuple[LandmarkSequence, int]:
    """``(T, D)`` per-frame vectors of one take (a layout of the table above) as a
    LandmarkSequence in the one convention; (sequence, implausible frame count)."""
    frames = np.asarray(frames, np.float64)
    choices = ", ".join(f"{k} ({v})" for k, v in LAYOUTS.items())
    if frames.ndim != 2:
        raise InputError(f"{source}: an array of shape {tuple(frames.shape)}; expected (frames, "
                         f"values) with values one of {choices}")
    if frames.shape[1] not in LAYOUTS:
        raise InputError(f"{source}: frame vectors of {frames.shape[1]} values; expected one of "
                         f"{choices}")
    had_nan = not np.isfinite(frames).all()
    if had_nan:
        frames = np.nan_to_num(frames, nan=0.0, posinf=0.0, neginf=0.0)
    keep = len(frames)
    while keep > 0 and not frames[keep - 1].any():  # trailing padding
        keep -= 1
    if keep == 0:
        raise InputError(f"{source}: no frame holds a landmark (every value is "
                         f"{'zero or NaN' if had_nan else 'zero'})")
    # a one-hand vector names the signer's hand; a mirrored recording shows it in the other
    # slot, which mirrored() below swaps back
    slot_hand = ("left" if hand == "right" else "right") if mirrored else hand
    hands, pose = split_vector(frames[:keep], slot_hand)
    bad = implausible_frames(hands)
    present = ~(hands == 0.0).all(axis=(2, 3))
    seq = LandmarkSequence(hands.astype(np.float32), present, present.astype(np.float32), None,
                           fps, source, f"{EXTRACTOR}-{LAYOUTS[frames.shape[1]]}",
                           (0, 0), dict(meta or {}),
                           None if pose is None else pose.astype(np.float32))
    if mirrored:
        seq = seq.mirrored()
    return canonicalize(seq), bad


def take_files(folder: Path) -> list[Path]:
    """A take folder's per-frame files, in natural frame order (2.npy before 10.npy)."""
    return sorted((p for p in Path(folder).glob("*.npy") if not p.name.startswith(".")),
                  key=_natural)  # hidden: temporaries, macOS ._ files


def _is_take(p: Path) -> bool:
    """Whether a flat folder's file holds a whole take (an array of 2 or more dimensions)
    rather than one frame; only the header is read. An unreadable file counts as a frame, so
    read_npy_clip names it."""
    try:
        return np.load(p, mmap_mode="r", allow_pickle=False).ndim >= 2
    except (OSError, ValueError, EOFError):
        return False


def _clips(gloss_dir: Path, clip_frames: int) -> list[tuple[str, list[Path]]]:
    seq_dirs = sorted((d for d in gloss_dir.iterdir() if d.is_dir()), key=_natural)
    if seq_dirs:
        return [(d.name, take_files(d)) for d in seq_dirs]
    flat = sorted((p for p in gloss_dir.glob("*.npy") if not p.name.startswith(".")), key=_natural)
    takes = {p for p in flat if _is_take(p)}
    frames = [p for p in flat if p not in takes]
    return [(p.stem, [p]) for p in flat if p in takes] + [
        (f"{i // clip_frames:04d}", frames[i:i + clip_frames])
        for i in range(0, len(frames) - clip_frames + 1, clip_frames)]


def convert(root: Path, out: Path, config: AdapterConfig) -> dict[str, Any]:
    from dataclasses import replace

    hand, clip_frames, keep_implausible = config.hand, config.clip_frames, config.keep_implausible
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"folder not found: {root}")
    if hand not in ("left", "right"):
        raise InputError(f"unknown hand {hand!r}; choose one of: left, right")
    gloss_dirs = sorted(d for d in root.iterdir() if d.is_dir() and d.resolve() != out.resolve())
    if not gloss_dirs:
        raise InputError(f"{root} has no GLOSS/ sub-folders (expected ROOT/GLOSS/SEQ/FRAME.npy)")
    mapper = GlossMapper(config)
    samples: list[Sample] = []
    failures: list[dict] = []
    implausible: dict[str, int] = {}
    layouts: dict[str, int] = {}
    outside = 0  # sequences no signer range holds (left out)
    for d in gloss_dirs:
        gloss = mapper(d.name)
        if gloss is None:
            continue
        clips = _clips(d, clip_frames)
        for name, files in clips:
            if not files:
                continue
            group = f"{d.name}/{name}"
            if config.signer_ranges:
                signer = signer_of(config.signer_ranges, int(name)) if name.isdigit() else None
                if signer is None:
                    outside += 1
                    continue
                group = signer
            if not mapper.admit(gloss):
                break
            rel = Path("landmarks") / d.name / f"{name}.npz"
            try:
                seq, bad = read_npy_clip(files, hand, config.mirrored, config.fps,
                                         {"gloss": gloss, "participant": group,
                                          "sequence": f"{d.name}/{name}"})
            except InputError as exc:
                failures.append({"input": str(d / name), "reason": str(exc)})
                mapper.kept[gloss] -= 1
                continue
            if bad > 0.1 * len(seq) and not keep_implausible:
                implausible[f"{d.name}/{name}"] = bad
                mapper.kept[gloss] -= 1
                continue
            layouts[seq.extractor] = layouts.get(seq.extractor, 0) + 1
            seq.save(out / rel)
            samples.append(Sample(participant=group, video="", gloss=gloss, split="train",
                                  landmarks=rel.as_posix()))
    rep = finish("npy", root, out, samples, mapper, replace(config, splits="signer"),
                 {"layouts": layouts, "failed": len(failures), "failures": failures[:20],
                  "skipped_implausible": len(implausible),
                  "implausible_examples": dict(list(implausible.items())[:10]),
                  "mirrored": config.mirrored, "hand": hand,
                  **({"outside_signer_ranges": outside,
                      "signer_ranges": [list(r) for r in config.signer_ranges]}
                     if config.signer_ranges else {})})
    # the layout stores no signer ids: only named ranges make the splits signer-disjoint
    rep["signer_disjoint"] = bool(config.signer_ranges) and rep["signer_disjoint"]
    return rep


__all__ = ["LAYOUTS", "as_take", "convert", "implausible_frames", "read_npy_clip", "split_vector"]
