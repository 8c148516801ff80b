"""Training windows cut from continuous (synthetic) signing, labelled the way the live stream
needs them.

A recognizer trained only on isolated clips answers "which sign is in this window?" — in a
stream that answer stays the same for up to 32 frames after the sign ended (the window still
holds it), so the buffer commits it again after the hands pause. A live model must instead say
"a sign has *just ended* here": a window is labelled with a sign when that sign ended within
the last ``after`` frames (and the window holds most of it), IDLE when no sign ended recently,
and windows that end in the middle of a sign are left out (neither answer is right there).
The buffer then sees a short run of the sign right after it is signed, and IDLE otherwise.

The streams come from the synthetic signer (``signvla.data.synth.generate_stream``), with its
MediaPipe-like tracking noise; they are SYNTHETIC (see docs/synthetic.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from signvla.console import progress
from signvla.data.dataset import Sample
from signvla.features import FEATURES_V1, FeatureSpec
from signvla.recognition.data import ClipSet
from signvla.recognition.sequence import WINDOW
from signvla.vocab import IDLE, Vocabulary

#: what :class:`StreamWindowConfig` ``during`` may be
DURING = ("skip", "idle")


@dataclass(frozen=True)
class StreamWindowConfig:
    """How windows are cut from a stream and labelled."""

    window: int = WINDOW  # frames per window (the model's T)
    after: int = 8  # a window ending up to this many frames after a sign's end is that sign
    before: int = 1  # ... or this many frames before its end
    min_cover: float = 0.7  # the window must hold at least this fraction of the sign's frames
    idle_stride: int = 3  # keep every n-th IDLE window (they outnumber sign windows)
    sign_stride: int = 1  # keep every n-th sign window
    during: str = "skip"  # windows that end while a sign is still going on: "skip" (left out:
    #   neither answer is right there) or "idle" (IDLE: not yet a sign to commit; for a command
    #   expert in a mixture, whose IDLE vetoes the gate's mass there, signvla.recognition.mixture)

    def __post_init__(self) -> None:
        if self.during not in DURING:
            raise ValueError(f"StreamWindowConfig.during must be one of {', '.join(DURING)}, "
                             f"got {self.during!r}")
        for name in ("window", "idle_stride", "sign_stride"):
            if getattr(self, name) < 1:
                raise ValueError(f"StreamWindowConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.after < 0 or self.before < 0:
            raise ValueError(f"StreamWindowConfig.after/before must be >= 0, got "
                             f"{self.after}/{self.before}")
        if not 0.0 < self.min_cover <= 1.0:
            raise ValueError(f"StreamWindowConfig.min_cover must be in (0, 1], got {self.min_cover}")


def window_labels(segments: list[dict], n_frames: int,
                  config: StreamWindowConfig = StreamWindowConfig()) -> list[str | None]:
    """The label of the window ending at each frame: a gloss, IDLE, or None (left out)."""
    labels: list[str | None] = [IDLE] * n_frames
    signs = [s for s in segments if str(s["gloss"]).upper() != IDLE]
    for s in signs:
        a, b = int(s["start"]), int(s["end"])
        for e in range(a, min(n_frames, b + config.after + 1)):
            if e < b - config.before:  # the sign is still going on
                labels[e] = IDLE if config.during == "idle" else None
                continue
            w0 = e - config.window + 1
            covered = (min(b, e) - max(a, w0) + 1) / max(1, b - a + 1)
            labels[e] = str(s["gloss"]).upper() if covered >= config.min_cover else None
    return labels


def stream_windows(features: np.ndarray, segments: list[dict], vocab: Vocabulary,
                   config: StreamWindowConfig = StreamWindowConfig(),
                   ) -> tuple[list[np.ndarray], list[int]]:
    """Windows (the last ``window`` frames up to each kept frame) and their class indices."""
    labels = window_labels(segments, len(features), config)
    wins, ys = [], []
    n_idle = n_sign = 0
    for e, lab in enumerate(labels):
        if lab is None or lab not in vocab or e < 7:
            continue
        if lab == IDLE:
            n_idle += 1
            if n_idle % config.idle_stride:
                continue
        else:
            n_sign += 1
            if n_sign % config.sign_stride:
                continue
        wins.append(np.ascontiguousarray(features[max(0, e - config.window + 1): e + 1]))
        ys.append(vocab.index(lab))
    return wins, ys


def random_script(vocab: Vocabulary, rng: np.random.Generator, length: tuple[int, int] = (3, 6)
                  ) -> list[str]:
    """A random gloss sequence (signs only) for one training stream."""
    signs = [g for g in vocab.glosses if g != IDLE]
    n = int(rng.integers(length[0], length[1] + 1))
    return [str(g) for g in rng.choice(signs, size=n, replace=True)]


def random_streams(vocab: Vocabulary, n_streams: int, signers: list[int], seed: int = 0,
                   noise: str | None = "mediapipe", real_hands=None, real_hands_p: float = 0.0):
    """``(signer, script, stream)`` of ``n_streams`` random synthetic streams, signer by signer
    in turn: the live recipe's training and validation streams (and what a probe scoring them
    must draw, so it sees exactly those). With a ``real_hands`` bank
    (:class:`~signvla.data.synth.realhands.HandBank`), a ``real_hands_p`` share of the streams
    (every stream an independent draw) gets real fingers; the scripts stay the same."""
    from signvla.data.synth import generate_stream

    rng = np.random.default_rng(seed)
    pick = np.random.default_rng([seed, 7001])  # its own stream: the scripts do not move
    for i in range(n_streams):
        signer = int(signers[i % len(signers)])
        script = random_script(vocab, rng)
        bank = real_hands if real_hands is not None and pick.random() < real_hands_p else None
        yield signer, script, generate_stream(" ".join(script), signer=signer, seed=seed, rep=i,
                                              noise=noise, real_hands=bank)


def build_stream_clipset(vocab: Vocabulary, n_streams: int, signers: list[int], seed: int = 0,
                         noise: str | None = "mediapipe", spec: FeatureSpec = FEATURES_V1,
                         config: StreamWindowConfig = StreamWindowConfig(),
                         split: str = "train", desc: str = "streams", real_hands=None,
                         real_hands_p: float = 0.0) -> ClipSet:
    """Windows from ``n_streams`` random synthetic streams by the given signers (a
    ``real_hands_p`` share of them with the real fingers of the ``real_hands`` bank)."""
    feats: list[np.ndarray] = []
    labels: list[int] = []
    samples: list[Sample] = []
    for signer, _, st in progress(random_streams(vocab, n_streams, signers, seed, noise,
                                                 real_hands, real_hands_p),
                                  total=n_streams, desc=desc):
        f = spec.compute(st.truth)
        w, y = stream_windows(f, st.segments, vocab, config)
        feats += w
        labels += y
        samples += [Sample(f"synth-s{signer:03d}", "", vocab.glosses[k], split=split) for k in y]
    return ClipSet(feats, np.asarray(labels, np.int64), samples)


def read_rendered_stream(glosses: str, signer: int, seed: int, rep: int, extractor, name: str,
                         optics: bool | None = None, via_mp4: bool = False):
    """Render a SYNTHETIC stream and read it with ``extractor`` (a MediaPipe extractor, reset
    first): the landmarks MediaPipe really reports on it, with the ground-truth timings in
    ``meta.segments`` (what :func:`mediapipe_stream_clipset` reads back). ``optics``: the
    renderer's lens switch (None: its default); ``via_mp4``: encode the frames as the MP4 that
    ``signvla synth --stream`` writes and read them back first, so the landmarks carry the
    codec's artefacts too (what ``signvla stream --source clip.mp4`` sees)."""
    import tempfile
    from pathlib import Path

    from signvla.data.synth import generate_stream, write_mp4
    from signvla.landmarks.base import extract_clip
    from signvla.sources import ArraySource, VideoFileSource

    st = generate_stream(glosses, signer=signer, seed=seed, rep=rep, render=True, optics=optics)
    extractor.reset()
    if via_mp4:
        with tempfile.TemporaryDirectory() as tmp:
            clip = write_mp4(st.frames, Path(tmp) / f"{name.replace(':', '_')}.mp4", st.truth.fps)
            seq = extract_clip(VideoFileSource(clip), extractor)
        seq.source = f"{name} (via MP4)"
    else:
        seq = extract_clip(ArraySource(st.frames, fps=st.truth.fps, name=name), extractor)
    from signvla.data.synth.render import DEFAULT_OPTICS

    seq.meta.update({"segments": st.segments, "glosses": list(st.glosses), "signer": signer,
                     "synthetic": True, "via_mp4": bool(via_mp4),
                     "optics": DEFAULT_OPTICS if optics is None else bool(optics)})
    return seq


#: Signer ids from here up are held out: the demo's and ``evaluate-e2e``'s signers.
FIRST_HELD_OUT_SIGNER = 100


RENDER_MANIFEST = "render.json"


def _check_render_manifest(out, settings: dict) -> None:
    """A folder of rendered streams records what made them (``render.json``: the settings and
    the lexicon fingerprint); resuming with other settings or after a lexicon edit would mix
    two sets of streams under one name, so it is refused. A folder of streams without the file
    (older signvla) is used with a warning, and keeps no manifest, so the warning stays."""
    import json

    from signvla.data.synth.lexicon import check_lexicon, lexicon_digest
    from signvla.errors import InputError
    from signvla.files import atomic_write_text

    path = out / RENDER_MANIFEST
    remedy = f"remove {out} or render into another folder"
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"{path} is corrupt ({exc}); {remedy}") from None
        made = old.get("settings", {})
        diff = {k: made.get(k) for k, v in settings.items() if made.get(k) != v}
        if diff:
            raise InputError(f"{out} holds streams rendered with other settings {diff}; "
                             f"use those to resume, or {remedy}")
        check_lexicon(old.get("lexicon"), f"rendered streams {out}", remedy)
    elif any(out.glob("stream_*.npz")):
        check_lexicon(None, f"rendered streams {out}", remedy)
    else:
        atomic_write_text(path, json.dumps({"settings": settings, "lexicon": lexicon_digest(),
                                            "synthetic": True}, indent=1))


def render_mp_streams(out, vocab: Vocabulary, streams: int, first_signer: int, signers: int,
                      seed: int, optics: bool | None = None, via_mp4: bool = False,
                      extractor=None) -> list:
    """Write ``out/stream_NNN.npz``: ``streams`` random SYNTHETIC streams rendered and read by
    the real MediaPipe Hands (:func:`read_rendered_stream`), so the live recognizer trains on the
    landmarks it really sees (misses, handedness flips, landmark error on rendered hands).

    Stream ``i`` is signed by signer ``first_signer + i % signers``; its script is the ``i``-th
    draw of a generator seeded with ``seed``, drawn even when the file exists, so a resumed run
    writes exactly the streams an uninterrupted one would. Signers >= 100 are refused: they
    are the held-out evaluation signers. ``extractor``: a MediaPipe extractor to reuse (made
    and closed here when None). Returns the stream files, in order."""
    from pathlib import Path

    from signvla.console import info
    from signvla.errors import InputError

    if streams < 0 or signers < 1 or first_signer < 0:
        raise InputError(f"render_mp_streams: streams >= 0, signers >= 1, first_signer >= 0 "
                         f"(got {streams}, {signers}, {first_signer})")
    if first_signer + signers > FIRST_HELD_OUT_SIGNER:
        raise InputError(f"signers {first_signer}..{first_signer + signers - 1}: signers >= "
                         f"{FIRST_HELD_OUT_SIGNER} are held out for evaluation")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_render_manifest(out, {"vocab": vocab.name, "first_signer": first_signer,
                                 "signers": signers, "seed": seed, "optics": optics,
                                 "via_mp4": via_mp4})
    rng = np.random.default_rng(seed)
    own = extractor is None
    paths = []
    try:
        for i in range(streams):
            script = random_script(vocab, rng)
            path = out / f"stream_{i:03d}.npz"
            paths.append(path)
            if path.exists():
                continue
            if extractor is None:
                from signvla.landmarks.extractors import make_extractor

                extractor = make_extractor("hands")
            signer = first_signer + i % signers
            seq = read_rendered_stream(" ".join(script), signer, seed, i, extractor,
                                       f"synthetic:{i}", optics=optics, via_mp4=via_mp4)
            seq.save(path)
            info(f"{path}: {' '.join(script)} (signer {signer}, {len(seq)} frames, "
                 f"hands in {seq.present.any(axis=1).mean():.0%})")
    finally:
        if own and extractor is not None:
            extractor.close()
    return paths


def mediapipe_stream_clipset(vocab: Vocabulary, folders: list, spec: FeatureSpec = FEATURES_V1,
                             config: StreamWindowConfig = StreamWindowConfig()) -> ClipSet:
    """Windows from landmark files of rendered streams read by the real MediaPipe
    (:func:`render_mp_streams`: ``meta.segments`` holds the ground-truth timings)."""
    from pathlib import Path

    from signvla.errors import InputError
    from signvla.landmarks.sequence import LandmarkSequence

    feats: list[np.ndarray] = []
    labels: list[int] = []
    samples: list[Sample] = []
    # hidden names are a killed write's temporaries (signvla.files.atomic_path), never streams
    paths = sorted(p for d in folders for p in Path(d).glob("*.npz") if not p.name.startswith("."))
    if not paths:
        raise InputError(f"no stream landmark files (*.npz) in {', '.join(map(str, folders))}")
    for p in paths:
        seq = LandmarkSequence.load(p)
        segs = seq.meta.get("segments")
        if not isinstance(segs, list):
            raise InputError(f"{p} has no meta.segments (ground-truth timings)")
        w, y = stream_windows(spec.compute(seq), segs, vocab, config)
        feats += w
        labels += y
        who = str(seq.meta.get("signer", p.stem))
        samples += [Sample(f"mp-{who}", "", vocab.glosses[k], split="train") for k in y]
    return ClipSet(feats, np.asarray(labels, np.int64), samples)


def isolated_clip_windows(clips: ClipSet, config: StreamWindowConfig = StreamWindowConfig(),
                          full_window: bool = False) -> ClipSet:
    """Isolated clips (real signers' recordings, one sign each) as training windows of the live
    model: as they are (the window ``evaluate`` and a stream's first frames give, short and
    left-aligned), and with ``full_window`` also at the end of a full window whose earlier
    frames hold no hands (a signer who raised the hands and signed: what the stream window right
    after the sign ends holds). The label is the clip's gloss: an isolated clip ends with its
    sign, where the stability buffer needs the sign's window (:func:`window_labels`). Clips of
    ``window`` frames or more are kept once (the model resamples them). Absent-hand frames are
    zero features, as the feature spec writes them.

    ``full_window`` is off in the shipped recipe: tutorial takes hold or repeat their sign for
    the whole take, so as full windows they taught the live model to keep answering a sign
    after it ended (repeated commits on the synthetic test streams: 7 of 12 commands, against
    9 before; docs/training.md)."""
    t = config.window
    feats: list[np.ndarray] = []
    labels: list[int] = []
    samples: list[Sample] = []
    for f, y, s in zip(clips.features, clips.labels, clips.samples, strict=True):
        views = [f]
        if full_window and len(f) < t:
            views.append(np.concatenate([np.zeros((t - len(f), f.shape[1]), f.dtype), f]))
        feats += views
        labels += [int(y)] * len(views)
        samples += [s] * len(views)
    return ClipSet(feats, np.asarray(labels, np.int64), samples)
