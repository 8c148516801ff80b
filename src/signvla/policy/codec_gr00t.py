"""GR00T's msgpack wire formats (Isaac-GR00T ``MsgSerializer``), encode and decode.

Two forms are in the field, and both are read on input:

- ``npy`` (N1.5 ``gr00t/eval/service.py``, N1.6 ``gr00t/policy/server_client.py``): an ndarray
  travels as ``{"__ndarray_class__": True, "as_npy": <np.save bytes>}`` (saved with
  ``allow_pickle=False``); a modality config as ``{"__ModalityConfig_class__": True, "as_json":
  ...}``.
- ``msgpack-numpy`` (Isaac-GR00T main, 2026, which pins ``msgpack-numpy==0.4.8``): an ndarray
  is msgpack-numpy's map ``{b"nd": True, b"type": dtype.str, b"kind": b"", b"shape": [...],
  b"data": <raw C-order bytes>}``, a numpy scalar ``{b"nd": False, b"type": ..., b"data": ...}``
  (bin keys; a peer packing without ``use_bin_type`` sends them as str, also read); a modality
  config is tagged ``{"__ModalityConfig__": True, "as_json": ...}``.

In both, N1.5-style servers put a JSON *string* in ``as_json`` (pydantic ``model_dump_json``) and
N1.6-style servers a plain *map*. Other maps keep msgpack str keys (msgpack's defaults).
msgpack-numpy unpickles maps whose ``kind`` is ``b"O"``; we refuse them (and void/complex
dtypes) before anything is built, so nothing from the network is ever unpickled. Old N1 servers
sent torch/pickle payloads: refused too.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from signvla.policy.codec_errors import CodecError, check_dtype

NDARRAY_TAG = "__ndarray_class__"
MODALITY_TAG = "__ModalityConfig_class__"
MNP_MODALITY_TAG = "__ModalityConfig__"  # msgpack-numpy form (Isaac-GR00T main, 2026)
NPY = "npy"  # wire form: arrays as np.save bytes, configs tagged __ModalityConfig_class__
MNP = "msgpack-numpy"  # wire form: msgpack-numpy 0.4.8 array maps, configs tagged __ModalityConfig__
WIRE_FORMS = (NPY, MNP)
# Largest message a GR00T peer of ours accepts by default: two 256x256 RGB frames are ~0.4 MB;
# 64 MiB leaves room for long histories while bounding what a hostile peer can make us hold.
DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class ModalityConfig:
    """GR00T's per-modality sampling config (``gr00t.data.types.ModalityConfig``)."""

    delta_indices: tuple[int, ...]  # time offsets sampled per step, e.g. (0,) or range(16)
    modality_keys: tuple[str, ...]  # keys of this modality, e.g. ("video.image", ...)
    extra: dict[str, Any] = field(default_factory=dict)  # other fields (N1.6 embedding/action cfgs)

    def __post_init__(self) -> None:
        if not all(isinstance(i, int) and not isinstance(i, bool) for i in self.delta_indices):
            raise CodecError(f"ModalityConfig.delta_indices must be ints, got {self.delta_indices!r}")
        if not self.modality_keys or not all(isinstance(k, str) for k in self.modality_keys):
            raise CodecError("ModalityConfig.modality_keys must be a non-empty list of str, "
                             f"got {self.modality_keys!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"delta_indices": list(self.delta_indices),
                "modality_keys": list(self.modality_keys), **self.extra}

    @classmethod
    def from_dict(cls, d: Any) -> ModalityConfig:
        if not isinstance(d, dict) or "delta_indices" not in d or "modality_keys" not in d:
            raise CodecError(f"ModalityConfig needs delta_indices and modality_keys, got {d!r:.200}")
        extra = {k: v for k, v in d.items() if k not in ("delta_indices", "modality_keys")}
        return cls(tuple(d["delta_indices"] or ()), tuple(d["modality_keys"] or ()), extra)


@dataclass(frozen=True)
class WireModalityConfig:
    """A decoded modality config plus how it travelled (str JSON = N1.5, map = N1.6)."""

    config: ModalityConfig
    json_as_string: bool  # True when as_json was a JSON string (N1.5 pydantic servers)


def _encode_ndarray(arr: np.ndarray, form: str) -> dict[Any, Any]:
    check_dtype(arr.dtype, "gr00t encode")
    if form == MNP:
        arr = np.ascontiguousarray(arr)
        return {b"nd": True, b"type": arr.dtype.str, b"kind": b"", b"shape": list(arr.shape),
                b"data": arr.tobytes()}
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return {NDARRAY_TAG: True, "as_npy": buf.getvalue()}


def _default(obj: Any, json_as_string: bool, form: str) -> Any:
    if isinstance(obj, np.ndarray):
        return _encode_ndarray(obj, form)
    if isinstance(obj, np.generic):
        if form == MNP and isinstance(obj, (np.bool_, np.number)):
            check_dtype(obj.dtype, "gr00t encode")
            return {b"nd": False, b"type": obj.dtype.str, b"data": obj.tobytes()}
        return obj.item()
    if isinstance(obj, WireModalityConfig):
        obj, json_as_string = obj.config, obj.json_as_string
    if isinstance(obj, ModalityConfig):
        payload: Any = obj.to_dict()
        if json_as_string:
            payload = json.dumps(payload)
        return {MNP_MODALITY_TAG if form == MNP else MODALITY_TAG: True, "as_json": payload}
    raise TypeError(f"gr00t codec cannot encode {type(obj).__name__}")


def check_form(form: str) -> str:
    if form not in WIRE_FORMS:
        raise CodecError(f"unknown GR00T wire form {form!r}; choose one of: {', '.join(WIRE_FORMS)}")
    return form


def packb(obj: Any, *, modality_json_as_string: bool = True, form: str = NPY) -> bytes:
    """Encode like GR00T's ``MsgSerializer.to_bytes`` in wire ``form`` (N1.5 JSON-string modality
    configs by default; pass ``modality_json_as_string=False`` for N1.6 maps)."""
    check_form(form)
    try:
        return msgpack.packb(obj, default=lambda o: _default(o, modality_json_as_string, form))
    except (TypeError, ValueError, OverflowError) as exc:
        raise CodecError(f"gr00t encode failed: {exc}") from exc


def _get(obj: dict, key: str) -> Any:
    """``obj[key]`` under a str or a bin (bytes) key (msgpack-numpy peers send either)."""
    if key in obj:
        return obj[key]
    return obj.get(key.encode())


def _has(obj: dict, key: str) -> bool:
    return key in obj or key.encode() in obj


def _text(value: Any, what: str) -> str:
    if isinstance(value, (bytes, bytearray)):
        try:
            return bytes(value).decode("ascii")
        except UnicodeDecodeError:
            pass
    elif isinstance(value, str):
        return value
    raise CodecError(f"gr00t msgpack-numpy {what}: expected a dtype string, got {value!r:.80}")


def _decode_mnp(obj: dict) -> Any:
    """msgpack-numpy 0.4.8's array/scalar map, refusing what it would unpickle or build from a
    structured descr; checked before numpy sees a single byte."""
    kind = _get(obj, "kind")
    if kind not in (None, b"", ""):
        raise CodecError(f"gr00t msgpack-numpy array: refusing kind {kind!r:.20} (object arrays "
                         "need pickle, structured ones are not accepted from the network)")
    descr = _text(_get(obj, "type"), "type")
    try:
        dtype = np.dtype(descr)
    except (TypeError, ValueError) as exc:
        raise CodecError(f"gr00t msgpack-numpy: bad dtype {descr!r:.40} ({exc})") from exc
    check_dtype(dtype, "gr00t decode")
    data = _get(obj, "data")
    if not isinstance(data, (bytes, bytearray)):
        raise CodecError(f"gr00t msgpack-numpy: data must be bytes, got {type(data).__name__}")
    if _get(obj, "nd") is not True:  # a numpy scalar
        if len(data) != dtype.itemsize:
            raise CodecError(f"gr00t msgpack-numpy scalar: {len(data)} bytes for dtype {dtype.str}")
        return np.frombuffer(data, dtype=dtype)[0]
    shape_raw = _get(obj, "shape")
    try:
        shape = tuple(int(n) for n in shape_raw)
    except (TypeError, ValueError) as exc:
        raise CodecError(f"gr00t msgpack-numpy: bad shape {shape_raw!r:.80}") from exc
    if any(n < 0 for n in shape) or int(np.prod(shape, dtype=np.int64)) * dtype.itemsize != len(data):
        raise CodecError(f"gr00t msgpack-numpy: {len(data)} bytes do not fill shape {shape} of "
                         f"dtype {dtype.str}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _decode_npy(obj: dict) -> np.ndarray:
    data = _get(obj, "as_npy")
    if not isinstance(data, (bytes, bytearray)):
        raise CodecError(f"gr00t ndarray: as_npy must be bytes, got {type(data).__name__}")
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:  # object arrays (pickle) land here too
        raise CodecError(f"gr00t ndarray: refusing/undecodable .npy payload ({exc})") from exc
    except Exception as exc:
        raise CodecError(f"gr00t ndarray: undecodable .npy payload ({exc})") from exc
    if not isinstance(arr, np.ndarray):
        raise CodecError("gr00t ndarray: payload is not a single .npy array")
    check_dtype(arr.dtype, "gr00t decode")
    return arr


def _decode_modality(obj: dict) -> WireModalityConfig:
    if not _has(obj, "as_json"):
        raise CodecError(f"gr00t modality config without as_json: {obj!r:.200}")
    raw = _get(obj, "as_json")
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).decode("utf-8", "replace")
    as_string = isinstance(raw, str)
    try:
        d = json.loads(raw) if as_string else raw
    except json.JSONDecodeError as exc:
        raise CodecError(f"gr00t modality config: as_json is not JSON ({exc})") from exc
    return WireModalityConfig(ModalityConfig.from_dict(d), as_string)


class _Decoder:
    """One message's object hook; remembers which wire form(s) the message used."""

    def __init__(self) -> None:
        self.forms: set[str] = set()

    def __call__(self, obj: dict) -> Any:
        if _has(obj, MODALITY_TAG):
            self.forms.add(NPY)
            return _decode_modality(obj)
        if _has(obj, MNP_MODALITY_TAG):
            self.forms.add(MNP)
            return _decode_modality(obj)
        if _has(obj, NDARRAY_TAG):
            self.forms.add(NPY)
            return _decode_npy(obj)
        if _has(obj, "nd") and _has(obj, "type") and _has(obj, "data"):
            self.forms.add(MNP)
            return _decode_mnp(obj)
        if _has(obj, "complex") and len(obj) == 2 and _has(obj, "data"):
            raise CodecError("gr00t msgpack-numpy: complex numbers are not accepted")
        return obj


def unpackb_form(data: bytes, *, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> tuple[Any, str | None]:
    """Decode either wire form; also say which form the message used (``None`` when it carried
    no array or config, e.g. a ping), so a peer can answer in the form it was spoken to."""
    if len(data) > max_bytes:
        raise CodecError(f"gr00t message of {len(data)} bytes exceeds the limit of {max_bytes}")
    hook = _Decoder()
    try:
        obj = msgpack.unpackb(data, object_hook=hook, raw=False)
    except CodecError:
        raise
    except Exception as exc:  # msgpack raises a zoo of types on garbage
        raise CodecError(f"gr00t message is not valid msgpack ({type(exc).__name__}: {exc})") from exc
    form = MNP if MNP in hook.forms else (NPY if hook.forms else None)
    return obj, form


def unpackb(data: bytes, *, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Any:
    """Decode like GR00T's ``MsgSerializer.from_bytes``, refusing pickle and oversized input."""
    return unpackb_form(data, max_bytes=max_bytes)[0]


def modality_config(value: Any) -> ModalityConfig:
    """The plain config from a decoded modality entry (either wire form)."""
    if isinstance(value, WireModalityConfig):
        return value.config
    if isinstance(value, ModalityConfig):
        return value
    return ModalityConfig.from_dict(value)


# Largest JPEG frame we decode: LIBERO cameras are 256x256; 4096x4096 bounds what a tiny hostile
# file claiming huge dimensions (a "decompression bomb") can make us allocate.
MAX_JPEG_SIDE = 4096
MAX_JPEG_FRAMES = 64  # frames per video key (N1.5 LIBERO sends 1)
# decoded frames of one request, all video keys (LIBERO: 2 cameras x 1 frame of 256x256 = 0.4 MB)
MAX_JPEG_DECODED_BYTES = 256 << 20


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(height, width) from a baseline/progressive JPEG's SOF header, read before decoding."""
    if not data.startswith(b"\xff\xd8"):
        raise CodecError("gr00t video frame: bytes are not a JPEG (no SOI marker)")
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise CodecError(f"gr00t video frame: corrupt JPEG marker at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # SOFn
            if i + 9 > n:
                break
            return int.from_bytes(data[i + 5:i + 7], "big"), int.from_bytes(data[i + 7:i + 9], "big")
        if length < 2:
            break
        i += 2 + length
    raise CodecError("gr00t video frame: JPEG has no frame header")


def _jpeg_headers(frames: Any, key: str) -> list[tuple[int, int]] | None:
    """Each JPEG frame's (height, width) from its header, checked; None for a list of arrays
    (that server's ``encode_video=False`` peers), which needs no decoding."""
    if not frames:
        raise CodecError(f"gr00t {key}: empty frame list")
    if len(frames) > MAX_JPEG_FRAMES:
        raise CodecError(f"gr00t {key}: {len(frames)} frames exceed the limit of {MAX_JPEG_FRAMES}")
    if not any(isinstance(f, (bytes, bytearray)) for f in frames):
        return None
    sizes = []
    for i, f in enumerate(frames):
        if not isinstance(f, (bytes, bytearray)):
            raise CodecError(f"gr00t {key}[{i}]: mixed JPEG bytes and {type(f).__name__}")
        h, w = jpeg_size(bytes(f))
        if not (0 < h <= MAX_JPEG_SIDE and 0 < w <= MAX_JPEG_SIDE):
            raise CodecError(f"gr00t {key}[{i}]: JPEG of {w}x{h} pixels exceeds "
                             f"{MAX_JPEG_SIDE}x{MAX_JPEG_SIDE}")
        sizes.append((h, w))
    if len(set(sizes)) != 1:
        raise CodecError(f"gr00t {key}: frames differ in size")
    return sizes


def _check_budget(sizes: dict[str, list[tuple[int, int]]]) -> None:
    total = sum(3 * h * w for frames in sizes.values() for h, w in frames)
    if total > MAX_JPEG_DECODED_BYTES:
        raise CodecError(f"gr00t request: its JPEG frames ({sum(map(len, sizes.values()))} in "
                         f"{len(sizes)} video key(s)) would decode to {total / 2**20:.0f} MiB; "
                         f"the limit is {MAX_JPEG_DECODED_BYTES / 2**20:.0f} MiB per request")


def _decode_frames(frames: Any, key: str, sizes: list[tuple[int, int]]) -> np.ndarray:
    from signvla._optional import require

    cv2 = require("cv2", extra="vision", purpose="decoding JPEG video frames")
    out = []
    for i, (f, hw) in enumerate(zip(frames, sizes, strict=True)):
        img = cv2.imdecode(np.frombuffer(f, np.uint8), cv2.IMREAD_COLOR)
        if img is None or img.shape[:2] != hw:
            raise CodecError(f"gr00t {key}[{i}]: undecodable JPEG")
        out.append(img)
    return np.stack(out)


def _stack_arrays(frames: Any) -> Any:
    if all(isinstance(f, np.ndarray) for f in frames):
        return np.stack([np.asarray(f) for f in frames])
    return frames


def decode_jpeg_video(frames: Any, key: str) -> Any:
    """N1.5 ``robot.py``'s ``encode_video`` form: a list of JPEG-encoded frames -> (T, H, W, 3)
    uint8, decoded with OpenCV like the peer encoded them (so channel order round-trips).
    Dimensions are checked in the header before anything is decoded. A list of arrays (that
    server's ``encode_video=False`` peers) is stacked as upstream does."""
    sizes = _jpeg_headers(frames, key)
    if sizes is None:
        return _stack_arrays(frames)
    _check_budget({key: sizes})
    return _decode_frames(frames, key, sizes)


def decode_jpeg_videos(observation: dict) -> dict:
    """Every ``video.*`` frame list of one request decoded, after checking all their headers
    against one budget: a few MB of tiny, huge-looking JPEGs decoded to over a gigabyte when
    each key was only checked by itself."""
    videos = {k: v for k, v in observation.items()
              if isinstance(k, str) and k.startswith("video.") and isinstance(v, (list, tuple))}
    sizes = {k: _jpeg_headers(v, k) for k, v in videos.items()}
    _check_budget({k: hw for k, hw in sizes.items() if hw is not None})
    out = dict(observation)
    for k, v in videos.items():
        out[k] = _stack_arrays(v) if sizes[k] is None else _decode_frames(v, k, sizes[k])
    return out
