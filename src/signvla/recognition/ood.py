"""Out-of-distribution guard: say when inputs lie far outside what a model was trained on.

A model answers *something* for any input; when the features lie far outside its training
data (a ``.pose`` file whose z is not wrist-relative, pixel coordinates, hands in the wrong
slots) the answer is noise, often the same class for every clip. This module compares a
clip's features with the **training feature statistics every checkpoint carries**: the
per-feature mean and standard deviation fitted on its training split (over the frames where
each hand is present), stored as the model's normalisation buffers (``feat_mean`` /
``feat_std``). A checkpoint without them (all means 0 and stds 1, e.g. a model built without
normalisation) gets ``statistics: "none"`` and no verdict: nothing is guessed.

Per hand and feature group (:data:`GROUPS`), the score is the median over the present frames
and the group's dimensions of ``|x - mean| / std``: about 0.67 for data like the training
data, and :data:`THRESHOLD` (4) or more when the typical value lies four training standard
deviations away. Each flagged group names its likely cause (:data:`CAUSES`).

``signvla recognize`` / ``evaluate`` print the warnings and put them under ``"ood"`` in
``--json``; streams and the web app call :func:`check_window` on their model windows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from signvla.features import ABS, DIR, PER_HAND, REL, SHAPE, VEL

#: median |z| (in training stds) from which a group counts as far outside the training data
THRESHOLD = 4.0
HANDS = ("left", "right")
#: group name -> index range within one hand's 272 features
GROUPS: dict[str, np.ndarray] = {
    "ABS-xy": np.array([i for i in range(ABS.start, ABS.stop) if i % 3 != 2]),
    "ABS-z": np.arange(ABS.start + 2, ABS.stop, 3),
    "REL": np.arange(REL.start, REL.stop),
    "DIR": np.arange(DIR.start, DIR.stop),
    "SHAPE": np.arange(SHAPE.start, SHAPE.stop),
    "VEL": np.arange(VEL.start, VEL.stop),
}
CAUSES: dict[str, str] = {
    "ABS-xy": "hands far from where the training signers had them: coordinates not "
              "image-normalised (pixels?), another camera distance or framing, or the signer "
              "off-centre",
    "ABS-z": "z is not relative to the wrist at MediaPipe's scale (a depth offset or pixel z, "
             "e.g. a .pose or .npy file from another tool that was not converted)",
    "REL": "hand shapes unlike the training data: another landmark order, hands in the wrong "
           "slots (a selfie-mirrored recording without --mirrored), a wrong aspect ratio, or "
           "signs the model was not trained on",
    "DIR": "bone directions unlike the training data: another landmark order, mirrored "
           "hands (--mirrored?), or a wrong aspect ratio",
    "SHAPE": "hand shapes unlike the training data: another landmark order or signs the model "
             "was not trained on",
    "VEL": "movement unlike the training data: another frame rate, jittery tracking, or much "
           "faster signing",
}


#: MediaPipe puts the wrist at z = 0 (the training data's wrist z has a std near 0.002): a wrist
#: farther from 0 than this means the file's z is not MediaPipe's wrist-relative z
WRIST_Z_TOL = 0.02
#: a hand this many times larger (or smaller) in the image than the training hands is named
SCALE_RATIO = 1.5


def _z_cause(kind: str, ratio: float) -> str:
    """The likely cause of an ABS-z verdict. A wrist at z = 0 rules out a missing conversion
    (an offset or pixel z moves the wrist too); real close-up photos of hands were flagged with
    the conversion advice, which was wrong for them."""
    if kind == "near":
        return (f"the hand is {ratio:.1f}x larger in the image than the training hands (a camera "
                f"much nearer, or a crop around the hand): MediaPipe's z grows with the hand's "
                f"size in the image; z is wrist-relative (the wrist is at 0), so this is not a "
                f"conversion problem")
    if kind == "far":
        return (f"the hand is {1 / ratio:.1f}x smaller in the image than the training hands (a "
                f"camera much farther): MediaPipe's z shrinks with the hand's size in the image; "
                f"z is wrist-relative (the wrist is at 0), so this is not a conversion problem")
    if kind == "spread":
        return ("depths unlike the training data although z is wrist-relative (the wrist is at "
                "0): hands turned towards or away from the camera more than in training, or a "
                "z scale other than MediaPipe's")
    return CAUSES["ABS-z"]


def _z_kind(x: np.ndarray, mean: np.ndarray) -> tuple[str, float]:
    """(kind, hand-size ratio) for one hand's present frames ``x`` (n, 272) against the training
    means of that hand: "convention" (the wrist is not at z = 0), "near", "far" or "spread"."""
    a = x[:, ABS.start:ABS.stop].reshape(-1, 21, 3)
    m = mean[ABS.start:ABS.stop].reshape(21, 3)
    size = float(np.median(np.linalg.norm(a[:, 9, :2] - a[:, 0, :2], axis=1)))
    train = float(np.linalg.norm(m[9, :2] - m[0, :2]))
    ratio = size / train if train > 0 else 1.0
    if float(np.median(np.abs(a[:, 0, 2]))) > WRIST_Z_TOL:
        return "convention", ratio
    if ratio >= SCALE_RATIO:
        return "near", ratio
    if ratio <= 1 / SCALE_RATIO:
        return "far", ratio
    return "spread", ratio


def training_statistics(model: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """(mean, std) per feature from a model's normalisation buffers; None when it has none."""
    mean = getattr(model, "feat_mean", None)
    std = getattr(model, "feat_std", None)
    if mean is None or std is None:
        return None
    m = np.asarray(mean.detach().cpu().numpy() if hasattr(mean, "detach") else mean, np.float64)
    s = np.asarray(std.detach().cpu().numpy() if hasattr(std, "detach") else std, np.float64)
    if m.shape != s.shape or (not m.any() and np.all(s == 1.0)):
        return None
    return m, s


@dataclass
class OODReport:
    """The verdict on one input (a clip, a window, or a whole evaluation)."""

    statistics: str  # "training" (the checkpoint's normalisation statistics) or "none"
    scores: dict[str, float] = field(default_factory=dict)  # "right ABS-z" -> median |z|
    flagged: list[dict[str, Any]] = field(default_factory=list)  # {hand, group, score, cause}
    frames: int = 0  # frames with at least one hand
    no_hands: bool = False  # no hand in any frame

    @property
    def ok(self) -> bool:
        return not self.flagged and not self.no_hands

    def warnings(self) -> list[str]:
        if self.statistics == "none":
            return []
        out = [f"{f['hand']} hand {f['group']} features are {f['score']:.1f} training stds "
               f"from the training data; likely cause: {f['cause']}" for f in self.flagged]
        if self.no_hands:
            out.append("no hand was found in any frame: the model sees only zeros")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "statistics": self.statistics, "threshold": THRESHOLD,
                "frames_with_hands": self.frames, "no_hands": self.no_hands,
                "flagged": self.flagged, "scores": {k: round(v, 3) for k, v in self.scores.items()},
                "warnings": self.warnings()}


def check_features(stats: tuple[np.ndarray, np.ndarray] | None, features: np.ndarray,
                   threshold: float = THRESHOLD) -> OODReport:
    """Compare per-frame features (n, 544) with training statistics (mean, std)."""
    if stats is None:
        return OODReport("none")
    mean, std = stats
    x = np.asarray(features, np.float64)
    rep = OODReport("training")
    any_hand = np.zeros(len(x), bool)
    for h, hand in enumerate(HANDS):
        o = h * PER_HAND
        present = np.abs(x[:, o:o + PER_HAND]).sum(axis=1) > 0
        any_hand |= present
        if not present.any():
            continue
        z = np.abs(x[present, o:o + PER_HAND] - mean[o:o + PER_HAND]) / std[o:o + PER_HAND]
        for g, idx in GROUPS.items():
            if g == "VEL" and present.sum() < 2:
                continue
            score = float(np.median(z[:, idx]))
            rep.scores[f"{hand} {g}"] = score
            if score >= threshold:
                flag = {"hand": hand, "group": g, "score": round(score, 2), "cause": CAUSES[g]}
                if g == "ABS-z":
                    kind, ratio = _z_kind(x[present, o:o + PER_HAND], mean[o:o + PER_HAND])
                    flag.update(cause=_z_cause(kind, ratio), kind=kind,
                                hand_size_ratio=round(ratio, 2))
                rep.flagged.append(flag)
    rep.frames = int(any_hand.sum())
    rep.no_hands = len(x) > 0 and not any_hand.any()
    return rep


def model_view(recognizer: Any, features: np.ndarray) -> np.ndarray:
    """The features as the recognizer's model sees them: a wrapper that transforms its input
    (the left-handed reading mirrors it) says how with ``view_features``."""
    view = getattr(recognizer, "view_features", None)
    return view(features) if view is not None else features


def check_clip(recognizer: Any, features: np.ndarray) -> OODReport:
    """The verdict on a clip's features for a recognizer (anything with a torch ``model``)."""
    return check_features(training_statistics(getattr(recognizer, "model", None)),
                          model_view(recognizer, features))


def check_window(recognizer: Any, window: np.ndarray, mask: np.ndarray) -> OODReport:
    """The verdict on one model window (T, 544) with its mask: streams and the web app."""
    w = np.asarray(window)[np.asarray(mask, bool)]
    return check_clip(recognizer, w)


def summarize(reports: list[OODReport]) -> dict[str, Any]:
    """Many clips' verdicts in one object (``signvla evaluate``): per flagged group how many
    clips, and the median score."""
    if not reports:
        return {"statistics": "none", "clips": 0}
    if all(r.statistics == "none" for r in reports):
        return {"statistics": "none", "clips": len(reports), "flagged_clips": 0, "groups": {}}
    groups: dict[str, list[float]] = {}
    causes: dict[str, str] = {}
    kinds: dict[str, list[tuple[str, float]]] = {}
    for r in reports:
        for f in r.flagged:
            key = f"{f['hand']} {f['group']}"
            groups.setdefault(key, []).append(f["score"])
            causes[key] = f["cause"]
            if "kind" in f:
                kinds.setdefault(key, []).append((f["kind"], f["hand_size_ratio"]))
    for key, ks in kinds.items():  # the commonest kind, at the median size of its clips
        names = [k for k, _ in ks]
        kind = max(sorted(set(names)), key=names.count)
        causes[key] = _z_cause(kind, float(np.median([q for k, q in ks if k == kind])))
    flagged = sum(not r.ok for r in reports)
    return {"statistics": "training", "clips": len(reports), "flagged_clips": flagged,
            "no_hands_clips": sum(r.no_hands for r in reports),
            "groups": {k: {"clips": len(v), "median_score": round(float(np.median(v)), 2),
                           "cause": causes[k]} for k, v in sorted(groups.items())}}


def summary_warnings(summary: dict[str, Any]) -> list[str]:
    out = []
    n = summary.get("clips", 0)
    for k, g in summary.get("groups", {}).items():
        out.append(f"{g['clips']}/{n} clips: {k} features far outside the training data "
                   f"(median {g['median_score']} stds); likely cause: {g['cause']}")
    if summary.get("no_hands_clips"):
        out.append(f"{summary['no_hands_clips']}/{n} clips have no hand in any frame")
    return out


class OODMonitor:
    """The guard for live use: per-frame features in, each far-off group warned about once.

    Every ``every`` frames the last ``every`` frames with a hand are checked; a group newly
    found far outside the training data is reported once per session (``warn`` is called
    with the message, :attr:`reports` keeps the verdicts), so a stream or the web app tells
    the user at once without repeating itself every second."""

    def __init__(self, recognizer: Any, every: int = 32, warn: Any = None) -> None:
        self.stats = training_statistics(getattr(recognizer, "model", None))
        self._recognizer = recognizer
        self.every = max(2, int(every))
        self._buf: list[np.ndarray] = []
        self.warned: set[str] = set()
        self.messages: list[str] = []  # every warning given, in order (the web app sends them)
        self.reports: list[OODReport] = []
        if warn is None:
            from signvla.console import warn as _warn

            warn = _warn
        self._warn = warn

    def observe(self, features: np.ndarray) -> list[str]:
        """Add one frame's features; the new warnings (usually none)."""
        if self.stats is None:
            return []
        f = np.asarray(features)
        if np.abs(f).sum() > 0:
            self._buf.append(f)
        if len(self._buf) < self.every:
            return []
        rep = check_features(self.stats, model_view(self._recognizer, np.stack(self._buf)))
        self._buf = []
        self.reports.append(rep)
        new = []
        for flag, text in zip(rep.flagged, rep.warnings(), strict=False):
            key = f"{flag['hand']} {flag['group']}"
            if key not in self.warned:
                self.warned.add(key)
                new.append(text)
                self.messages.append(text)
                self._warn(f"live input: {text}")
        return new


__all__ = ["CAUSES", "OODMonitor", "GROUPS", "OODReport", "THRESHOLD", "check_clip", "check_features",
           "check_window", "summarize", "summary_warnings", "training_statistics"]
