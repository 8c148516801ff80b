"""The Recognizer seam: windows in, class probabilities out; and how a model is found by name.

Streaming (issue 5), ``signvla recognize`` and evaluation all go through :class:`Recognizer`,
and all build their windows with :func:`signvla.recognition.sequence.to_window`, so a live
prediction is computed exactly as a training/evaluation one.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.features import FEATURES_V1, FeatureSpec
from signvla.landmarks.sequence import LandmarkSequence
from signvla.recognition.reading import WindowReader
from signvla.recognition.sequence import check_mask
from signvla.vocab import Vocabulary


@runtime_checkable
class Recognizer(Protocol):
    """Class probabilities for T-frame windows of FeatureSpec features."""

    vocab: Vocabulary  # class order of the probabilities
    window: int  # T, frames per window
    spec: FeatureSpec  # features the windows must hold

    def predict_proba(self, window: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(C,) probabilities for one window (T, D) with its mask (T,)."""
        ...

    def predict_proba_batch(self, windows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(B, C) probabilities for windows (B, T, D) with masks (B, T)."""
        ...


class TorchRecognizer(WindowReader):
    """A :class:`Recognizer` backed by a checkpointed PyTorch model (CPU, inference mode)."""

    def __init__(self, model, vocab: Vocabulary, window: int, spec: FeatureSpec = FEATURES_V1,
                 meta: dict | None = None, path: Path | None = None) -> None:
        self._torch = require("torch", purpose="the sign recognizer")
        self.model = model.eval()
        self.vocab = vocab
        self.window = int(window)
        self.spec = spec
        self.meta = dict(meta or {})
        self.path = path

    @property
    def kind(self) -> str:
        return self.model.cfg.kind

    def _check(self, windows: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(windows, np.float32)
        if w.ndim != 3 or w.shape[1:] != (self.window, self.spec.dim):
            raise InputError(f"windows must have shape (B, {self.window}, {self.spec.dim}), "
                             f"got {w.shape}")
        m = check_mask(masks, self.window)
        if m.shape != w.shape[:2]:
            raise InputError(f"masks must have shape {w.shape[:2]}, got {m.shape}")
        if not np.isfinite(w).all():
            raise InputError("windows contain NaN/inf")
        return w, m

    def logits_batch(self, windows: np.ndarray, masks: np.ndarray,
                     return_attention: bool = False):
        w, m = self._check(windows, masks)
        torch = self._torch
        with torch.inference_mode():
            out = self.model(torch.from_numpy(np.ascontiguousarray(w)),
                             torch.from_numpy(np.ascontiguousarray(m)),
                             return_attention=return_attention)
        if return_attention:
            logits, alpha = out
            return logits.numpy(), None if alpha is None else alpha.numpy()
        return out.numpy()

    def predict_proba_batch(self, windows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        logits = self.logits_batch(windows, masks).astype(np.float64)
        z = logits - logits.max(axis=1, keepdims=True)
        p = np.exp(z)
        return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)

    def attention(self, window: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """(T,) attention weights of one window (None for the plain LSTM)."""
        _, alpha = self.logits_batch(np.asarray(window)[None], np.asarray(mask)[None], True)
        return None if alpha is None else alpha[0]


# ---- embedded checkpoints ------------------------------------------------------------------
#: name -> file in signvla/assets/checkpoints/ (made by ``signvla recipe NAME``)
EMBEDDED: dict[str, str] = {
    "commands": "commands+idle.pt",
    "commands+idle": "commands+idle.pt",
    "alphabet": "alphabet+idle.pt",
    "alphabet+idle": "alphabet+idle.pt",
    # The live model: command signs + A-Z + IDLE, trained on windows cut from continuous
    # synthetic signing (``signvla recipe signs``), for the stream / demo / web app.
    "signs": "signs+idle.pt",
    "signs+idle": "signs+idle.pt",
}


#: the default ``--checkpoint`` of every command that reads signs (demo, serve, run, stream,
#: recognize, evaluate-e2e): the live model, whose vocabulary holds both other embedded ones
#: (command signs + A-Z + IDLE), so a fingerspelled object is read as well as a command sign
DEFAULT_CHECKPOINT = "signs"


def checkpoint_help(default: str | None = DEFAULT_CHECKPOINT) -> str:
    """The ``--checkpoint`` help every command shows: a file or one of the embedded names."""
    names = ", ".join(n for n in EMBEDDED if "+" not in n)
    text = (f"recognizer: a checkpoint file (.pt; .json: a mixture of two, docs/training.md), "
            f"or an embedded name ({names}; each also as NAME+idle); signs is the live model "
            f"(command signs + A-Z + IDLE)")
    return text + (f" (default {default})" if default else "")


def embedded_dir() -> Path:
    return Path(str(resources.files("signvla"))) / "assets" / "checkpoints"


def resolve_checkpoint(name_or_path: str | os.PathLike) -> Path:
    """A checkpoint path for an embedded name ("commands", "alphabet", ...) or a file path."""
    s = os.fspath(name_or_path)
    if s in EMBEDDED:
        p = embedded_dir() / EMBEDDED[s]
        if not p.is_file():
            raise InputError(f"the embedded {s!r} checkpoint is missing ({p}); create it with "
                             f"signvla recipe {s.split('+')[0]} (trains on the synthetic signer)")
        return p
    p = Path(s)
    if p.is_dir():
        raise InputError(f"checkpoint {p} is a folder; give a checkpoint file (.pt, or a .json "
                         f"mixture) or an embedded name: {', '.join(EMBEDDED)}")
    if not p.is_file():
        raise InputError(f"checkpoint not found: {p} (or use an embedded name: "
                         f"{', '.join(EMBEDDED)})")
    return p


#: the ``format`` of a mixture file: a JSON manifest naming two checkpoints
#: (signvla.recognition.mixture), read with json - never unpickled
MIX_FORMAT = "signvla-recognizer-mix"
MIX_FORMAT_VERSION = 1


def is_mixture(path: str | os.PathLike) -> bool:
    return Path(path).suffix.lower() == ".json"


def read_mixture(path: str | os.PathLike) -> dict:
    """A mixture manifest, checked: ``{"format", "format_version", "gate", "expert", "rule"}``;
    ``gate`` and ``expert`` are embedded names or checkpoint paths relative to the manifest.
    Optional: ``expert_temperature`` (1.0) and ``expert_glosses`` (a vocabulary name or a list:
    the expert reads only those of its signs; checked when the mixture is built)."""
    import json

    from signvla.recognition.mixture import DEFAULT_RULE, RULES

    p = Path(path)
    try:
        m = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read recognizer mixture {p}: {exc}") from None
    if not isinstance(m, dict) or m.get("format") != MIX_FORMAT:
        raise InputError(f"{p} is not a SignVLA recognizer mixture (a .json checkpoint must "
                         f"have \"format\": \"{MIX_FORMAT}\")")
    if m.get("format_version") != MIX_FORMAT_VERSION:
        raise InputError(f"{p} has mixture format version {m.get('format_version')!r}; this "
                         f"SignVLA reads version {MIX_FORMAT_VERSION}")
    for key in ("gate", "expert"):
        if not isinstance(m.get(key), str) or not m[key]:
            raise InputError(f"{p}: {key!r} must name a checkpoint (an embedded name or a path)")
        if is_mixture(EMBEDDED.get(m[key], m[key])):
            raise InputError(f"{p}: {key!r} names the mixture {m[key]!r}; it must be one model "
                             f"(a .pt checkpoint or an embedded name)")
        if m[key] not in EMBEDDED:
            m[key] = os.fspath(p.parent / m[key])
    m.setdefault("rule", DEFAULT_RULE)
    m.setdefault("expert_temperature", 1.0)
    if m["rule"] not in RULES:
        raise InputError(f"{p}: unknown rule {m['rule']!r}; choose one of: {', '.join(RULES)}")
    return m


def checkpoint_vocab(name_or_path: str | os.PathLike) -> Vocabulary:
    """The class order of a checkpoint or mixture, without building a model."""
    from signvla.recognition.checkpoint import read_header

    path = resolve_checkpoint(name_or_path)
    if is_mixture(path):
        path = resolve_checkpoint(read_mixture(path)["gate"])
    return Vocabulary.from_dict(read_header(path)["vocab"])


def load_recognizer(name_or_path: str | os.PathLike = "commands", spec: FeatureSpec = FEATURES_V1,
                    threads: int | None = None, left_handed: bool = False) -> TorchRecognizer:
    """Load a recognizer from a checkpoint file or an embedded name, checking the feature spec.

    A ``.json`` file is a mixture of two checkpoints (:mod:`signvla.recognition.mixture`).
    ``threads`` sets torch's intra-op threads (1 is fastest for one window at batch 1).
    ``left_handed``: read a left-handed signer (mirrored windows, LEFT/RIGHT swapped back;
    :mod:`signvla.recognition.handedness`)."""
    from signvla.recognition.checkpoint import load_checkpoint

    if left_handed:
        from signvla.recognition.handedness import LeftHandedRecognizer

        return LeftHandedRecognizer(load_recognizer(name_or_path, spec, threads))  # type: ignore[return-value]
    path = resolve_checkpoint(name_or_path)
    if is_mixture(path):
        from signvla.recognition.mixture import MixtureRecognizer

        m = read_mixture(path)
        gate = load_recognizer(m["gate"], spec, threads)
        expert = load_recognizer(m["expert"], spec, threads)
        return MixtureRecognizer(gate, expert, m["rule"], path=path,
                                 meta={"mixture": m, **gate.meta},
                                 expert_temperature=m["expert_temperature"],
                                 expert_glosses=m.get("expert_glosses"))  # type: ignore[return-value]
    ck = load_checkpoint(path, spec=spec)
    if threads is not None:
        require("torch").set_num_threads(max(1, int(threads)))
    return TorchRecognizer(ck.model, ck.vocab, ck.window, spec, ck.meta, path)


#: file types ``load_clip`` reads as landmarks (anything else is a video or image folder)
LANDMARK_SUFFIXES = (".npz", ".pose", ".parquet", ".npy")
#: what ``load_clip`` reads besides videos and image folders (the ``recognize`` help)
LANDMARK_INPUTS = ("a SignVLA .npz landmark file, a pose-format .pose file, a GISLR .parquet "
                   "file, a take folder of per-frame MediaPipe .npy vectors (DATA/GLOSS/SEQ/) "
                   "or one .npy array of a take's vectors (frames x 1662, 258, 170, 126 or 63)")


def is_landmark_input(path: str | os.PathLike) -> bool:
    """Whether ``load_clip`` reads ``path`` as landmarks (no MediaPipe): a landmark file, or a
    take folder of per-frame ``.npy`` vectors."""
    p = Path(path)
    return p.suffix.lower() in LANDMARK_SUFFIXES or (
        p.is_dir() and next(p.glob("*.npy"), None) is not None)


def load_clip(path: str | os.PathLike, extractor: str = "hands",
              mirrored: bool = False, hand: str = "right") -> LandmarkSequence:
    """A clip's landmarks in the one coordinate convention (signvla.landmarks.convention).
    Landmark files are read as they are, whatever tool wrote them (:data:`LANDMARK_INPUTS`;
    ``mirrored``: a selfie-mirrored recording, hands swapped and x flipped; ``hand``: whose
    hand a one-hand 63-value vector is); anything else (video, image folder) goes through the
    real MediaPipe extractor (signvla.landmarks), which handles ``mirrored`` itself."""
    from signvla.landmarks.convention import canonicalize

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in LANDMARK_SUFFIXES and not p.is_file():
        raise InputError(f"clip not found: {p}")
    if suffix == ".pose":
        from signvla.landmarks.pose_format import read_pose

        seq = read_pose(p)
        return seq.mirrored() if mirrored else seq
    if suffix == ".npz":
        seq = canonicalize(LandmarkSequence.load(p))
        return seq.mirrored() if mirrored else seq
    if suffix == ".parquet":
        from signvla.data.adapters.gislr import read_parquet_clip

        return read_parquet_clip(p, mirrored=mirrored)
    if suffix == ".npy":
        return _npy_clip(p, mirrored, hand)
    if is_landmark_input(p):  # a take folder (the files are handled above)
        from signvla.data.adapters.npy import read_npy_clip, take_files

        return read_npy_clip(take_files(p), hand=hand, mirrored=mirrored)[0]
    if not p.exists():
        raise InputError(f"clip not found: {p} (a video file, an image folder, "
                         f"{LANDMARK_INPUTS})")
    from signvla.landmarks.base import extract_clip
    from signvla.landmarks.extractors import ExtractorConfig, make_extractor
    from signvla.sources import open_source, partial_decode

    ex = make_extractor(ExtractorConfig(kind=extractor, mirrored=mirrored))
    src = open_source(p)
    try:
        seq = extract_clip(src, ex)
    finally:
        src.close()
        ex.close()
    partial = partial_decode(len(seq), getattr(src, "num_frames", None))
    if partial:  # as extract says it: the landmarks cover the decodable frames only
        from signvla.console import warn

        warn(f"{p}: only {partial['frames']} of its {partial['expected_frames']} frames could be "
             f"decoded (truncated or damaged file); reading those frames only")
        seq.meta["partial_decode"] = partial
    return seq


def _npy_clip(p: Path, mirrored: bool, hand: str) -> LandmarkSequence:
    """One ``.npy`` file: a take's array (:func:`~signvla.data.adapters.npy.as_take`); a single
    frame's vector is refused with a pointer to its take folder (a sign is a movement, not one
    frame)."""
    from signvla.data.adapters.npy import LAYOUTS, as_take, frames_to_sequence

    try:
        arr = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:  # EOFError: an empty file
        raise InputError(f"cannot read {p}: {exc}") from None
    if arr.ndim == 1 and arr.size in LAYOUTS:
        raise InputError(f"{p} is one frame's vector ({arr.size} values); pass its take folder "
                         f"({p.parent}), which holds the take's frames")
    return frames_to_sequence(as_take(arr), str(p), hand, mirrored)[0]


__all__ = ["DEFAULT_CHECKPOINT", "EMBEDDED", "MIX_FORMAT", "checkpoint_help", "checkpoint_vocab",
           "is_landmark_input", "is_mixture", "LANDMARK_INPUTS", "LANDMARK_SUFFIXES", "read_mixture", "Recognizer", "TorchRecognizer", "embedded_dir", "load_clip",
           "load_recognizer", "resolve_checkpoint"]
