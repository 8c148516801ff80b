"""Continuous synthetic signing: several signs in a row with idle gaps and ground-truth timings,
as landmarks and as rendered video; a FrameSource over it; MP4 and Y4M writers.

Ground truth: ``Stream.segments`` lists every sign core as ``{"gloss", "start", "end"}`` frame
indices (start inclusive, end exclusive, 30 fps) plus the IDLE gaps, in order; the same list is
in ``Stream.truth.meta["segments"]``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signvla.data.synth.generate import GENERATOR, ground_truth, resolve_signer, sample_rng
from signvla.data.synth.lexicon import get_sign, idle_variants
from signvla.data.synth.motion import FPS, Performance, build_timeline
from signvla.data.synth.variation import (
    SampleVariation,
    Signer,
    TrackingNoise,
    apply_tracking_noise,
    get_noise,
)
from signvla.errors import InputError
from signvla.files import atomic_path
from signvla.landmarks.sequence import LandmarkSequence
from signvla.vocab import IDLE


@dataclass
class Stream:
    """One continuous synthetic recording."""

    glosses: tuple[str, ...]  # the signs, in order
    performance: Performance  # joint trajectories
    truth: LandmarkSequence  # exact landmarks (meta: synthetic, segments, glosses)
    segments: list[dict]  # ground-truth timings, frames: {"gloss", "start", "end"}
    frames: np.ndarray | None = None  # (T, H, W, 3) uint8 when rendered

    @property
    def fps(self) -> float:
        return self.performance.fps

    def sign_segments(self) -> list[dict]:
        """Only the signs (no IDLE gaps), with times in seconds added."""
        return [{**s, "start_s": s["start"] / self.fps, "end_s": s["end"] / self.fps}
                for s in self.segments if s["gloss"] != IDLE]


def parse_glosses(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """'PICK BUTTER put in basket' -> ('PICK', 'BUTTER', 'PUT', 'IN', 'BASKET'); every gloss
    must exist in the synthetic lexicons (the error names the first that does not)."""
    items = text.replace(",", " ").split() if isinstance(text, str) else list(text)
    if not items:
        raise InputError("a stream needs at least one gloss, e.g. 'PICK BUTTER PUT IN BASKET YES'")
    out = []
    for g in items:
        try:
            get_sign(g)
        except KeyError as exc:
            raise InputError(str(exc.args[0])) from None
        out.append(g.strip().upper())
    return tuple(out)


def generate_stream(glosses: str | list[str], signer: Signer | int | str | None = None,
                    seed: int = 0, rep: int = 0, render: bool = False,
                    gap: tuple[float, float] = (0.5, 1.2), lead: tuple[float, float] = (0.6, 1.0),
                    noise: TrackingNoise | str | None = None,
                    variation: SampleVariation | None = None, optics: bool | None = None,
                    progress=None, real_hands=None) -> Stream:
    """Signs one after another separated by idle gaps of ``gap`` seconds (drawn per gap; IDLE
    variants drawn too), with ``lead`` seconds of idle before the first and after the last.

    ``noise`` degrades the landmark truth like MediaPipe would (rendered frames never are);
    ``optics`` is the renderer's lens switch (None: the renderer's default); ``progress(total)
    -> bar`` shows the rendering; ``real_hands`` (a :class:`~signvla.data.synth.realhands.
    HandBank`) gives the landmark truth real fingers before the noise (the rendered frames keep
    the synthetic hands, so it cannot go with ``render``)."""
    gl = parse_glosses(glosses)
    s = resolve_signer(signer, seed)
    if not (0 <= gap[0] <= gap[1]) or not (0 <= lead[0] <= lead[1]):
        raise InputError(f"gap {gap} and lead {lead} must be ranges of non-negative seconds")
    if real_hands is not None and render:
        raise InputError("real hands change the landmarks only; they cannot go with render")
    rng = sample_rng(s, " ".join(gl), rep, "stream")
    var = variation or SampleVariation()
    variants = idle_variants()
    items: list[tuple[str, dict]] = [(IDLE, {"variant": "rest", "seconds": rng.uniform(*lead)})]
    for i, g in enumerate(gl):
        if g == IDLE:
            items.append((IDLE, {"variant": str(rng.choice(variants)), "seconds": rng.uniform(*gap)}))
            continue
        items.append((g, {}))
        if i < len(gl) - 1:
            v = str(rng.choice(variants))
            items.append((IDLE, {"variant": v, "seconds": rng.uniform(*gap)}))
    items.append((IDLE, {"variant": "rest", "seconds": rng.uniform(*lead)}))
    perf = build_timeline(items, s, rng, var)
    truth = ground_truth(perf, {"glosses": list(gl), "seed": seed, "rep": rep, "stream": True})
    if real_hands is not None:
        from signvla.data.synth.realhands import transplant_hands

        truth, _ = transplant_hands(truth, real_hands,
                                    sample_rng(s, " ".join(gl), rep, "stream-real-hands"))
    if noise is not None:
        nz = get_noise(noise) if isinstance(noise, str) else noise
        lm, pr, wd, sc = apply_tracking_noise(truth.landmarks, truth.present, truth.world, nz,
                                              sample_rng(s, " ".join(gl), rep, "stream-noise"))
        truth = LandmarkSequence(lm, pr, sc, wd, truth.fps, truth.source,
                                 f"{GENERATOR} + tracking noise", truth.image_size, truth.meta)
    frames = None
    if render:
        from signvla.data.synth.render import HandRenderer

        with HandRenderer(s, optics=optics) as r:
            frames = r.render(perf, rng=sample_rng(s, " ".join(gl), rep, "render"),
                              progress=progress)
    return Stream(gl, perf, truth, perf.segments, frames)


class SyntheticSource:
    """A :class:`signvla.sources.FrameSource` over a synthetic stream: iterating yields
    :class:`signvla.sources.Frame` (RGB uint8 image, time in seconds, index) at 30 fps, rendered
    lazily frame by frame (no whole-clip buffer).

    ``truth`` and ``segments`` give the ground truth for what was signed."""

    def __init__(self, glosses: str | list[str], signer: Signer | int | str | None = None,
                 seed: int = 0, rep: int = 0, loop: bool = False, **stream_kw) -> None:
        self._stream = generate_stream(glosses, signer, seed, rep, render=False, **stream_kw)
        self.loop = bool(loop)  # start again at the end (a camera that never ends)
        self.fps = FPS
        cam = self._stream.performance.signer.camera
        self.size = (cam.width, cam.height)  # (width, height)
        self.name = f"synthetic:{self._stream.performance.signer.signer_id}:{' '.join(self._stream.glosses)}"
        self.num_frames = None if self.loop else len(self._stream.performance)  # None: endless
        self._renderer = None

    @property
    def truth(self) -> LandmarkSequence:
        return self._stream.truth

    @property
    def segments(self) -> list[dict]:
        return self._stream.segments

    def __len__(self) -> int:
        return len(self._stream.performance)

    def __iter__(self) -> Iterator:
        from signvla.data.synth.render import HandRenderer
        from signvla.sources import Frame

        perf = self._stream.performance
        if self._renderer is None:
            self._renderer = HandRenderer(perf.signer)
        k = 0
        while True:
            for i in range(len(perf)):
                image = self._renderer.capture(perf.joints[i], perf.elbows[i], perf.shoulders)
                yield Frame(image, k / self.fps, k)
                k += 1
            if not self.loop:
                return

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> SyntheticSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_frames(frames: np.ndarray) -> np.ndarray:
    f = np.asarray(frames)
    if f.ndim != 4 or f.shape[-1] != 3 or f.dtype != np.uint8 or len(f) == 0:
        raise InputError(f"frames must be a non-empty (T, H, W, 3) uint8 array, got {f.shape} {f.dtype}")
    if f.shape[1] % 2 or f.shape[2] % 2:
        raise InputError(f"frame size {f.shape[2]}x{f.shape[1]} must be even for video")
    return f


def write_mp4(frames: np.ndarray, path: str | os.PathLike, fps: float = FPS) -> Path:
    """RGB frames to an MP4 (OpenCV's MPEG-4 Part 2 'mp4v'), written atomically."""
    from signvla._optional import require

    cv2 = require("cv2", purpose="writing MP4 video")
    f = _check_frames(frames)

    def write(tmp: str) -> None:
        vw = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), float(fps),
                             (f.shape[2], f.shape[1]))
        if not vw.isOpened():
            raise InputError(f"OpenCV cannot write MP4 to {path}")
        try:
            for frame in f:
                vw.write(np.ascontiguousarray(frame[:, :, ::-1]))
        finally:
            vw.release()

    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        write(str(tmp))
    return path


def write_y4m(frames: np.ndarray, path: str | os.PathLike, fps: int = 30) -> Path:
    """RGB frames to a YUV4MPEG2 (4:2:0) file, the format Chromium's fake camera reads
    (``--use-file-for-fake-video-capture=clip.y4m``), written atomically."""
    f = _check_frames(frames)
    t, h, w, _ = f.shape

    def write(tmp: str) -> None:
        with open(tmp, "wb") as out:
            out.write(f"YUV4MPEG2 W{w} H{h} F{int(fps)}:1 Ip A1:1 C420jpeg XCOLORRANGE=LIMITED\n"
                      .encode("ascii"))
            for frame in f:
                out.write(b"FRAME\n")
                out.write(rgb_to_i420(frame).tobytes())

    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        write(str(tmp))
    return path


# Y4M frames are BT.601 in video ("limited", studio) range: Y 16..235, U/V 16..240. Chromium's
# fake camera (like most players) decodes I420 that way whatever the header says; frames written
# in full range came out of it contrast-stretched (blacks crushed, highlights clipped), so the web
# page saw a harsher picture than the clip holds and MediaPipe read it differently.
Y4M_VERSION = 2  # 1 = full range (wrong for Chromium); 2 = limited range, XCOLORRANGE=LIMITED
_Y_SCALE, _C_SCALE = 219.0 / 255.0, 224.0 / 255.0


def rgb_to_i420(frame: np.ndarray) -> np.ndarray:
    """RGB -> planar Y, U, V of BT.601 in limited range (4:2:0, chroma averaged over 2x2)."""
    rgb = frame.astype(np.float32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    y = 16.0 + _Y_SCALE * (0.299 * r + 0.587 * g + 0.114 * b)
    u = 128.0 + _C_SCALE * (-0.168736 * r - 0.331264 * g + 0.5 * b)
    v = 128.0 + _C_SCALE * (0.5 * r - 0.418688 * g - 0.081312 * b)
    h, w = y.shape

    def sub(c: np.ndarray) -> np.ndarray:
        return c.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))

    planes = [np.clip(np.rint(p), 0, 255).astype(np.uint8).ravel() for p in (y, sub(u), sub(v))]
    return np.concatenate(planes)


def read_y4m(path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """Read a 4:2:0 Y4M written by :func:`write_y4m` (or any limited-range one, or one tagged
    ``XCOLORRANGE=FULL``) back to RGB frames (for tests and tools)."""
    data = Path(path).read_bytes()
    nl = data.find(b"\n")
    header = data[:nl].decode("ascii", "replace").split()
    if not header or header[0] != "YUV4MPEG2":
        raise InputError(f"{path} is not a YUV4MPEG2 file")
    fields = {h[0]: h[1:] for h in header[1:]}
    try:
        w, h = int(fields["W"]), int(fields["H"])
        num, den = (int(x) for x in fields.get("F", "30:1").split(":"))
    except (KeyError, ValueError):
        raise InputError(f"{path}: bad Y4M header {header}") from None
    # limited range unless the header says otherwise (files of Y4M_VERSION 1 said nothing and
    # were full range: rewrite them)
    full = fields.get("X", "").upper() == "COLORRANGE=FULL"
    size = w * h * 3 // 2
    frames = []
    pos = nl + 1
    while pos < len(data):
        if data[pos:pos + 5] != b"FRAME":
            raise InputError(f"{path}: expected FRAME at byte {pos}")
        pos = data.find(b"\n", pos) + 1
        buf = np.frombuffer(data[pos:pos + size], np.uint8)
        if buf.size != size:
            raise InputError(f"{path}: truncated frame at byte {pos}")
        pos += size
        y = buf[:w * h].reshape(h, w).astype(np.float32)
        u = np.repeat(np.repeat(buf[w * h:w * h + size // 6].reshape(h // 2, w // 2), 2, 0), 2, 1) - 128.0
        v = np.repeat(np.repeat(buf[w * h + size // 6:].reshape(h // 2, w // 2), 2, 0), 2, 1) - 128.0
        if not full:
            y, u, v = (y - 16.0) / _Y_SCALE, u / _C_SCALE, v / _C_SCALE
        rgb = np.stack([y + 1.402 * v, y - 0.344136 * u - 0.714136 * v, y + 1.772 * u], axis=-1)
        frames.append(np.clip(np.rint(rgb), 0, 255).astype(np.uint8))
    return np.stack(frames), num / den
