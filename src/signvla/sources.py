"""Frame sources: where RGB frames come from (video file, image folder, webcam, memory).

Every later stage (landmark extraction, streaming recognition, the synthetic signer's videos)
reads frames through one small protocol, :class:`FrameSource`, so a webcam and a recorded clip
are interchangeable. Frames are always RGB ``uint8`` arrays of shape (H, W, 3) (OpenCV's BGR is
converted here, once) with a timestamp in seconds from the start of the source.

:func:`open_source` turns what a user types into a source: ``webcam:0`` (camera index), a video
file path, or a folder of images. Bad input raises :class:`~signvla.errors.InputError` naming the
file and the reason (missing, not a video, empty, unreadable image).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.files import atomic_path

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class Frame:
    """One RGB frame and when it was taken."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    t: float  # seconds since the first frame of the source
    index: int  # 0-based frame number within the source


@runtime_checkable
class FrameSource(Protocol):
    """An iterable of :class:`Frame` with the facts extraction needs to label its output."""

    name: str  # what to record as the clip's source ("clip.mp4", "webcam:0", ...)
    fps: float  # nominal frames per second
    size: tuple[int, int]  # (width, height) in pixels
    num_frames: int | None  # frame count when known in advance (progress bars), else None

    def __iter__(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...


_LIBC: list = []


def _flush_c_stdio() -> None:
    try:
        if not _LIBC:
            import ctypes

            _LIBC.append(ctypes.CDLL(None))
        _LIBC[0].fflush(None)
    except Exception:  # no libc symbols (unusual platforms): nothing buffered we can reach
        pass


_QUIET_LOCK = threading.RLock()


@contextlib.contextmanager
def quiet_stderr(disabled: bool = False) -> Iterator[None]:
    """Send file descriptor 2 to /dev/null for the block.

    Native libraries (FFmpeg inside OpenCV, MediaPipe's C++ graph) write diagnostics straight to
    fd 2, past Python's ``sys.stderr``; our own errors carry the useful part ("cannot open video
    X") instead. Python-level stderr is flushed before and after, so nothing of ours is lost."""
    if disabled:
        yield
        return
    # one block at a time across threads (a decode thread reads frames quietly while the main
    # thread starts a graph quietly): interleaved save/restore would leave fd 2 on /dev/null
    with _QUIET_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):  # no real fd 2 (some embedded interpreters)
            yield
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
            yield
        finally:
            with contextlib.suppress(Exception):
                sys.stderr.flush()
            _flush_c_stdio()  # C-level buffered writes must land in /dev/null, not after restore
            os.dup2(saved, 2)
            os.close(saved)
            os.close(devnull)


def _natural_key(name: str) -> list:
    """Sort ``frame2.png`` before ``frame10.png`` (a plain sort would not)."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def _check_rgb(img: np.ndarray, where: str) -> np.ndarray:
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"{where}: frames must be (H, W, 3) uint8 RGB, got "
                         f"{img.dtype} array of shape {img.shape}")
    return img


class VideoFileSource:
    """Frames of a video file decoded with OpenCV.

    The file is opened and its first frame decoded in the constructor, so a missing, corrupt or
    empty video fails early, by name, before any work is spent on it.

    Each frame's time is the container's own timestamp (its presentation time, from the start
    of the file), not its index over the nominal rate: phones record at a variable rate (30
    fps in daylight, 15 in a dim room, in one file), where the index would play the slow part
    too fast and the fast part too slow; the live sign side puts frames on the model's grid by
    these times (:class:`signvla.stream.rate.RateAdapter`). Where a timestamp is missing or
    does not advance, the frame is one nominal interval after the previous one. ``fps`` given
    explicitly means "these frames are that rate": index / fps, timestamps ignored."""

    def __init__(self, path: str | os.PathLike, fps: float | None = None) -> None:
        cv2 = require("cv2", purpose="reading video files")
        self.path = Path(path)
        self.name = str(path)
        if not self.path.exists():
            raise InputError(f"video file not found: {self.path}")
        if not self.path.is_file():
            raise InputError(f"not a video file: {self.path} (a folder? pass it as an image folder)")
        if self.path.stat().st_size == 0:
            raise InputError(f"video file is empty (0 bytes): {self.path}")
        # FFmpeg's decoder errors on a damaged stream ("header damaged", "error while decoding
        # MB ...") come from its decoder threads, also after a read returned, so fd 2 cannot
        # catch them: FFmpeg's own log level does (read by OpenCV when its backend starts). The
        # extraction summary names partly decodable files instead. SIGNVLA_DECODER_LOGS=1
        # shows them.
        if os.environ.get("SIGNVLA_DECODER_LOGS") != "1":
            os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        with quiet_stderr():  # FFmpeg's "moov atom not found" etc.: our message says it
            self._cap = cv2.VideoCapture(str(self.path))
            opened = self._cap.isOpened()
            ok, first = self._cap.read() if opened else (False, None)
        if not opened:
            self._cap.release()
            raise InputError(f"cannot open video {self.path}: not a readable video "
                             f"(corrupt file or unsupported codec)")
        if not ok or first is None:
            self._cap.release()
            raise InputError(f"video {self.path} has no decodable frames (corrupt or empty)")
        self._first = first
        self._first_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        native = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps) if fps else (native if 0 < native < 1000 else DEFAULT_FPS)
        self.use_timestamps = not fps  # an explicit rate overrides the container's times
        self.size = (int(first.shape[1]), int(first.shape[0]))
        n = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.num_frames = n if n > 0 else None
        self._used = False

    def __iter__(self) -> Iterator[Frame]:
        cv2 = require("cv2")
        if self._used:  # a second pass re-opens the file
            self._cap.release()
            self._cap = cv2.VideoCapture(str(self.path))
            ok, self._first = self._cap.read()
            if not ok:
                raise InputError(f"video {self.path} could not be re-read")
            self._first_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        self._used = True
        bgr, i, ms = self._first, 0, self._first_ms
        t0 = t_prev = None
        while bgr is not None:
            if not self.use_timestamps:
                t = i / self.fps
            else:
                stamp = float(ms) / 1000.0 if ms is not None and np.isfinite(ms) else None
                if t0 is None:
                    t0 = stamp if stamp is not None and stamp >= 0 else 0.0
                    t = 0.0
                elif stamp is not None and stamp - t0 > t_prev + 1e-9:
                    t = stamp - t0
                else:  # no usable timestamp: one nominal interval on
                    t = t_prev + 1.0 / self.fps
                if abs(t - i / self.fps) <= 1e-6:  # on the nominal grid: exactly there (a
                    t = i / self.fps  # constant-rate file reads as index / fps, to the bit)
                t_prev = t
            yield Frame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), t, i)
            i += 1
            ok, bgr = self._cap.read()
            if not ok:
                bgr = None
            else:
                ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> VideoFileSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ImageFolderSource:
    """The images of one folder, in natural order (frame2 before frame10), as a clip."""

    def __init__(self, folder: str | os.PathLike, fps: float = DEFAULT_FPS) -> None:
        self.folder = Path(folder)
        self.name = str(folder)
        if not self.folder.is_dir():
            raise InputError(f"image folder not found: {self.folder}")
        self.files = sorted((p for p in self.folder.iterdir()
                             if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS),
                            key=lambda p: _natural_key(p.name))
        if not self.files:
            raise InputError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) in folder {self.folder}")
        if not fps > 0:
            raise InputError(f"fps must be positive, got {fps}")
        self.fps = float(fps)
        self.num_frames = len(self.files)
        first = self._read(self.files[0])
        self.size = (int(first.shape[1]), int(first.shape[0]))

    def _read(self, p: Path) -> np.ndarray:
        cv2 = require("cv2", purpose="reading images")
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"cannot read image {p} (corrupt or not an image)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def __iter__(self) -> Iterator[Frame]:
        for i, p in enumerate(self.files):
            img = self._read(p)
            if (img.shape[1], img.shape[0]) != self.size:
                raise InputError(f"image {p} is {img.shape[1]}x{img.shape[0]}, but the folder's "
                                 f"first image is {self.size[0]}x{self.size[1]}; a clip needs one size")
            yield Frame(img, i / self.fps, i)

    def close(self) -> None:
        pass


class WebcamSource:
    """A live camera by OpenCV index. Timestamps are wall-clock seconds since the first frame.

    ``max_frames`` / ``max_seconds`` bound a recording; without them iteration runs until the
    caller stops (or the camera disappears)."""

    def __init__(self, index: int = 0, max_frames: int | None = None,
                 max_seconds: float | None = None, size: tuple[int, int] | None = None) -> None:
        cv2 = require("cv2", purpose="reading a webcam")
        self.index = int(index)
        self.name = f"webcam:{self.index}"
        with quiet_stderr():  # V4L2's "can't open camera by index" is ours to say, by name
            self._cap = cv2.VideoCapture(self.index)
            if size is not None:
                self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
                self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            ok, first = (self._cap.read() if self._cap.isOpened() else (False, None))
        if not ok or first is None:
            self._cap.release()
            raise InputError(f"cannot open webcam {self.index} ({self.name}): no camera at that "
                             f"index, or it is busy / not permitted")
        self._first = first
        native = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = native if 0 < native < 1000 else DEFAULT_FPS
        self.size = (int(first.shape[1]), int(first.shape[0]))
        self.max_frames = max_frames
        self.max_seconds = max_seconds
        self.num_frames = max_frames

    def __iter__(self) -> Iterator[Frame]:
        cv2 = require("cv2")
        t0 = time.monotonic()
        bgr, i = self._first, 0
        while bgr is not None:
            t = time.monotonic() - t0
            if self.max_seconds is not None and t > self.max_seconds:
                break
            yield Frame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), t, i)
            i += 1
            if self.max_frames is not None and i >= self.max_frames:
                break
            ok, bgr = self._cap.read()
            if not ok:
                bgr = None

    def close(self) -> None:
        self._cap.release()


class ArraySource:
    """Frames already in memory (tests, the synthetic signer, a browser upload)."""

    def __init__(self, frames: np.ndarray | Sequence[np.ndarray], fps: float = DEFAULT_FPS,
                 name: str = "memory", timestamps: Sequence[float] | None = None) -> None:
        if len(frames) == 0:
            raise InputError(f"{name}: no frames")
        if not fps > 0:
            raise InputError(f"{name}: fps must be positive, got {fps}")
        self.frames = frames
        self.name = name
        self.fps = float(fps)
        first = _check_rgb(np.asarray(frames[0]), name)
        self.size = (int(first.shape[1]), int(first.shape[0]))
        self.num_frames = len(frames)
        if timestamps is not None and len(timestamps) != len(frames):
            raise InputError(f"{name}: {len(timestamps)} timestamps for {len(frames)} frames")
        self.timestamps = timestamps

    def __iter__(self) -> Iterator[Frame]:
        for i, f in enumerate(self.frames):
            img = _check_rgb(np.asarray(f), f"{self.name} frame {i}")
            t = float(self.timestamps[i]) if self.timestamps is not None else i / self.fps
            yield Frame(img, t, i)

    def close(self) -> None:
        pass


def write_video(path: str | os.PathLike, frames: Sequence[np.ndarray] | np.ndarray,
                fps: float = DEFAULT_FPS) -> Path:
    """Write RGB uint8 frames to an .mp4 (MPEG-4 Part 2, OpenCV's always-available codec),
    atomically. Used for fixtures, trimmed clips and synthetic videos."""
    cv2 = require("cv2", purpose="writing video files")
    path = Path(path)
    if len(frames) == 0:
        raise InputError(f"{path}: no frames to write")
    first = _check_rgb(np.asarray(frames[0]), str(path))
    h, w = first.shape[:2]
    with atomic_path(path, suffix=path.suffix or ".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise InputError(f"cannot write video {path} (OpenCV has no mp4v encoder?)")
        try:
            for i, f in enumerate(frames):
                img = _check_rgb(np.asarray(f), f"{path} frame {i}")
                if img.shape[:2] != (h, w):
                    raise InputError(f"{path}: frame {i} is {img.shape[1]}x{img.shape[0]}, "
                                     f"not {w}x{h}")
                writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
    return path


class BackgroundIterator:
    """Iterate ``items`` on a background thread, through a bounded queue of ``depth`` items.

    Why a thread: OpenCV's decoder and MediaPipe's graph release the GIL in their native code,
    so a stage on its own thread overlaps the caller's work on the previous item (the machine's
    second core does it). ``fn`` (optional) maps each item on that thread, so a whole stage (read
    and decode a frame, extract its landmarks) runs there.

    Backpressure when the caller falls behind: by default the thread waits for room (lossless,
    so the caller sees exactly what a plain loop would: files, offline runs). With
    ``drop_oldest`` the oldest waiting item is discarded instead and counted in :attr:`dropped`
    (live cameras: the freshest frame matters, a stale one is worthless); the last item of the
    stream is never dropped.

    An exception on the thread (a corrupt frame, a crashed extractor, an upstream stage's own
    error) is raised in the caller at its place in the order, after every item before it, with
    a note naming the thread and the item. :meth:`close` (or leaving the ``with`` block, or the
    stream ending) stops the thread and, when ``items`` is itself a BackgroundIterator, the
    stages upstream; nothing is left running."""

    def __init__(self, items: Iterable, depth: int = 4, fn: Callable | None = None,
                 drop_oldest: bool = False, name: str = "background") -> None:
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 1:
            raise ValueError(f"BackgroundIterator depth must be an integer >= 1, got {depth!r}")
        self.name = name
        self.depth = depth
        self.drop_oldest = bool(drop_oldest)
        self.dropped = 0  # items discarded because the caller fell behind (drop_oldest only)
        self.produced = 0  # items the thread has put into the queue (dropped ones included)
        self._items = items
        self._fn = fn
        self._buf: deque = deque()
        self._cv = threading.Condition()
        self._closed = False
        self._finished = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    # -- the thread
    def _put(self, item, end: bool = False) -> bool:
        """Queue ``item``; False once closed. The end marker (stream end or error) never waits
        and never displaces a frame: it goes in past the bound."""
        with self._cv:
            while not end and len(self._buf) >= self.depth and not self._closed:
                if self.drop_oldest:
                    self._buf.popleft()
                    self.dropped += 1
                    break
                self._cv.wait(0.1)
            if self._closed:
                return False
            self._buf.append(item)
            if not end:
                self.produced += 1
            self._cv.notify_all()
            return True

    def _work(self) -> None:
        k = 0
        try:
            for x in self._items:
                if self._closed:
                    return
                if not self._put(self._fn(x) if self._fn is not None else x):
                    return
                k += 1
        except BaseException as exc:  # handed to the caller, which re-raises it
            exc.add_note(f"(raised on the {self.name!r} thread at item {k})")
            self._put(_ReaderError(exc), end=True)
            return
        self._put(_END, end=True)

    # -- the caller
    def __iter__(self) -> BackgroundIterator:
        return self

    def __next__(self):
        with self._cv:
            while not self._buf:
                if self._closed or self._finished:
                    raise StopIteration
                if not self._thread.is_alive() and not self._buf:
                    self._finished = True
                    raise RuntimeError(f"the {self.name!r} thread ended without a result")
                self._cv.wait(0.1)
            item = self._buf.popleft()
            self._cv.notify_all()
        if item is _END:
            self._finished = True
            raise StopIteration
        if isinstance(item, _ReaderError):
            self._finished = True
            raise item.exc
        return item

    def close(self) -> None:
        """Stop the thread (and the stages upstream) and wait for it; safe to call twice."""
        with self._cv:
            self._closed = True
            self._buf.clear()
            self._cv.notify_all()
        up = self._items
        if isinstance(up, BackgroundIterator):
            up.close()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def __enter__(self) -> BackgroundIterator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def prefetch(frames: Iterable[Frame], depth: int = 4) -> Iterator[Frame]:
    """Iterate ``frames`` with decoding done ahead on a background thread.

    OpenCV releases the GIL while it decodes, so the next frames are read while MediaPipe works
    on this one. At most ``depth`` frames wait in memory. An error in the reader (a corrupt
    frame, an unreadable image) is raised here, in the caller, in order; closing this iterator
    early stops the reader (see :class:`BackgroundIterator`)."""
    if depth < 1:
        yield from frames
        return
    with BackgroundIterator(frames, depth, name="frame-prefetch") as it:
        yield from it


class _ReaderError:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


_END = object()  # the stream ended


_WEBCAM = re.compile(r"^webcam:(\d+)$")


def is_webcam(spec: str) -> bool:
    return bool(_WEBCAM.match(str(spec)))


def open_source(spec: str | os.PathLike, fps: float | None = None,
                max_frames: int | None = None) -> FrameSource:
    """A source from what the user typed: ``webcam:N``, a video file, or an image folder."""
    s = str(spec)
    m = _WEBCAM.match(s)
    if m:
        return WebcamSource(int(m.group(1)), max_frames=max_frames)
    if s.startswith("webcam"):
        raise InputError(f"bad webcam spec {s!r}; write webcam:INDEX, e.g. webcam:0")
    p = Path(s)
    if p.is_dir():
        return ImageFolderSource(p, fps or DEFAULT_FPS)
    if not p.exists():
        raise InputError(f"input not found: {p} (expected a video file, an image folder or webcam:N)")
    if p.suffix.lower() in IMAGE_EXTENSIONS:
        raise InputError(f"{p} is a single image; put clip frames in a folder and pass the folder")
    return VideoFileSource(p, fps)


__all__ = ["ArraySource", "BackgroundIterator", "Frame", "FrameSource", "ImageFolderSource", "VideoFileSource",
           "WebcamSource", "IMAGE_EXTENSIONS", "VIDEO_EXTENSIONS", "is_webcam", "open_source",
           "prefetch", "quiet_stderr", "write_video"]


def partial_decode(decoded: int, expected: int | None) -> dict | None:
    """{"frames", "expected_frames"} when a video decoded to clearly fewer frames than its
    container declares (a truncated or damaged file: the decoder stops early without an
    error); None otherwise. The declared count is an estimate for some containers, so a
    shortfall of up to 2 frames or 5 % is not flagged."""
    if not expected or decoded >= expected - max(2, 0.05 * expected):
        return None
    return {"frames": int(decoded), "expected_frames": int(expected)}
