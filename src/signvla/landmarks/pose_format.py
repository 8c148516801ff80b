"""Read and write pose-format ``.pose`` files (sign-language-processing/pose), MediaPipe Holistic
layout, so landmarks flow between SignVLA and that ecosystem.

The binary format, implemented here from its specification (little-endian throughout; no
dependency on the ``pose-format`` package, which the tests use to check compatibility):

header
    ``<f`` version (0.2 when we write; 0.0, 0.1 and 0.2 are read) ·
    ``<HHH`` width, height, depth · ``<H`` number of components, then per component:
    name and point format as strings (``<H`` byte length + UTF-8), ``<HHH`` number of points,
    limbs and colours, the point names (strings), limbs ``<HH`` each, colours ``<HHH`` each.
body v0.2
    ``<f`` fps · ``<I`` frames · ``<H`` people · float32 data (frames, people, points, dims) ·
    float32 confidence (frames, people, points). ``dims`` = longest point format - 1 ("XYZC" -> 3).
body v0.1
    ``<H`` fps · ``<H`` frames (unreliable; the count is inferred from the bytes left) ·
    ``<H`` people · data and confidence as in v0.2.
body v0.0
    ``<H`` fps, ``<H`` frames, then per frame ``<H`` people and per person ``<h`` id and every
    component's points as float32 (dims + confidence) interleaved.

A point is missing when its confidence is 0. Holistic files (what ``pose-format``'s
``load_holistic`` writes) have the components POSE_LANDMARKS (33), FACE_LANDMARKS (468),
LEFT_HAND_LANDMARKS (21), RIGHT_HAND_LANDMARKS (21) and POSE_WORLD_LANDMARKS (33), point format
XYZC, with x and y in *pixels* (MediaPipe's normalised value times width/height) and z as
MediaPipe gives it. LEFT/RIGHT are the signer's hands, the same convention as our slots.
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signvla.errors import InputError
from signvla.files import atomic_write_bytes
from signvla.landmarks.sequence import (
    HAND_LANDMARK_NAMES,
    NUM_HAND_LANDMARKS,
    NUM_POSE_LANDMARKS,
    POSE_LANDMARK_NAMES,
    LandmarkSequence,
)

WRITE_VERSION = 0.2
DEFAULT_SIZE = (1000, 1000)  # pose-format's own default when a video's size is unknown
NUM_FACE_LANDMARKS = 468

# MediaPipe's connection lists (facts of the topology, as sorted (a, b) pairs).
POSE_LIMBS: tuple[tuple[int, int], ...] = (
    (0, 1), (0, 4), (1, 2), (2, 3), (3, 7), (4, 5), (5, 6), (6, 8), (9, 10), (11, 12), (11, 13),
    (11, 23), (12, 14), (12, 24), (13, 15), (14, 16), (15, 17), (15, 19), (15, 21), (16, 18),
    (16, 20), (16, 22), (17, 19), (18, 20), (23, 24), (23, 25), (24, 26), (25, 27), (26, 28),
    (27, 29), (27, 31), (28, 30), (28, 32), (29, 31), (30, 32),
)  # fmt: skip
HAND_LIMBS: tuple[tuple[int, int], ...] = (
    (0, 1), (0, 5), (0, 17), (1, 2), (2, 3), (3, 4), (5, 6), (5, 9), (6, 7), (7, 8), (9, 10),
    (9, 13), (10, 11), (11, 12), (13, 14), (13, 17), (14, 15), (15, 16), (17, 18), (18, 19),
    (19, 20),
)  # fmt: skip
# one colour per finger (thumb, index, middle, ring, pinky) and the wrist, cycled over limbs
_HAND_COLORS = ((232, 232, 232), (192, 0, 0), (0, 0, 192), (0, 192, 0), (0, 192, 192),
                (255, 128, 0))


@dataclass
class PoseComponent:
    """One named group of points in a .pose header."""

    name: str  # e.g. "LEFT_HAND_LANDMARKS"
    points: list[str]  # point names, in storage order
    limbs: list[tuple[int, int]]  # point-index pairs to draw
    colors: list[tuple[int, int, int]]  # RGB colours for drawing
    format: str = "XYZC"  # one letter per stored value; the last (C) is the confidence


@dataclass
class PoseFile:
    """A decoded .pose file (all people kept)."""

    version: float  # header version as stored (0.0, 0.1, 0.2)
    width: int  # video width in pixels
    height: int  # video height in pixels
    depth: int  # depth range (0 for 2-D / MediaPipe data)
    components: list[PoseComponent]  # header components, in storage order
    fps: float  # frames per second
    data: np.ndarray  # (frames, people, points, dims) float32
    confidence: np.ndarray  # (frames, people, points) float32; 0 = missing

    @property
    def dims(self) -> int:
        return max(len(c.format) for c in self.components) - 1

    def component_slice(self, name: str) -> slice:
        off = 0
        for c in self.components:
            if c.name == name:
                return slice(off, off + len(c.points))
            off += len(c.points)
        raise KeyError(name)

    def component(self, name: str) -> PoseComponent | None:
        return next((c for c in self.components if c.name == name), None)


# ---- binary reading -------------------------------------------------------------------------

class _Reader:
    def __init__(self, buf: bytes, where: str) -> None:
        self.buf, self.pos, self.where = buf, 0, where

    def need(self, n: int) -> None:
        if self.pos + n > len(self.buf):
            raise InputError(f"{self.where}: truncated .pose file (needs {n} bytes at offset "
                             f"{self.pos}, the file has {len(self.buf)})")

    def unpack(self, fmt: str) -> tuple:
        s = struct.Struct("<" + fmt)
        self.need(s.size)
        v = s.unpack_from(self.buf, self.pos)
        self.pos += s.size
        return v

    def string(self) -> str:
        (n,) = self.unpack("H")
        self.need(n)
        raw = self.buf[self.pos:self.pos + n]
        self.pos += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{self.where}: bad string in .pose header at offset "
                             f"{self.pos - n}") from None

    def floats(self, shape: tuple[int, ...]) -> np.ndarray:
        n = int(np.prod(shape))
        self.need(4 * n)
        a = np.frombuffer(self.buf, "<f4", n, self.pos).reshape(shape).astype(np.float32)
        self.pos += 4 * n
        return a

    def left(self) -> int:
        return len(self.buf) - self.pos


def parse_pose(buf: bytes, where: str = "<bytes>") -> PoseFile:
    """Decode a whole .pose file."""
    r = _Reader(buf, where)
    (version,) = r.unpack("f")
    v = round(float(version), 3)
    if v not in (0.0, 0.1, 0.2):
        raise InputError(f"{where}: not a .pose file or unknown version {version!r} "
                         f"(supported: 0.0, 0.1, 0.2)")
    width, height, depth = r.unpack("HHH")
    (ncomp,) = r.unpack("H")
    comps = []
    for _ in range(ncomp):
        name, fmt = r.string(), r.string()
        npts, nlimbs, ncolors = r.unpack("HHH")
        points = [r.string() for _ in range(npts)]
        limbs = [tuple(r.unpack("HH")) for _ in range(nlimbs)]
        colors = [tuple(r.unpack("HHH")) for _ in range(ncolors)]
        comps.append(PoseComponent(name, points, limbs, colors, fmt))  # type: ignore[arg-type]
    if not comps:
        raise InputError(f"{where}: .pose header has no components")
    dims = max(len(c.format) for c in comps) - 1
    npoints = sum(len(c.points) for c in comps)
    if v == 0.2:
        (fps,) = r.unpack("f")
        frames, people = r.unpack("IH")
        data = r.floats((frames, people, npoints, dims))
        conf = r.floats((frames, people, npoints))
    elif v == 0.1:
        fps, _, people = r.unpack("HHH")
        per = people * npoints * (dims + 1) * 4
        frames = r.left() // per if per else 0
        data = r.floats((frames, people, npoints, dims))
        conf = r.floats((frames, people, npoints))
    else:  # 0.0: frames of people of components, confidence interleaved as the last value
        fps, frames = r.unpack("HH")
        data = np.zeros((frames, 1, npoints, dims), np.float32)
        conf = np.zeros((frames, 1, npoints), np.float32)
        for f in range(frames):
            (people,) = r.unpack("H")
            for pid in range(people):
                r.unpack("h")  # person id
                off = 0
                for c in comps:
                    pts = r.floats((len(c.points), len(c.format)))
                    if pid == 0:
                        k = len(c.format) - 1
                        data[f, 0, off:off + len(c.points), :k] = pts[:, :k]
                        conf[f, 0, off:off + len(c.points)] = pts[:, -1]
                    off += len(c.points)
    return PoseFile(float(version), int(width), int(height), int(depth), comps, float(fps),
                    data, conf)


def read_pose_file(path: str | os.PathLike) -> PoseFile:
    p = Path(path)
    try:
        buf = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f".pose file not found: {p}") from None
    except OSError as exc:
        raise InputError(f"cannot read {p}: {exc}") from None
    return parse_pose(buf, str(p))


# ---- binary writing -------------------------------------------------------------------------

def _str(out: io.BytesIO, s: str) -> None:
    b = s.encode("utf-8")
    out.write(struct.pack("<H", len(b)))
    out.write(b)


def encode_pose(pf: PoseFile) -> bytes:
    """Encode as a version-0.2 .pose file."""
    for name, v in (("width", pf.width), ("height", pf.height), ("depth", pf.depth)):
        if not 0 <= v <= 0xFFFF:
            raise InputError(f".pose {name} must be in 0..65535, got {v}")
    dims, npoints = pf.dims, sum(len(c.points) for c in pf.components)
    if pf.data.ndim != 4 or pf.data.shape[2:] != (npoints, dims):
        raise InputError(f".pose data must be (frames, people, {npoints}, {dims}), "
                         f"got {pf.data.shape}")
    if pf.confidence.shape != pf.data.shape[:3]:
        raise InputError(f".pose confidence must be {pf.data.shape[:3]}, got {pf.confidence.shape}")
    out = io.BytesIO()
    out.write(struct.pack("<f", WRITE_VERSION))
    out.write(struct.pack("<HHH", pf.width, pf.height, pf.depth))
    out.write(struct.pack("<H", len(pf.components)))
    for c in pf.components:
        _str(out, c.name)
        _str(out, c.format)
        out.write(struct.pack("<HHH", len(c.points), len(c.limbs), len(c.colors)))
        for pt in c.points:
            _str(out, pt)
        for a, b in c.limbs:
            out.write(struct.pack("<HH", a, b))
        for rgb in c.colors:
            out.write(struct.pack("<HHH", *rgb))
    frames, people = pf.data.shape[:2]
    out.write(struct.pack("<f", pf.fps))
    out.write(struct.pack("<I", frames))
    out.write(struct.pack("<H", people))
    out.write(np.ascontiguousarray(pf.data, "<f4").tobytes())
    out.write(np.ascontiguousarray(pf.confidence, "<f4").tobytes())
    return out.getvalue()


def write_pose_file(pf: PoseFile, path: str | os.PathLike) -> Path:
    """Write atomically (temp file + rename)."""
    return atomic_write_bytes(path, encode_pose(pf))


# ---- LandmarkSequence <-> Holistic .pose ----------------------------------------------------

def _face_limbs() -> list[tuple[int, int]]:
    """MediaPipe's face-mesh tessellation when mediapipe is installed (drawing only)."""
    try:
        from mediapipe.python.solutions.face_mesh_connections import FACEMESH_TESSELATION
    except Exception:
        return []
    return sorted((int(a), int(b)) for a, b in FACEMESH_TESSELATION)


def holistic_components() -> list[PoseComponent]:
    """The five components of pose-format's MediaPipe Holistic layout (576 points, XYZC)."""
    hand = lambda name: PoseComponent(  # noqa: E731
        name, list(HAND_LANDMARK_NAMES), list(HAND_LIMBS),
        [_HAND_COLORS[i % len(_HAND_COLORS)] for i in range(len(HAND_LIMBS))])
    return [
        PoseComponent("POSE_LANDMARKS", list(POSE_LANDMARK_NAMES), list(POSE_LIMBS),
                      [(255, 0, 0)]),
        PoseComponent("FACE_LANDMARKS", [str(i) for i in range(NUM_FACE_LANDMARKS)],
                      _face_limbs(), [(128, 0, 0)]),
        hand("LEFT_HAND_LANDMARKS"),
        hand("RIGHT_HAND_LANDMARKS"),
        PoseComponent("POSE_WORLD_LANDMARKS", list(POSE_LANDMARK_NAMES), list(POSE_LIMBS),
                      [(255, 0, 0)]),
    ]


def sequence_to_pose(seq: LandmarkSequence, image_size: tuple[int, int] | None = None) -> PoseFile:
    """A Holistic-layout PoseFile for ``seq``: hands (and body pose, if the sequence has one).

    Coordinates become pixels of ``image_size`` (default: the sequence's, else 1000x1000 as
    pose-format assumes). Face and world pose are written as missing (confidence 0); hand world
    coordinates have no place in this layout and are not exported."""
    w, h = image_size or (seq.image_size if seq.image_size[0] > 0 else DEFAULT_SIZE)
    comps = holistic_components()
    t = len(seq)
    npts = sum(len(c.points) for c in comps)
    data = np.zeros((t, 1, npts, 3), np.float32)
    conf = np.zeros((t, 1, npts), np.float32)
    scale = np.array([w, h, 1.0], np.float32)
    pf = PoseFile(WRITE_VERSION, int(w), int(h), 0, comps, seq.fps, data, conf)
    for slot, name in ((0, "LEFT_HAND_LANDMARKS"), (1, "RIGHT_HAND_LANDMARKS")):
        sl = pf.component_slice(name)
        m = seq.present[:, slot]
        data[m, 0, sl] = seq.landmarks[m, slot] * scale
        conf[m, 0, sl] = np.maximum(seq.score[m, slot], 1e-3)[:, None]
    if seq.pose is not None:
        sl = pf.component_slice("POSE_LANDMARKS")
        vis = seq.pose[:, :, 3]
        data[:, 0, sl] = np.where(vis[..., None] > 0, seq.pose[:, :, :3] * scale, 0.0)
        conf[:, 0, sl] = vis
    return pf


def _hand_order(c: PoseComponent, where: str) -> list[int]:
    if len(c.points) != NUM_HAND_LANDMARKS:
        raise InputError(f"{where}: component {c.name} has {len(c.points)} points, "
                         f"expected {NUM_HAND_LANDMARKS}")
    names = [p.upper() for p in c.points]
    if set(names) == set(HAND_LANDMARK_NAMES):
        return [names.index(n) for n in HAND_LANDMARK_NAMES]
    return list(range(NUM_HAND_LANDMARKS))  # unnamed points: MediaPipe order by position


def pose_to_sequence(pf: PoseFile, source: str = "", person: int = 0) -> LandmarkSequence:
    """Hands (slot 0 = LEFT_HAND_LANDMARKS) and body pose of one person of a .pose file."""
    where = source or "<pose>"
    names = [c.name for c in pf.components]
    for need in ("LEFT_HAND_LANDMARKS", "RIGHT_HAND_LANDMARKS"):
        if need not in names:
            raise InputError(f"{where}: no {need} component (found: {', '.join(names)}); "
                             f"expected MediaPipe Holistic component names")
    t, people = pf.data.shape[:2]
    if people == 0 and t > 0:
        raise InputError(f"{where}: .pose file has no people")
    if t and not 0 <= person < people:
        raise InputError(f"{where}: person {person} not in file ({people} people)")
    w = pf.width if pf.width > 0 else 1
    h = pf.height if pf.height > 0 else 1
    dims = pf.dims
    # pose-format's Pose.normalize() (shoulder-centred, in shoulder widths) leaves pixel space:
    # such coordinates are isotropic already, and z was scaled by the same factor while still
    # in MediaPipe's width units, so it needs the width back (see landmarks.convention).
    unplaced = _looks_normalized(pf, person, w, h)
    lm = np.zeros((t, 2, NUM_HAND_LANDMARKS, 3), np.float32)
    score = np.zeros((t, 2), np.float32)
    present = np.zeros((t, 2), bool)
    k = min(dims, 3)
    inv = (np.array([1.0, 1.0, float(w)], np.float32) if unplaced else
           np.array([1.0 / w, 1.0 / h, 1.0], np.float32))[:k]
    for slot, name in ((0, "LEFT_HAND_LANDMARKS"), (1, "RIGHT_HAND_LANDMARKS")):
        sl = pf.component_slice(name)
        order = _hand_order(pf.component(name), where)  # type: ignore[arg-type]
        d = pf.data[:, person, sl][:, order] if t else np.zeros((0, 21, dims), np.float32)
        c = pf.confidence[:, person, sl][:, order] if t else np.zeros((0, 21), np.float32)
        ok = c > 0
        present[:, slot] = ok.any(axis=1)
        lm[:, slot, :, :k] = np.where(ok[..., None], d[..., :k] * inv, 0.0)
        score[:, slot] = np.where(present[:, slot],
                                  c.sum(axis=1) / np.maximum(ok.sum(axis=1), 1), 0.0)
    pose = None
    pc = pf.component("POSE_LANDMARKS")
    if pc is not None and len(pc.points) == NUM_POSE_LANDMARKS and t:
        sl = pf.component_slice("POSE_LANDMARKS")
        d, c = pf.data[:, person, sl], pf.confidence[:, person, sl]
        pose = np.zeros((t, NUM_POSE_LANDMARKS, 4), np.float32)
        pose[..., :k] = np.where(c[..., None] > 0, d[..., :k] * inv, 0.0)
        pose[..., 3] = np.clip(c, 0.0, None)
    bad = ~np.isfinite(lm[present]).all(axis=(1, 2)) if present.any() else np.zeros(0, bool)
    if bad.any():
        raise InputError(f"{where}: NaN/inf coordinates in {int(bad.sum())} present hands")
    from signvla.landmarks.convention import canonicalize

    size = (pf.width, pf.height) if pf.width > 0 and pf.height > 0 and not unplaced else (0, 0)
    seq = LandmarkSequence(lm, present, score, None, pf.fps if pf.fps > 0 else 30.0, source or "",
                           f"pose-format-v{pf.version:.1f}", size, {}, pose)
    return canonicalize(seq, xy="unplaced" if unplaced else "auto")


def _looks_normalized(pf: PoseFile, person: int, w: int, h: int) -> bool:
    """True when the hands are not in pixels of a (w, h) frame: a median hand size
    |middle MCP - wrist| under 2 units in a frame over 2 pixels wide, as
    ``Pose.normalize()`` leaves them (about 0.3 shoulder widths)."""
    if w <= 2 or h <= 2 or pf.data.shape[0] == 0:
        return False
    sizes = []
    for name in ("LEFT_HAND_LANDMARKS", "RIGHT_HAND_LANDMARKS"):
        sl = pf.component_slice(name)
        order = _hand_order(pf.component(name), "<pose>")  # type: ignore[arg-type]
        d = pf.data[:, person, sl][:, order, :2].astype(np.float64)
        ok = (pf.confidence[:, person, sl][:, order] > 0).all(axis=1)
        if ok.any():
            sizes.append(np.linalg.norm(d[ok, 9] - d[ok, 0], axis=-1))
    return bool(sizes) and float(np.median(np.concatenate(sizes))) < 2.0


def read_pose(path: str | os.PathLike, person: int = 0) -> LandmarkSequence:
    """A .pose file (Holistic layout) as a LandmarkSequence."""
    return pose_to_sequence(read_pose_file(path), str(path), person)


def write_pose(seq: LandmarkSequence, path: str | os.PathLike,
               image_size: tuple[int, int] | None = None) -> Path:
    """Write ``seq`` as a Holistic-layout .pose file (version 0.2), atomically."""
    return write_pose_file(sequence_to_pose(seq, image_size), path)


def to_pose_format(seq: LandmarkSequence, image_size: tuple[int, int] | None = None):
    """A ``pose_format.Pose`` object (needs the optional ``pose-format`` package)."""
    from signvla._optional import require

    pose_mod = require("pose_format", extra="dev", purpose="pose_format.Pose objects")
    return pose_mod.Pose.read(encode_pose(sequence_to_pose(seq, image_size)))


def from_pose_format(pose, source: str = "") -> LandmarkSequence:
    """A LandmarkSequence from a ``pose_format.Pose`` object."""
    buf = io.BytesIO()
    pose.write(buf)
    return pose_to_sequence(parse_pose(buf.getvalue(), source or "<pose_format.Pose>"), source)


__all__ = ["PoseComponent", "PoseFile", "encode_pose", "from_pose_format", "holistic_components",
           "parse_pose", "pose_to_sequence", "read_pose", "read_pose_file", "sequence_to_pose",
           "to_pose_format", "write_pose", "write_pose_file"]
