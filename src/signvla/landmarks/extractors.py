"""MediaPipe landmark extractors: Hands (default), Holistic, and the Tasks API HandLandmarker.

- ``hands``: legacy ``mp.solutions.hands`` with the models bundled in ``mediapipe==0.10.21``
  (nothing is downloaded). Image + world coordinates, handedness score per hand.
- ``holistic``: legacy ``mp.solutions.holistic`` (pose + hands, bundled). Hands come from the body
  pose, so left/right follow the body; no hand world coordinates (the legacy graph does not
  output them); the 33 body landmarks go into ``LandmarkSequence.pose``.
- ``tasks``: ``mediapipe.tasks`` HandLandmarker in VIDEO mode from a user-supplied ``.task``
  model file (the Tasks API has no bundled model; we never download one).

All three hide MediaPipe's absl/glog/TFLite start-up chatter from the terminal (see
:func:`quiet_native_logs`), and resolve handedness with :func:`signvla.landmarks.base.assign_hands`.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.landmarks.base import FrameLandmarks, LandmarkExtractor, assign_hands, unmirror_pose
from signvla.landmarks.sequence import LEFT, NUM_POSE_LANDMARKS, RIGHT
from signvla.sources import quiet_stderr


def _set_log_env() -> None:
    # Must be set before mediapipe's native code starts logging; harmless if already set.
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


@contextlib.contextmanager
def quiet_native_logs() -> Iterator[None]:
    """Silence MediaPipe's C++ logging (TFLite "Created delegate", absl "W0000 ..." lines), which
    is written straight to file descriptor 2 while a graph starts its models. Set
    ``SIGNVLA_MEDIAPIPE_LOGS=1`` to see everything when debugging."""
    _set_log_env()
    try:
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.ERROR)
    except Exception:  # absl is a mediapipe dependency, but never fail over logging
        pass
    with quiet_stderr(os.environ.get("SIGNVLA_MEDIAPIPE_LOGS") == "1"):
        yield


def _mediapipe():
    _set_log_env()
    with quiet_native_logs():
        return require("mediapipe", purpose="landmark extraction")


_BLANK = np.zeros((64, 64, 3), np.uint8)


def _sync_start(process) -> None:
    """Run one blank frame through a freshly (re)started graph, quietly.

    A MediaPipe graph opens its calculators (and so creates its TFLite delegates, which log)
    on its own threads after start-up returns; the first frame waits for all of them. Doing
    that inside :func:`quiet_native_logs` keeps the log lines off the terminal without racing
    them."""
    with quiet_native_logs():
        process(_BLANK)


EXTRACTOR_KINDS = ("hands", "holistic", "tasks")


@dataclass(frozen=True)
class ExtractorConfig:
    """How to run MediaPipe; stored (as the extractor name) in every landmark file."""

    kind: str = "hands"  # one of EXTRACTOR_KINDS
    mirrored: bool = False  # True if frames are selfie-mirrored (flipped left-right)
    model_complexity: int = 1  # legacy solutions: 0 (lite) or 1 (full); holistic also 2
    min_detection_confidence: float = 0.5  # palm/pose detector threshold in [0, 1]
    # Hand-presence score below which a tracked hand is dropped and the palm detector re-runs,
    # in [0, 1]. 0.3, not MediaPipe's 0.5: signing moves fast and makes self-occluding shapes
    # (fists, flat-O) whose presence score dips, and a dropped hand costs frames of zeros until
    # re-detection (docs/landmarks.md has the measurement).
    min_tracking_confidence: float = 0.3
    static_image_mode: bool = False  # True: detect on every frame (no tracking); slower
    max_num_hands: int = 2  # hands to look for (the 544-d features use two)
    task_model: str = ""  # path to a HandLandmarker .task file; required for kind="tasks"

    def __post_init__(self) -> None:
        if self.kind not in EXTRACTOR_KINDS:
            raise KeyError(f"unknown extractor {self.kind!r}; choose one of: "
                           f"{', '.join(EXTRACTOR_KINDS)}")
        top = 2 if self.kind == "holistic" else 1
        if self.model_complexity not in range(top + 1):
            raise ValueError(f"model_complexity must be 0..{top} for {self.kind}, "
                             f"got {self.model_complexity}")
        for f in ("min_detection_confidence", "min_tracking_confidence"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{f} must be in [0, 1], got {v}")
        if self.max_num_hands not in (1, 2):
            raise ValueError(f"max_num_hands must be 1 or 2, got {self.max_num_hands}")
        if self.kind == "tasks":
            check_task_model(self.task_model)

    @property
    def label(self) -> str:
        """What the name of the extractor records about this config."""
        parts = [self.kind, f"c{self.model_complexity}"]
        if self.mirrored:
            parts.append("mirrored")
        if self.static_image_mode:
            parts.append("static")
        return "-".join(parts)


def check_task_model(path: str) -> Path:
    """The ``.task`` file for the Tasks API, or a clear error saying what is wrong with it."""
    if not path:
        raise InputError("the Tasks API extractor needs a HandLandmarker model: pass "
                         "--task-model PATH/hand_landmarker.task (MediaPipe does not bundle one "
                         "and SignVLA never downloads models)")
    p = Path(path)
    if not p.is_file():
        raise InputError(f"task model not found: {p}")
    with open(p, "rb") as f:
        head = f.read(4)
    if head[:2] != b"PK":  # .task files are zip bundles of .tflite models
        raise InputError(f"{p} is not a MediaPipe .task bundle (expected a zip archive)")
    return p


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("mediapipe")
    except Exception:
        return "unknown"


def extractor_name(config: ExtractorConfig) -> str:
    """The name an extractor for ``config`` records in its landmark files (resume checks use it
    without starting MediaPipe)."""
    if config.kind == "tasks":
        return f"mediapipe-tasks-{Path(config.task_model).name}-{config.label}-{_version()}"
    return f"mediapipe-{config.label}-{_version()}"


def _points(lms) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in lms], np.float32)


class HandsExtractor:
    """MediaPipe Hands (legacy solution, bundled models)."""

    has_world = True
    has_pose = False

    def __init__(self, config: ExtractorConfig | None = None) -> None:
        self.config = config or ExtractorConfig()
        mp = _mediapipe()
        self.name = extractor_name(self.config)
        c = self.config
        with quiet_native_logs():
            self._impl = mp.solutions.hands.Hands(
                static_image_mode=c.static_image_mode, max_num_hands=c.max_num_hands,
                model_complexity=c.model_complexity,
                min_detection_confidence=c.min_detection_confidence,
                min_tracking_confidence=c.min_tracking_confidence)
            _sync_start(self._impl.process)
        self._warm = False
        self._dirty = False

    def _run(self, rgb: np.ndarray):
        if self._warm:
            return self._impl.process(rgb)
        # Each (re)started graph logs as its models start, the landmark model only once a palm
        # is found: stay quiet until then.
        with quiet_native_logs():
            r = self._impl.process(rgb)
        self._warm = bool(r.multi_hand_landmarks)
        return r

    def process(self, rgb: np.ndarray, timestamp_ms: int | None = None) -> FrameLandmarks:
        self._dirty = True
        r = self._run(rgb)
        if not r.multi_hand_landmarks:
            return FrameLandmarks.empty(world=True)
        labels = [h.classification[0].label for h in r.multi_handedness]
        scores = [float(h.classification[0].score) for h in r.multi_handedness]
        hands = [_points(h.landmark) for h in r.multi_hand_landmarks]
        worlds = ([_points(w.landmark) for w in r.multi_hand_world_landmarks]
                  if r.multi_hand_world_landmarks else [np.zeros_like(h) for h in hands])
        return assign_hands(labels, scores, hands, worlds, self.config.mirrored, "selfie")

    def reset(self) -> None:
        if self._dirty:
            # restarts the graph, whose models log again as they open, on the graph's threads,
            # while reset() is still running: quiet from here (it leaked 1 clip in 25-60)
            with quiet_native_logs():
                self._impl.reset()
                _sync_start(self._impl.process)
            self._dirty = False
            self._warm = False

    def close(self) -> None:
        self._impl.close()


class HolisticExtractor:
    """MediaPipe Holistic (legacy solution, bundled models): body pose + both hands."""

    has_world = False
    has_pose = True

    def __init__(self, config: ExtractorConfig | None = None) -> None:
        self.config = config or ExtractorConfig(kind="holistic")
        mp = _mediapipe()
        self.name = extractor_name(self.config)
        c = self.config
        with quiet_native_logs():
            self._impl = mp.solutions.holistic.Holistic(
                static_image_mode=c.static_image_mode, model_complexity=c.model_complexity,
                min_detection_confidence=c.min_detection_confidence,
                min_tracking_confidence=c.min_tracking_confidence)
            _sync_start(self._impl.process)
        self._warm = False
        self._dirty = False

    def process(self, rgb: np.ndarray, timestamp_ms: int | None = None) -> FrameLandmarks:
        self._dirty = True
        if self._warm:
            r = self._impl.process(rgb)
        else:  # models start lazily (hands only once a body is seen): keep it quiet till then
            with quiet_native_logs():
                r = self._impl.process(rgb)
            self._warm = r.left_hand_landmarks is not None or r.right_hand_landmarks is not None
        labels, hands = [], []
        # Holistic's left/right hand outputs follow the body pose (anatomical labels).
        for lab, h in (("Left", r.left_hand_landmarks), ("Right", r.right_hand_landmarks)):
            if h is not None:
                labels.append(lab)
                hands.append(_points(h.landmark))
        out = assign_hands(labels, [1.0] * len(hands), hands, None, self.config.mirrored,
                           "anatomical")
        pose = np.zeros((NUM_POSE_LANDMARKS, 4), np.float32)
        if r.pose_landmarks is not None:
            pose = np.array([(p.x, p.y, p.z, p.visibility) for p in r.pose_landmarks.landmark],
                            np.float32)
            # visibility 0 would read as "absent"; a detected landmark keeps a tiny floor
            pose[:, 3] = np.maximum(pose[:, 3], 1e-6)
            if self.config.mirrored:
                pose = unmirror_pose(pose)
        out.pose = pose
        return out

    def reset(self) -> None:
        if self._dirty:
            # restarts the graph, whose models log again as they open, on the graph's threads,
            # while reset() is still running: quiet from here (it leaked 1 clip in 25-60)
            with quiet_native_logs():
                self._impl.reset()
                _sync_start(self._impl.process)
            self._dirty = False
            self._warm = False

    def close(self) -> None:
        self._impl.close()


# The Tasks HandLandmarker of mediapipe 0.10.21 names hands the other way round from the legacy
# Hands solution: run on the same image with the same model weights (a .task bundle assembled
# from the legacy graph's own .tflite files), legacy says "Right" where Tasks says "Left"
# (tests/test_landmarks.py). So its labels are the signer's own for an un-mirrored image.
# (Issue reports say tasks-vision 0.10.0 still used the selfie convention.)
TASKS_LABEL_CONVENTION = "anatomical"


class TasksHandExtractor:
    """MediaPipe Tasks API HandLandmarker (VIDEO mode) from a user-supplied ``.task`` file.

    Unlike legacy Hands, its handedness labels are anatomical for an un-mirrored image
    (:data:`TASKS_LABEL_CONVENTION`, see docs/landmarks.md)."""

    has_world = True
    has_pose = False

    def __init__(self, config: ExtractorConfig) -> None:
        self.config = config
        self.model_path = check_task_model(config.task_model)
        self._mp = _mediapipe()
        self.name = extractor_name(config)
        self._impl = None
        self._open()

    def _open(self) -> None:
        mp = self._mp
        vision = mp.tasks.vision
        opts = vision.HandLandmarkerOptions(
            base_options=mp.tasks.BaseOptions(model_asset_path=str(self.model_path)),
            running_mode=vision.RunningMode.VIDEO, num_hands=self.config.max_num_hands,
            min_hand_detection_confidence=self.config.min_detection_confidence,
            min_hand_presence_confidence=self.config.min_detection_confidence,
            min_tracking_confidence=self.config.min_tracking_confidence)
        try:
            with quiet_native_logs():
                self._impl = vision.HandLandmarker.create_from_options(opts)
                blank = mp.Image(image_format=mp.ImageFormat.SRGB, data=_BLANK)
                self._impl.detect_for_video(blank, 0)  # see _sync_start
        except (RuntimeError, ValueError) as exc:
            raise InputError(f"cannot load task model {self.model_path}: {exc}") from None
        self._last_ts = 0
        self._dirty = False
        self._warm = False

    def process(self, rgb: np.ndarray, timestamp_ms: int | None = None) -> FrameLandmarks:
        mp = self._mp
        ts = self._last_ts + 33 if timestamp_ms is None else int(timestamp_ms)
        ts = max(ts, self._last_ts + 1)
        self._last_ts = ts
        self._dirty = True
        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
        if self._warm:
            r = self._impl.detect_for_video(image, ts)
        else:
            with quiet_native_logs():
                r = self._impl.detect_for_video(image, ts)
            self._warm = bool(r.hand_landmarks)
        if not r.hand_landmarks:
            return FrameLandmarks.empty(world=True)
        labels = [h[0].category_name for h in r.handedness]
        scores = [float(h[0].score) for h in r.handedness]
        hands = [_points(h) for h in r.hand_landmarks]
        worlds = [_points(w) for w in r.hand_world_landmarks] if r.hand_world_landmarks else None
        return assign_hands(labels, scores, hands, worlds or [np.zeros_like(h) for h in hands],
                            self.config.mirrored, TASKS_LABEL_CONVENTION)

    def reset(self) -> None:
        if self._dirty:  # VIDEO mode timestamps must restart: a fresh landmarker per clip
            self.close()
            self._open()

    def close(self) -> None:
        if self._impl is not None:
            self._impl.close()
            self._impl = None


EXTRACTORS: dict[str, type] = {
    "hands": HandsExtractor,
    "holistic": HolisticExtractor,
    "tasks": TasksHandExtractor,
}


def make_extractor(config: ExtractorConfig | str = "hands") -> LandmarkExtractor:
    """An extractor for ``config`` (or a kind name with default settings)."""
    if isinstance(config, str):
        if config not in EXTRACTORS:
            raise KeyError(f"unknown extractor {config!r}; choose one of: {', '.join(EXTRACTORS)}")
        config = ExtractorConfig(kind=config)
    return EXTRACTORS[config.kind](config)


__all__ = ["EXTRACTORS", "EXTRACTOR_KINDS", "ExtractorConfig", "HandsExtractor",
           "HolisticExtractor", "LEFT", "RIGHT", "TasksHandExtractor", "check_task_model",
           "extractor_name",
           "make_extractor", "quiet_native_logs"]
