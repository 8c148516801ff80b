"""Streaming MP4 writing for reports: H.264 through PyAV when it has libx264 (plays in browsers
and on GitHub), else OpenCV's MPEG-4 Part 2. Written to a temp file and renamed on close, so an
interrupted run never leaves a truncated video under the final name."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from signvla._optional import available, require
from signvla.files import atomic_path


class _Discarded(Exception):
    """Thrown into the atomic write to drop the temporary (never escapes)."""


class VideoWriter:
    """``write(rgb)`` frame by frame; ``close()`` finalises the file atomically."""

    def __init__(self, path: str | os.PathLike, fps: float = 20.0) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        # the temporary lives from here to close()/abort(), so the context is entered by hand
        self._target = atomic_path(self.path, suffix=".mp4")
        self._tmp = str(self._target.__enter__())
        self._impl = None
        self._size: tuple[int, int] | None = None
        self.frames = 0
        self.codec = ""

    def _open(self, w: int, h: int) -> None:
        if available("av"):
            import av

            if "libx264" in av.codecs_available:
                from fractions import Fraction

                self._container = av.open(self._tmp, mode="w")
                self._stream = self._container.add_stream(
                    "libx264", rate=Fraction(self.fps).limit_denominator(1000))
                self._stream.width, self._stream.height = w, h
                self._stream.pix_fmt = "yuv420p"
                self._stream.options = {"crf": "23", "preset": "veryfast"}
                self._impl = "av"
                self.codec = "h264"
                return
        cv2 = require("cv2", purpose="writing MP4 video")
        self._cv = cv2.VideoWriter(self._tmp, cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
        self._impl = "cv2"
        self.codec = "mp4v"

    def write(self, rgb: np.ndarray) -> None:
        img = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = img.shape[:2]
        # H.264 with yuv420p needs even dimensions.
        if w % 2 or h % 2:
            img = np.ascontiguousarray(img[: h - h % 2, : w - w % 2])
            h, w = img.shape[:2]
        if self._impl is None:
            self._size = (w, h)
            self._open(w, h)
        if (w, h) != self._size:
            raise ValueError(f"frame size {w}x{h} differs from the video's {self._size}")
        if self._impl == "av":
            import av

            frame = av.VideoFrame.from_ndarray(img, format="rgb24")
            for pkt in self._stream.encode(frame):
                self._container.mux(pkt)
        else:
            self._cv.write(img[:, :, ::-1])
        self.frames += 1

    def close(self) -> Path | None:
        if self._impl == "av":
            for pkt in self._stream.encode():
                self._container.mux(pkt)
            self._container.close()
        elif self._impl == "cv2":
            self._cv.release()
        self._impl = "closed"
        if self.frames == 0:
            self._discard()
            return None
        self._target.__exit__(None, None, None)  # rename over self.path, ordinary permissions
        return self.path

    def _discard(self) -> None:
        """Remove the temporary; nothing appears under the final name."""
        err = _Discarded()
        self._target.__exit__(_Discarded, err, None)

    def __enter__(self) -> VideoWriter:
        return self

    def abort(self) -> None:
        """Drop the partial video (nothing appears under the final name)."""
        try:
            if self._impl == "av":
                self._container.close()
            elif self._impl == "cv2":
                self._cv.release()
        finally:
            if self._impl != "closed":
                self._impl = "closed"
                self._discard()

    def __exit__(self, *exc) -> None:
        if exc[0] is not None:
            self.abort()
            return
        self.close()
