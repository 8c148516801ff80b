"""What every dataset adapter shares: the config, gloss mapping, video linking, split making.

An adapter reads one corpus in its upstream layout and writes the dataset contract
(:mod:`signvla.data.dataset`): ``OUT/splits.csv`` plus the clips (linked or copied into
``OUT/videos/``) or, for landmark corpora, ``OUT/landmarks/*.npz``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from signvla.console import warn
from signvla.data.dataset import SPLITS, Sample, stratified_signer_splits, write_splits
from signvla.errors import InputError
from signvla.files import atomic_path
from signvla.vocab import VOCABULARIES

LINK_MODES = ("symlink", "copy", "none")
SPLIT_MODES = ("keep", "signer")


@dataclass(frozen=True)
class AdapterConfig:
    """How to turn a corpus into a SignVLA dataset."""

    vocabulary: str = "commands"  # registry name (commands, alphabet, ...), "all", or "A,B,C"
    gloss_map: dict[str, str] = field(default_factory=dict)  # upstream gloss -> our gloss, wins first
    strip_variants: bool = True  # APPLE1 / apple_2 -> APPLE (ASL Citizen / ASL-LEX variant digits)
    splits: str = "keep"  # keep the corpus's splits, or make signer-disjoint ones ("signer")
    fractions: tuple[float, float, float] = (0.64, 0.16, 0.20)  # train/val/test when making splits
    seed: int = 0  # seed of the signer shuffle when making splits
    link: str = "symlink"  # how clips get into OUT/videos: symlink, copy, or none (refer in place)
    limit_per_gloss: int | None = None  # keep at most N clips per gloss (small subsets); None = all
    fps: float = 30.0  # frame rate to record where the corpus does not store one (GISLR)
    mirrored: bool = False  # GISLR: the recordings were selfie-mirrored (swap hands, flip x)
    signer_pattern: str = r"^(?P<signer>[A-Za-z]*\d+)[_\-]"  # folder adapter: signer id in a file name
    csv: str | None = None  # GISLR: the clip table (default train.csv), relative to ROOT or absolute
    hand: str = "right"  # npy adapter: which hand a 63-value one-hand vector is
    clip_frames: int = 16  # npy adapter: frames per clip of a flat GLOSS/FRAME.npy folder
    keep_implausible: bool = False  # npy adapter: keep sequences that are not MediaPipe output
    signer_ranges: tuple[tuple[str, int, int], ...] = ()  # npy adapter: (signer, first, last)
    #   sequence numbers each signer recorded (tutorial collectors number every signer's takes
    #   from a start index); sequences outside every range are left out: their signer is unknown
    image_size: str = "keep"  # landmark files the corpus stores without a frame size: "keep"
    #   (read at aspect 1), "estimate" (the aspect the data set's hands give,
    #   signvla.landmarks.aspect), or "WxH" (the camera's size, where the user knows it)

    def __post_init__(self) -> None:
        if self.splits not in SPLIT_MODES:
            raise KeyError(f"unknown split mode {self.splits!r}; choose one of: {', '.join(SPLIT_MODES)}")
        if self.link not in LINK_MODES:
            raise KeyError(f"unknown link mode {self.link!r}; choose one of: {', '.join(LINK_MODES)}")
        if len(self.fractions) != 3 or any(f < 0 for f in self.fractions) or \
                abs(sum(self.fractions) - 1.0) > 1e-6:
            raise ValueError(f"fractions must be three non-negative numbers summing to 1, "
                             f"got {self.fractions}")
        if self.limit_per_gloss is not None and self.limit_per_gloss < 1:
            raise ValueError(f"limit_per_gloss must be >= 1, got {self.limit_per_gloss}")
        if self.hand not in ("left", "right"):
            raise ValueError(f"unknown hand {self.hand!r}; choose one of: left, right")
        if self.clip_frames < 1:
            raise ValueError(f"clip_frames must be >= 1, got {self.clip_frames}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        for r in self.signer_ranges:
            if len(r) != 3 or not str(r[0]) or int(r[1]) < 0 or int(r[2]) < int(r[1]):
                raise ValueError(f"bad signer range {r!r}: expected (signer, first, last) with "
                                 "0 <= first <= last")
        parse_image_size(self.image_size)
        try:
            re.compile(self.signer_pattern)
        except re.error as exc:
            raise ValueError(f"bad signer_pattern {self.signer_pattern!r}: {exc}") from None
        self.glosses()  # validates the vocabulary

    def glosses(self) -> frozenset[str] | None:
        """The target glosses (upper case), or None for "all"."""
        v = self.vocabulary.strip()
        if v.lower() == "all":
            return None
        if v in VOCABULARIES:
            return frozenset(VOCABULARIES[v])
        if "," in v:  # a gloss list; one gloss is written "APPLE,"
            items = frozenset(g.strip().upper() for g in v.split(",") if g.strip())
            if items:
                return items
        raise KeyError(f"unknown vocabulary {v!r}; choose one of: {', '.join(VOCABULARIES)}, "
                       f"all, or a comma-separated gloss list")


def normalize_gloss(raw: str, strip_variants: bool = True) -> str:
    """Upstream gloss -> our spelling: upper case, letters and digits only, and (by default)
    without a trailing variant number. ASL Citizen writes ``APPLE``, ``REMEMBER2``,
    ``THINKCHIN``; ASL-LEX ``remember_2``; WLASL and GISLR lower case (``book``, ``tv``)."""
    g = re.sub(r"[^A-Z0-9]", "", raw.strip().upper())
    if strip_variants:
        base = re.sub(r"\d+$", "", g)
        g = base or g  # a gloss that is only digits ("1") keeps them
    return g


class GlossMapper:
    """Maps upstream glosses to target glosses and counts what was dropped and why."""

    def __init__(self, config: AdapterConfig) -> None:
        self.config = config
        self.targets = config.glosses()
        self.explicit = {k.strip().upper(): v.strip().upper() for k, v in config.gloss_map.items()}
        self.kept: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.variants: dict[str, set[str]] = {}

    def __call__(self, raw: str) -> str | None:
        up = raw.strip().upper()
        g = self.explicit.get(up) or normalize_gloss(raw, self.config.strip_variants)
        if not g or (self.targets is not None and g not in self.targets):
            self.dropped[up] += 1
            return None
        self.variants.setdefault(g, set()).add(raw.strip())
        return g

    def admit(self, gloss: str) -> bool:
        """Count a clip of ``gloss``; False once limit_per_gloss is reached."""
        lim = self.config.limit_per_gloss
        if lim is not None and self.kept[gloss] >= lim:
            return False
        self.kept[gloss] += 1
        return True

    def report(self) -> dict[str, Any]:
        missing = sorted(self.targets - set(self.kept)) if self.targets is not None else []
        merged = {g: sorted(v) for g, v in sorted(self.variants.items()) if len(v) > 1}
        return {"glosses": len(self.kept), "missing_glosses": missing,
                "merged_variants": merged, "dropped_rows_not_in_vocabulary": sum(self.dropped.values())}


def load_gloss_map(path: str | os.PathLike | None) -> dict[str, str]:
    """A gloss map from a JSON object file or a two-column CSV (upstream,target)."""
    if not path:
        return {}
    p = Path(path)
    if not p.is_file():
        raise InputError(f"gloss map not found: {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"gloss map {p} is not a UTF-8 text file ({exc})") from None
    if p.suffix.lower() == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{p}: not valid JSON: {exc}") from None
        if not isinstance(d, dict) or not all(isinstance(v, str) for v in d.values()):
            raise InputError(f"{p}: expected a JSON object of upstream gloss -> gloss")
        return {str(k): v for k, v in d.items()}
    import csv

    out = {}
    for i, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or row[0].startswith("#"):
            continue
        if len(row) < 2:
            raise InputError(f"{p} line {i}: expected 'upstream,gloss', got {row}")
        out[row[0].strip()] = row[1].strip()
    return out


def place_video(src: Path, out: Path, rel: str, mode: str) -> str:
    """Make ``src`` reachable from the dataset folder ``out``; the path to store, relative."""
    if mode == "none":
        return Path(os.path.relpath(src.resolve(), out.resolve())).as_posix()
    dst = out / "videos" / rel
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        if mode == "symlink" and dst.is_symlink() and dst.resolve() == src.resolve():
            return Path("videos", rel).as_posix()
        if mode == "copy" and dst.is_file() and not dst.is_symlink() and \
                dst.stat().st_size == src.stat().st_size:
            return Path("videos", rel).as_posix()
        dst.unlink()
    if mode == "symlink":
        os.symlink(src.resolve(), dst)
    else:
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
    return Path("videos", rel).as_posix()


def make_splits(samples: list[Sample], config: AdapterConfig) -> tuple[list[Sample], bool]:
    """Signer-disjoint splits (config.splits == "signer"); returns (samples, signer_disjoint)."""
    from dataclasses import replace

    if config.splits == "keep":
        return samples, _disjoint(samples)
    signers = sorted({s.participant for s in samples})
    if len(signers) < 3:
        raise InputError(f"only {len(signers)} signer(s) ({', '.join(signers)}) among "
                         f"{len(samples)} clips: signer-disjoint splits need at least 3")
    table = stratified_signer_splits(samples, config.fractions, config.seed)
    out = [replace(s, split=table[s.participant]) for s in samples]
    return out, True


def _disjoint(samples: Iterable[Sample]) -> bool:
    seen: dict[str, set[str]] = {}
    for s in samples:
        seen.setdefault(s.participant, set()).add(s.split)
    shared = sorted(p for p, sp in seen.items() if len(sp) > 1)
    if shared:
        warn(f"the corpus's own splits share signers {shared[:5]}"
             f"{' ...' if len(shared) > 5 else ''}; use --splits signer for signer-disjoint ones")
    return not shared


def parse_signer_ranges(text: str) -> tuple[tuple[str, int, int], ...]:
    """``"alex:0-29,danial:30-59"`` -> ``(("alex", 0, 29), ("danial", 30, 59))`` (InputError
    naming the bad part otherwise; ranges must not overlap)."""
    out: list[tuple[str, int, int]] = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        m = re.fullmatch(r"([^:\s]+):(\d+)-(\d+)", part)
        if not m or int(m.group(2)) > int(m.group(3)):
            raise InputError(f"bad signer range {part!r}; expected NAME:FIRST-LAST with FIRST <= "
                             "LAST, e.g. alex:0-29,danial:30-59")
        out.append((m.group(1), int(m.group(2)), int(m.group(3))))
    if not out:
        raise InputError(f"no signer ranges in {text!r}; expected NAME:FIRST-LAST,...")
    spans = sorted(out, key=lambda r: r[1])
    for a, b in zip(spans, spans[1:], strict=False):
        if b[1] <= a[2]:
            raise InputError(f"signer ranges {a[0]}:{a[1]}-{a[2]} and {b[0]}:{b[1]}-{b[2]} overlap")
    return tuple(out)


def signer_of(ranges: tuple[tuple[str, int, int], ...], number: int) -> str | None:
    """The signer whose range holds sequence ``number``, or None."""
    for name, first, last in ranges:
        if first <= number <= last:
            return name
    return None


IMAGE_SIZE_MODES = ("keep", "estimate")
#: an estimate whose per-frame interquartile range spans more than this factor is flagged
#: (one camera, upright palms: 1.2-1.4 on the real sets of docs/datasets.md; WLASL's many
#: cameras 1.8; a set of mostly sideways palms 2.1)
UNCERTAIN_SPREAD = 1.75


def frame_size(text: str) -> tuple[int, int] | None:
    """"WxH" (or "W:H") -> (W, H); None when ``text`` is not a positive size."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX:]\s*(\d+)\s*", str(text))
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        return None
    return int(m.group(1)), int(m.group(2))


def parse_image_size(text: str) -> str | tuple[int, int]:
    """"keep", "estimate" or "WxH" -> the mode or (W, H); a ValueError naming the choices."""
    if text in IMAGE_SIZE_MODES:
        return text
    size = frame_size(text)
    if size is None:
        raise ValueError(f"bad image size {text!r}; choose one of: keep, estimate, or WxH "
                         f"(e.g. 1280x720)")
    return size


def apply_image_size(out: Path, samples: list[Sample], mode: str) -> dict[str, Any]:
    """Give the written landmark files that have no frame size one (``mode``: "estimate" or
    "WxH"; "keep" leaves them). One estimate for the whole data set: one clip's hands are too
    few to tell the aspect (docs/landmarks.md, "Files without a frame size")."""
    from signvla.landmarks.aspect import estimate_aspect, hand_frames
    from signvla.landmarks.sequence import LandmarkSequence

    how = parse_image_size(mode)
    rep: dict[str, Any] = {"mode": mode, "files": 0}
    if how == "keep":
        return rep
    todo, hands = [], []
    for p in dict.fromkeys(out / s.landmarks for s in samples if s.landmarks):
        seq = LandmarkSequence.load(p)  # two passes: a large corpus need not fit in memory
        if seq.image_size[0] <= 0 or seq.image_size[1] <= 0:
            todo.append(p)
            if how == "estimate":
                hands.append(hand_frames([seq])[::4])  # every 4th frame: neighbours agree
    if not todo:
        return rep
    if how == "estimate":
        est = estimate_aspect(np.concatenate(hands) if hands else np.zeros((0, 21, 3)))
        if est is None:
            warn(f"too few hands in {out} to estimate the aspect; its files stay without a "
                 f"frame size (read at aspect 1); give --image-size WxH if you know it")
            return rep
        size, note = est.image_size(), f"estimated from the data set's hands: {est.describe()}"
        rep.update(aspect=round(est.aspect, 4), low=round(est.low, 4), high=round(est.high, 4),
                   hand_frames=est.frames, uncertain=est.high / est.low > UNCERTAIN_SPREAD)
        if rep["uncertain"]:
            warn(f"the hands in {out} disagree on the aspect ({est.describe()}): several "
                 f"cameras, or palms seldom upright; {est.aspect:.2f} is written, give "
                 f"--image-size WxH if you know the camera")
    else:
        size, note = how, f"given: {how[0]}x{how[1]}"
        rep["aspect"] = round(how[0] / how[1], 4)
    for p in todo:
        seq = LandmarkSequence.load(p)
        seq.image_size = size
        seq.meta["image_size_source"] = note
        seq.save(p)
    rep.update(files=len(todo), image_size=list(size), source=note)
    return rep


def finish(kind: str, root: Path, out: Path, samples: list[Sample], mapper: GlossMapper,
           config: AdapterConfig, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Apply splits, give sizeless landmark files a frame size (``config.image_size``), write
    splits.csv, and report."""
    if not samples:
        why = extra or {}
        missing = why.get("missing_videos", 0)
        if missing:  # the rows were there; their video files were not
            raise InputError(f"{kind} at {root}: none of the {missing} clips' video files were "
                             f"found (e.g. {', '.join(map(str, why.get('missing_video_examples', [])[:3]))}); "
                             f"put the videos where the corpus lists them")
        failed = why.get("failures") or []
        if failed:  # clips of the vocabulary were there; none could be read
            raise InputError(f"{kind} at {root}: no clip could be read "
                             f"({why.get('failed', len(failed))} failed; the first: "
                             f"{failed[0]['reason']})")
        raise InputError(f"{kind} at {root}: no clips left after filtering to vocabulary "
                         f"{config.vocabulary!r} ({mapper.report()['dropped_rows_not_in_vocabulary']} "
                         f"rows dropped); try --vocab all or a --gloss-map")
    samples, disjoint = make_splits(samples, config)
    size = apply_image_size(out, samples, config.image_size)
    write_splits(out, samples)
    per_split = {sp: sum(s.split == sp for s in samples) for sp in SPLITS}
    rep = {"kind": kind, "root": str(root), "out": str(out), "samples": len(samples),
           "per_split": per_split, "signers": len({s.participant for s in samples}),
           "signer_disjoint": disjoint, "split_mode": config.splits, **mapper.report(),
           "image_size": size, **(extra or {})}
    return rep


__all__ = ["AdapterConfig", "GlossMapper", "IMAGE_SIZE_MODES", "LINK_MODES", "SPLIT_MODES", "finish",
           "apply_image_size", "frame_size", "load_gloss_map", "make_splits", "normalize_gloss",
           "parse_image_size", "parse_signer_ranges",
           "place_video", "signer_of"]
