"""The web app's wire format: binary camera / robot-view frames, image checks, JSON messages.

Never pickle: JSON for control, binary for images. A binary message from the page is
``0x01 | seq u32 LE | capture time ms f64 LE | JPEG or PNG bytes`` (:data:`FRAME_HEADER`); one to
the page is ``0x02 | JPEG`` of the robot camera, upright. Images are checked from their header
before they are decoded, so a small file that declares a huge picture is refused unallocated.
Nothing here knows about sockets or the runtime, so another client (or a test) can speak it.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

from signvla.errors import InputError, SignVLAError

FRAME_IN = 0x01  # binary message kind: a camera frame from the page
VIEW_OUT = 0x02  # binary message kind: a robot camera JPEG to the page
FRAME_HEADER = struct.Struct("<BId")  # kind, seq, capture time (ms)
KEYS = {"yes": ["Y", "Enter"], "no": ["N"], "stop": ["Space", "Escape"], "reset": ["R"]}


# ------------------------------------------------------------------------------ messages


def message_json(obj: Any) -> str:
    """One server -> page JSON message, compact; NumPy values and non-finite floats allowed."""
    from signvla.console import to_json

    return to_json(obj, lenient=True, separators=(",", ":"))


def hands_json(hands) -> list:
    """Both hand slots' image-plane landmarks (x, y rounded), ``None`` for an absent hand."""
    out = []
    for s in range(2):
        if hands is None or not bool(hands.present[s]):
            out.append(None)
        else:
            out.append(np.round(hands.landmarks[s, :, :2].astype(float), 4).tolist())
    return out


def parse_frame(msg: bytes | bytearray) -> tuple[int, float, bytes]:
    """A binary page -> server message -> (seq, capture time ms, image bytes)."""
    if len(msg) < FRAME_HEADER.size or msg[0] != FRAME_IN:
        raise InputError(f"binary message must start with the {FRAME_HEADER.size}-"
                         f"byte frame header (kind 0x01); got {len(msg)} bytes")
    _, seq, cms = FRAME_HEADER.unpack_from(msg, 0)
    return seq, cms, bytes(msg[FRAME_HEADER.size:])


def parse_control(msg: str, max_bytes: int) -> dict:
    """A text page -> server message -> a JSON object with a string ``"type"``."""
    if len(msg) > max_bytes:
        raise InputError(f"control message is {len(msg)} characters; the limit is {max_bytes}")
    try:
        d = json.loads(msg)
    except ValueError as exc:
        raise InputError(f"control message is not JSON: {exc}") from None
    except RecursionError:  # "[[[[...]]]]": valid JSON nested past Python's limit
        raise InputError("control message is nested too deeply") from None
    if not isinstance(d, dict) or not isinstance(d.get("type"), str):
        raise InputError('control message must be a JSON object with a "type"')
    return d


def view_message(jpeg: bytes) -> bytes:
    """A robot camera JPEG as the binary server -> page message."""
    return bytes([VIEW_OUT]) + jpeg


# ------------------------------------------------------------------------------ images


def image_size(data: bytes) -> tuple[str, int, int]:
    """(format, width, height) of a JPEG or PNG, read from its header before decoding (a small
    file can declare a huge image; we refuse those instead of allocating them)."""
    b = memoryview(data)
    if len(b) >= 24 and bytes(b[:8]) == b"\x89PNG\r\n\x1a\n" and bytes(b[12:16]) == b"IHDR":
        w, h = struct.unpack(">II", b[16:24])
        return "png", int(w), int(h)
    if len(b) < 4 or b[0] != 0xFF or b[1] != 0xD8:
        raise InputError("camera frame is neither JPEG nor PNG")
    i = 2
    n = len(b)
    while i + 4 <= n:
        if b[i] != 0xFF:
            raise InputError(f"corrupt JPEG: no marker at byte {i}")
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        seg = (b[i + 2] << 8) | b[i + 3]
        if seg < 2:
            raise InputError(f"corrupt JPEG: segment length {seg} at byte {i}")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > n:
                break
            h = (b[i + 5] << 8) | b[i + 6]
            w = (b[i + 7] << 8) | b[i + 8]
            return "jpeg", int(w), int(h)
        i += 2 + seg
    raise InputError("corrupt JPEG: no frame header (SOF) found")


def decode_frame(data: bytes, max_side: int) -> np.ndarray:
    """A JPEG/PNG camera frame -> RGB uint8 (H, W, 3); InputError names what is wrong."""
    from signvla._optional import require

    fmt, w, h = image_size(data)
    if not (16 <= w <= max_side and 16 <= h <= max_side):
        raise InputError(f"camera frame is {w}x{h}; width and height must be in 16..{max_side}")
    cv2 = require("cv2", purpose="decoding camera frames")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or img.shape[:2] != (h, w):
        raise InputError(f"camera frame ({fmt}, {w}x{h}) could not be decoded")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def encode_jpeg(rgb: np.ndarray, quality: int = 80) -> bytes:
    from signvla._optional import require

    cv2 = require("cv2", purpose="encoding the robot view")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]),
                           [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise SignVLAError("JPEG encoding of the robot view failed")
    return buf.tobytes()


def upright_view(latest_view: np.ndarray) -> np.ndarray:
    """LiveRuntime.latest_view is the LIBERO 180-degree rotation of the render (what policies
    see: the upright view mirrored left-right); people get the upright picture."""
    from signvla.policy.orientation import policy_to_upright

    return policy_to_upright(latest_view)


__all__ = ["FRAME_HEADER", "FRAME_IN", "KEYS", "VIEW_OUT", "decode_frame", "encode_jpeg",
           "hands_json", "image_size", "message_json", "parse_control", "parse_frame",
           "upright_view", "view_message"]
