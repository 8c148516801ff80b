"""The stability buffer: per-frame class probabilities in, committed glosses out.

A recognizer run on a sliding window emits a probability vector for every frame; its argmax
flickers at sign boundaries and while the hands rest. The buffer turns that stream into discrete
*commits*: a gloss is committed when one class has been the frame's vote for ``consecutive``
frames in a row, at most once per run, and never within ``cooldown`` frames of the previous
commit. This is the paper's buffer (6-frame window, 3 consecutive frames, 8-frame cooldown),
with the parts the paper leaves open decided and made configurable:

* a frame's **vote** is its argmax class, or *no vote* when the argmax is the IDLE class
  (:data:`signvla.vocab.IDLE`) or its probability is below ``threshold``; no-vote frames never
  commit and break runs, so resting hands commit nothing;
* the ``window`` is the history the buffer keeps (``consecutive <= window``); with
  ``smoothing="mean"`` the vote is taken on the window's mean probabilities instead of the raw
  frame, which suppresses single-frame spikes at the cost of latency (off in the paper preset);
* cooldown: after a commit at frame ``f`` frames ``f+1 .. f+cooldown`` cannot commit; runs keep
  counting through the cooldown, so a sign that started during it commits at frame
  ``f+cooldown+1`` at the earliest;
* **repeats** (``repeat``): holding a sign commits it once. ``"after_idle"`` (default) - the
  same gloss commits again only after a no-vote frame whose top class is not that gloss (IDLE,
  or another class below threshold: ``MILK MILK`` needs the hands to drop or blur between the
  two), so neither a one-frame flicker to another class nor a confidence dip of the held sign
  itself commits it twice; ``"after_break"`` - any interruption re-arms it,
  a flicker included; ``"always"`` - a held sign re-commits every time the cooldown has elapsed
  (key-repeat behaviour). A *different* gloss is never held back by this rule;
* a **grammar prior** (``unexpected_weight`` < 1, off in every preset): ``push(probs, t,
  expected)`` may mark which classes can have an effect now (the runtime asks the language
  session); the others' probabilities are multiplied by the weight and the frame renormalised
  before the vote. The buffer knows nothing of the grammar, only the mask.

The buffer is a pure function of the pushed frames, so :func:`replay` of a recorded
:class:`ProbabilityStream` gives exactly the commits of the online run.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from signvla.errors import InputError
from signvla.files import atomic_path
from signvla.vocab import IDLE, Vocabulary

REPEAT_RULES = ("after_break", "after_idle", "always")
SMOOTHING = ("none", "mean")


@dataclass(frozen=True)
class CommitEvent:
    """One committed gloss."""

    gloss: str  # the committed class label
    t: float  # timestamp (seconds) of the frame that completed the run
    frame: int  # index of that frame in the stream (0-based, counted by the buffer)
    confidence: float  # mean probability of the gloss over the run's frames

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class StabilizerConfig:
    """Parameters of the stability buffer (frames are the recognizer's output steps)."""

    window: int = 6  # frames of history kept; smoothing="mean" averages over it
    consecutive: int = 3  # frames in a row one class must be the vote for before it commits
    cooldown: int = 8  # frames after a commit during which nothing commits
    threshold: float = 0.5  # a frame votes only when its top probability is >= this
    idle_gloss: str = IDLE  # class that means "no sign"; it never commits ("" = none)
    repeat: str = "after_idle"  # when the same gloss may commit again: see REPEAT_RULES
    smoothing: str = "none"  # "none": vote on each frame; "mean": vote on the window mean
    repeat_gap: int = 0  # frames after a commit in which the SAME gloss cannot commit again
    default_fps: float = 30.0  # frame rate used for timestamps when push() is given none
    # prior weight of the classes the caller marks as unexpected now (push(expected=...): the
    # language session's glosses that would be ignored or rejected); the frame's probabilities
    # are reweighted and renormalised before the vote. 1 = no prior, 0 = never vote for them
    unexpected_weight: float = 1.0

    def __post_init__(self) -> None:
        for name in ("window", "consecutive"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"StabilizerConfig.{name} must be an integer >= 1, got {v!r}")
        if not isinstance(self.cooldown, int) or isinstance(self.cooldown, bool) or self.cooldown < 0:
            raise ValueError(f"StabilizerConfig.cooldown must be an integer >= 0, got {self.cooldown!r}")
        if self.consecutive > self.window:
            raise ValueError(f"StabilizerConfig.consecutive ({self.consecutive}) must not exceed "
                             f"window ({self.window})")
        if not (0.0 <= float(self.threshold) <= 1.0):
            raise ValueError(f"StabilizerConfig.threshold must be in [0, 1], got {self.threshold!r}")
        if self.repeat not in REPEAT_RULES:
            raise ValueError(f"StabilizerConfig.repeat {self.repeat!r}; choose one of: "
                             f"{', '.join(REPEAT_RULES)}")
        if self.smoothing not in SMOOTHING:
            raise ValueError(f"StabilizerConfig.smoothing {self.smoothing!r}; choose one of: "
                             f"{', '.join(SMOOTHING)}")
        if not isinstance(self.repeat_gap, int) or isinstance(self.repeat_gap, bool) or self.repeat_gap < 0:
            raise ValueError(f"StabilizerConfig.repeat_gap must be an integer >= 0, got {self.repeat_gap!r}")
        if not (float(self.default_fps) > 0):
            raise ValueError(f"StabilizerConfig.default_fps must be > 0, got {self.default_fps!r}")
        if not (0.0 <= float(self.unexpected_weight) <= 1.0):
            raise ValueError(f"StabilizerConfig.unexpected_weight must be in [0, 1], got "
                             f"{self.unexpected_weight!r}")


PRESETS: dict[str, StabilizerConfig] = {
    # The paper: 6-frame window, 3 consecutive frames, 8-frame cooldown (threshold is ours).
    "paper": StabilizerConfig(),
    # Faster commits for fluent signers / high-accuracy models; more false commits.
    "responsive": StabilizerConfig(window=4, consecutive=2, cooldown=4, threshold=0.4),
    # Noisy models or cameras: longer runs, smoothed votes, higher threshold.
    "strict": StabilizerConfig(window=8, consecutive=5, cooldown=12, threshold=0.7,
                               smoothing="mean"),
    # The paper's buffer for live use: the same gloss cannot commit twice within 40 model
    # steps (1.33 s at 30 fps). A sign stays in the recognizer's 32-frame window for about
    # that long after it is first read, so a held letter or a confidence dip inside one sign
    # would otherwise commit twice; a real repetition (MILK MILK) needs a clear pause.
    # Chosen on validation streams (docs/streaming.md, "The live preset's repeat gap"):
    # 24 -> 40 halves the gloss error of the landmark validation streams (10.4 -> 4.9 %) and
    # cuts real letters' duplicates (concatenated real validation clips 14.2 -> 12.2 %).
    "live": StabilizerConfig(repeat_gap=40),
}


def get_preset(name: str, **overrides) -> StabilizerConfig:
    """A named preset, optionally with some fields overridden; a bad name lists the choices."""
    try:
        cfg = PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown stabilizer preset {name!r}; choose one of: "
                       f"{', '.join(PRESETS)}") from None
    return replace(cfg, **overrides) if overrides else cfg


@runtime_checkable
class Stabilizer(Protocol):
    """The seam between recognition and language: probabilities in, commits out."""

    glosses: tuple[str, ...]

    def push(self, probs: np.ndarray, t: float | None = None,
             expected: np.ndarray | None = None) -> CommitEvent | None:
        """Feed one frame's class probabilities; return the commit it completes, if any.
        ``expected`` (optional, one bool per class) marks the classes that can have an effect
        now; a stabilizer may use it as a prior or ignore it."""
        ...

    def reset(self) -> None:
        """Forget all history (a new stream starts)."""
        ...


def _glosses_of(glosses: Sequence[str] | Vocabulary) -> tuple[str, ...]:
    g = tuple(glosses.glosses) if isinstance(glosses, Vocabulary) else tuple(glosses)
    if not g:
        raise InputError("a stabilizer needs at least one class label")
    if len(set(g)) != len(g):
        raise InputError(f"class labels repeat: {sorted({x for x in g if g.count(x) > 1})}")
    return g


class BufferStabilizer:
    """The paper's stability buffer (see the module docstring for the exact rules)."""

    def __init__(self, glosses: Sequence[str] | Vocabulary,
                 config: StabilizerConfig | None = None) -> None:
        self.glosses = _glosses_of(glosses)
        self.config = config or PRESETS["paper"]
        cfg = self.config
        self._idle = self.glosses.index(cfg.idle_gloss) if cfg.idle_gloss in self.glosses else None
        self.reset()

    def reset(self) -> None:
        self._frame = 0  # index the next pushed frame gets
        self._probs: deque[np.ndarray] = deque(maxlen=self.config.window)
        self._run_class: int | None = None  # vote of the current run (None = no vote)
        self._run_len = 0
        self._run_probs: deque[float] = deque(maxlen=self.config.consecutive)
        self._last_commit_frame: int | None = None
        self._last_commit_class: int | None = None
        self._armed = True  # may the current run's class commit (repeat rule)?
        self._last_t: float | None = None

    @property
    def frames_seen(self) -> int:
        return self._frame

    def _reweight(self, p: np.ndarray, expected: np.ndarray) -> np.ndarray:
        """The grammar prior: unexpected classes' probabilities times ``unexpected_weight``,
        renormalised. IDLE is always expected (it never commits). Where every class with any
        probability is unexpected the frame is left as it is (nothing to renormalise over)."""
        m = np.asarray(expected, dtype=bool)
        if m.shape != p.shape:
            raise InputError(f"expected-class mask has shape {m.shape}; expected {p.shape}")
        if self._idle is not None:
            m = m.copy()
            m[self._idle] = True
        if m.all():
            return p
        w = np.where(m, 1.0, float(self.config.unexpected_weight))
        q = p * w
        total = float(q.sum())
        return q / total if total > 0 else p

    def _vote(self, p: np.ndarray) -> tuple[int | None, float]:
        if self.config.smoothing == "mean":
            p = np.mean(np.stack(self._probs), axis=0)
        c = int(np.argmax(p))
        conf = float(p[c])
        if c == self._idle or conf < self.config.threshold:
            return None, conf
        return c, conf

    def push(self, probs: np.ndarray, t: float | None = None,
             expected: np.ndarray | None = None) -> CommitEvent | None:
        p = np.asarray(probs, dtype=np.float64)
        if p.shape != (len(self.glosses),):
            raise InputError(f"probabilities of frame {self._frame} have shape {p.shape}; "
                             f"expected ({len(self.glosses)},) for classes "
                             f"{', '.join(self.glosses[:8])}{', ...' if len(self.glosses) > 8 else ''}")
        if not np.all(np.isfinite(p)):
            raise InputError(f"probabilities of frame {self._frame} contain NaN or inf")
        cfg = self.config
        if expected is not None and cfg.unexpected_weight < 1.0:
            p = self._reweight(p, expected)
        frame = self._frame
        if t is None:
            t = frame / float(cfg.default_fps)
        t = float(t)
        if self._last_t is not None and t < self._last_t:
            raise InputError(f"timestamp of frame {frame} ({t}) is earlier than the previous "
                             f"frame's ({self._last_t})")
        self._last_t = t
        self._frame += 1
        self._probs.append(p)

        c, conf = self._vote(p)
        if c is not None and c == self._run_class:
            self._run_len += 1
        else:
            # The previous run ends here; the repeat rule decides whether that re-arms the
            # last committed gloss (only that gloss is ever disarmed).
            if cfg.repeat == "after_break" or (
                    cfg.repeat == "after_idle" and c is None
                    and int(np.argmax(p)) != self._last_commit_class):
                self._armed = True
            self._run_class = c
            self._run_len = 1 if c is not None else 0
            self._run_probs.clear()
        if c is None:
            return None
        self._run_probs.append(float(p[c]) if cfg.smoothing == "none" else conf)

        if self._run_len < cfg.consecutive:
            return None
        if (self._last_commit_frame is not None
                and frame - self._last_commit_frame <= cfg.cooldown):
            return None
        if c == self._last_commit_class and not self._armed and cfg.repeat != "always":
            return None
        if (c == self._last_commit_class and self._last_commit_frame is not None
                and frame - self._last_commit_frame <= cfg.repeat_gap):
            return None
        self._last_commit_frame = frame
        self._last_commit_class = c
        self._armed = False
        return CommitEvent(gloss=self.glosses[c], t=t, frame=frame,
                           confidence=float(np.mean(self._run_probs)))


# --------------------------------------------------------------------------- recording / replay


@dataclass
class ProbabilityStream:
    """A recorded stream of per-frame probabilities: what a live run fed its buffer."""

    probs: np.ndarray  # (N, C) float32 per-frame class probabilities
    t: np.ndarray  # (N,) float64 timestamps in seconds, non-decreasing
    glosses: tuple[str, ...]  # class order of the columns
    source: str = ""  # where the stream came from ("webcam:0", a video path, "synthetic:...")

    def __post_init__(self) -> None:
        self.probs = np.asarray(self.probs, dtype=np.float32)
        self.t = np.asarray(self.t, dtype=np.float64)
        self.glosses = tuple(str(g) for g in self.glosses)
        if self.probs.ndim != 2 or self.probs.shape[1] != len(self.glosses):
            raise InputError(f"probability stream has shape {self.probs.shape}; expected "
                             f"(N, {len(self.glosses)}) for {len(self.glosses)} classes")
        if self.t.shape != (self.probs.shape[0],):
            raise InputError(f"probability stream has {self.probs.shape[0]} frames but "
                             f"{self.t.shape} timestamps")
        if len(self.t) > 1 and np.any(np.diff(self.t) < 0):
            i = int(np.argmax(np.diff(self.t) < 0)) + 1
            raise InputError(f"probability stream timestamps go backwards at frame {i}")
        if not np.all(np.isfinite(self.probs)):
            raise InputError("probability stream contains NaN or inf probabilities")

    def __len__(self) -> int:
        return int(self.probs.shape[0])

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically as ``.npz`` (no pickle)."""
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:  # np.savez appends .npz to other names
            np.savez(tmp, format=np.array("signvla.probstream.v1"), probs=self.probs, t=self.t,
                     glosses=np.array(self.glosses, dtype=np.str_),
                     source=np.array(self.source, dtype=np.str_))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> ProbabilityStream:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"probability stream {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = {"probs", "t", "glosses"} - set(z.files)
                if missing:
                    raise InputError(f"{path} is not a probability stream: lacks "
                                     f"{sorted(missing)}")
                fmt = str(z["format"]) if "format" in z.files else ""
                if fmt and fmt != "signvla.probstream.v1":
                    raise InputError(f"{path}: unsupported probability stream format {fmt!r}")
                return cls(probs=z["probs"], t=z["t"], glosses=tuple(z["glosses"].tolist()),
                           source=str(z["source"]) if "source" in z.files else "")
        except InputError:
            raise
        except Exception as exc:  # corrupt zip, pickled arrays, ...
            raise InputError(f"cannot read probability stream {path}: {exc}") from None


class RecordingStabilizer:
    """Wraps a stabilizer and records every frame pushed through it, for exact replay later."""

    def __init__(self, inner: Stabilizer, source: str = "") -> None:
        self.inner = inner
        self.glosses = inner.glosses
        self.source = source
        self._probs: list[np.ndarray] = []
        self._t: list[float] = []

    def push(self, probs: np.ndarray, t: float | None = None,
             expected: np.ndarray | None = None) -> CommitEvent | None:
        n = len(self._probs)
        if t is None:
            cfg = getattr(self.inner, "config", None)
            t = n / float(getattr(cfg, "default_fps", 30.0))
        # Record the float32 values the stream file will hold, so replay sees identical input.
        p32 = np.asarray(probs, dtype=np.float32)
        event = self.inner.push(p32, t, expected)  # (the mask is not recorded: replay has none)
        self._probs.append(p32.copy())
        self._t.append(float(t))
        return event

    def reset(self) -> None:
        self.inner.reset()
        self._probs.clear()
        self._t.clear()

    def stream(self) -> ProbabilityStream:
        probs = (np.stack(self._probs) if self._probs
                 else np.zeros((0, len(self.glosses)), np.float32))
        return ProbabilityStream(probs=probs, t=np.array(self._t), glosses=self.glosses,
                                 source=self.source)


def replay(stream: ProbabilityStream | str | os.PathLike,
           config: StabilizerConfig | None = None) -> list[CommitEvent]:
    """Run a recorded stream through a fresh buffer; identical to the online run's commits."""
    if not isinstance(stream, ProbabilityStream):
        stream = ProbabilityStream.load(stream)
    stab = BufferStabilizer(stream.glosses, config)
    return [e for e in run_stream(stab, stream.probs, stream.t) if e is not None]


def run_stream(stab: Stabilizer, probs: Iterable[np.ndarray],
               t: Iterable[float] | None = None) -> list[CommitEvent | None]:
    """Push frames one by one; the per-frame results (``None`` where nothing committed)."""
    times = iter(t) if t is not None else None
    return [stab.push(p, None if times is None else float(next(times))) for p in probs]


STABILIZERS = {"buffer": BufferStabilizer}


def make_stabilizer(name: str, glosses: Sequence[str] | Vocabulary,
                    config: StabilizerConfig | None = None) -> Stabilizer:
    """A stabilizer by registry name; a bad name lists the choices."""
    try:
        cls = STABILIZERS[name]
    except KeyError:
        raise KeyError(f"unknown stabilizer {name!r}; choose one of: "
                       f"{', '.join(STABILIZERS)}") from None
    return cls(glosses, config)
