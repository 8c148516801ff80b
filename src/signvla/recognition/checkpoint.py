"""One-file recognizer checkpoints, loaded without pickle.

A checkpoint is ``torch.save`` of a plain dict holding only tensors, ints and strings::

    {"format": "signvla-recognizer", "format_version": 1,
     "state": {name: tensor, ...},      # model weights + normalisation buffers
     "meta": "<JSON>"}                  # model config, vocabulary, feature spec, T, metrics, ...

and is read back with ``torch.load(weights_only=True)``, which refuses arbitrary objects, so a
checkpoint from someone else cannot run code. Loading checks the feature spec, the vocabulary
and the weights against the stored config and says exactly what does not match.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from signvla import __version__
from signvla._optional import require
from signvla.errors import InputError
from signvla.features import FEATURES_V1, FeatureSpec
from signvla.files import atomic_path
from signvla.recognition.models import ModelConfig, build_model
from signvla.vocab import Vocabulary

FORMAT = "signvla-recognizer"
FORMAT_VERSION = 1


@dataclass
class Checkpoint:
    """A loaded checkpoint: the model (eval mode) and everything stored with it."""

    path: Path  # where it was read from
    model: Any  # torch.nn.Module in eval mode
    config: ModelConfig  # architecture
    vocab: Vocabulary  # class order
    spec: dict  # feature spec the model was trained on (FeatureSpec.to_dict())
    window: int  # T, frames per model window
    meta: dict = field(default_factory=dict)  # the whole JSON header (metrics, training config)

    @property
    def metrics(self) -> dict:
        return dict(self.meta.get("metrics", {}))


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temp file beside ``path``, then rename: never a half-written file."""
    torch = require("torch")
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(obj, f)
    return path


def safe_torch_load(path: str | os.PathLike, what: str = "checkpoint") -> Any:
    """``torch.load(weights_only=True)`` with errors that name the file."""
    torch = require("torch")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found: {path}")
    import warnings

    try:
        with warnings.catch_warnings():  # torch's notes on a foreign pickle's protocol: the
            warnings.simplefilter("ignore")  # refusal below says what matters, in one line
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError, RuntimeError (bad zip), EOFError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "weights_only" in first or "Weights only load failed" in first:
            # torch's own text advises loading with weights_only=False: arbitrary code from a
            # file. That is never the fix here, so it is not repeated.
            first = "it holds objects other than tensors (a pickle), or is not a checkpoint"
        raise InputError(f"cannot read {what} {path}: {first[:300]} (only SignVLA checkpoints "
                         f"written by 'signvla train' load; nothing is unpickled)") from None


def save_checkpoint(path: str | os.PathLike, model: Any, vocab: Vocabulary, window: int,
                    spec: FeatureSpec = FEATURES_V1, **meta: Any) -> Path:
    """Write ``model`` and its metadata as one checkpoint file, atomically."""
    cfg: ModelConfig = model.cfg
    if cfg.num_classes != len(vocab):
        raise ValueError(f"model has {cfg.num_classes} classes, vocabulary {vocab.name!r} "
                         f"has {len(vocab)}")
    header = {
        "model": cfg.to_dict(), "vocab": vocab.to_dict(), "spec": spec.to_dict(),
        "window": int(window), "signvla_version": __version__, **meta,
    }
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    obj = {"format": FORMAT, "format_version": FORMAT_VERSION, "state": state,
           "meta": json.dumps(header, sort_keys=True, default=_json_default)}
    return atomic_torch_save(obj, path)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_header(path: str | os.PathLike) -> dict:
    """The JSON header of a checkpoint without building the model."""
    obj = safe_torch_load(path)
    return _header(obj, Path(path))


def _header(obj: Any, path: Path) -> dict:
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise InputError(f"{path} is not a SignVLA recognizer checkpoint "
                         f"(format {obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r})")
    ver = obj.get("format_version")
    if ver != FORMAT_VERSION:
        raise InputError(f"{path} has checkpoint format version {ver}; this SignVLA reads "
                         f"version {FORMAT_VERSION}")
    try:
        return json.loads(obj["meta"])
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: corrupt checkpoint header: {exc}") from None


def load_checkpoint(path: str | os.PathLike, spec: FeatureSpec | None = FEATURES_V1,
                    vocab: Vocabulary | str | None = None, window: int | None = None) -> Checkpoint:
    """Load a checkpoint, checking it against the caller's feature spec (and vocab / T if given).

    Every mismatch is named: the spec ids, the vocabulary names and differing glosses, the
    window length, and missing/unexpected/mis-shaped weights."""
    path = Path(path)
    obj = safe_torch_load(path)
    header = _header(obj, path)
    problems: list[str] = []
    if spec is not None:
        try:
            spec.check_compatible(header.get("spec", {}))
        except InputError as exc:
            problems.append(str(exc))
    try:
        ckpt_vocab = Vocabulary.from_dict(header["vocab"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: bad vocabulary in checkpoint: {exc}") from None
    if vocab is not None:
        want = vocab.glosses if isinstance(vocab, Vocabulary) else None
        want_name = vocab.name if isinstance(vocab, Vocabulary) else vocab
        if want_name != ckpt_vocab.name or (want is not None and want != ckpt_vocab.glosses):
            diff = ""
            if want is not None:
                missing = [g for g in want if g not in ckpt_vocab]
                extra = [g for g in ckpt_vocab.glosses if g not in want]
                diff = f" (missing {missing[:8]}, extra {extra[:8]})" if missing or extra else \
                    " (same glosses, different order)"
            problems.append(f"vocabulary mismatch: expected {want_name!r}, checkpoint has "
                            f"{ckpt_vocab.name!r} with {len(ckpt_vocab)} glosses{diff}")
    t = int(header.get("window", 0))
    if window is not None and t != window:
        problems.append(f"window mismatch: expected T={window}, checkpoint was trained with T={t}")
    if problems:
        raise InputError(f"checkpoint {path} does not fit: " + "; ".join(problems))
    try:
        cfg = ModelConfig.from_dict(header["model"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: bad model config in checkpoint: {exc}") from None
    if cfg.num_classes != len(ckpt_vocab):
        raise InputError(f"{path}: model has {cfg.num_classes} classes but its vocabulary "
                         f"{ckpt_vocab.name!r} has {len(ckpt_vocab)}")
    model = build_model(cfg)
    state = obj.get("state")
    if not isinstance(state, dict):
        raise InputError(f"{path}: checkpoint has no weights")
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
              for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shapes:
        raise InputError(f"{path}: weights do not match the stored {cfg.kind} config: "
                         f"missing {missing[:6]}, unexpected {unexpected[:6]}, "
                         f"shape mismatch {shapes[:4]}")
    model.load_state_dict(state)
    model.eval()
    return Checkpoint(path=path, model=model, config=cfg, vocab=ckpt_vocab,
                      spec=dict(header.get("spec", {})), window=t, meta=header)


__all__ = ["FORMAT", "FORMAT_VERSION", "Checkpoint", "atomic_torch_save", "load_checkpoint",
           "read_header", "safe_torch_load", "save_checkpoint"]
