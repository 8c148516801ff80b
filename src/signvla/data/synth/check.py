"""Does the real MediaPipe see the rendered signer? The render check.

For each rendered clip, MediaPipe Hands (``mp.solutions.hands``, video mode, as the extractor
runs it) processes every frame. Detected hands are matched to ground-truth hands by position
(the Hungarian-free greedy match on mean 2-D landmark distance is enough for two hands), so
MediaPipe's mirrored handedness labels do not matter here.

Definitions (also in docs/synthetic.md):

* a ground-truth hand is *in view* when at least 80% of its 21 joints project inside the image;
* *detected* when a MediaPipe hand is matched to it (mean landmark distance below one hand size);
* *hand size* = the diagonal of the ground-truth 2-D landmark bounding box, in pixels;
* *error* = mean over the 21 landmarks of the 2-D pixel distance, divided by the hand size.
  (The error relative to the wrist-to-middle-MCP length is reported too.)

Targets (issue 3): detection >= 80% of in-view hand-frames, mean error <= 10% of hand size.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from signvla._optional import require
from signvla.landmarks.sequence import LandmarkSequence

DETECTION_TARGET = 0.80
ERROR_TARGET = 0.10
IN_VIEW_FRACTION = 0.8


@dataclass
class ClipCheck:
    """Per-hand-frame results of one clip."""

    gloss: str  # the clip's gloss
    signer: str  # signer id
    handshapes: tuple[str, ...]  # handshapes the sign uses
    in_view: int  # ground-truth hand-frames in view
    detected: int  # of those, matched to a MediaPipe detection
    errors: list[float]  # error / bbox diagonal of each matched hand-frame
    errors_palm: list[float]  # error / wrist-to-middle-MCP length of each matched hand-frame
    false_positives: int  # MediaPipe hands matched to no ground-truth hand
    in_view_core: int = 0  # in-view hand-frames inside the sign itself (not the transitions)
    detected_core: int = 0  # of those, detected
    in_view_dom: int = 0  # in-view hand-frames of the dominant (signing) hand
    detected_dom: int = 0  # of those, detected


class MediaPipeHands:
    """The real MediaPipe Hands in video mode (tracking between frames, as live use runs it)."""

    def __init__(self, model_complexity: int = 1, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5) -> None:
        mp = require("mediapipe", purpose="checking that MediaPipe detects the rendered signer")
        self._hands = mp.solutions.hands.Hands(
            static_image_mode=False, max_num_hands=2, model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence)

    def __call__(self, frame: np.ndarray) -> list[np.ndarray]:
        """Detected hands as (21, 2) pixel coordinates."""
        h, w = frame.shape[:2]
        res = self._hands.process(np.ascontiguousarray(frame))
        out = []
        for lms in res.multi_hand_landmarks or []:
            out.append(np.array([[p.x * w, p.y * h] for p in lms.landmark]))
        return out

    def close(self) -> None:
        self._hands.close()


def _in_view(px: np.ndarray, w: int, h: int) -> bool:
    ok = (px[:, 0] >= 0) & (px[:, 0] <= w) & (px[:, 1] >= 0) & (px[:, 1] <= h)
    return bool(ok.mean() >= IN_VIEW_FRACTION)


def check_clip(frames: np.ndarray, truth: LandmarkSequence, detector: MediaPipeHands,
               gloss: str, signer: str, handshapes: tuple[str, ...], stride: int = 1) -> ClipCheck:
    """Run MediaPipe over a clip and compare with the ground truth (every ``stride``-th frame is
    scored; all frames are processed so tracking behaves as in real use)."""
    h, w = frames.shape[1:3]
    res = ClipCheck(gloss, signer, handshapes, 0, 0, [], [], 0)
    core = np.zeros(len(frames), bool)
    for seg in truth.meta.get("segments", []):
        if seg.get("gloss") != "IDLE":
            core[seg["start"]:seg["end"]] = True
    dom = 0 if truth.meta.get("left_handed") else 1
    for i, frame in enumerate(frames):
        dets = detector(frame)
        if i % stride:
            continue
        gts, slots = [], []
        for k in range(2):
            if not truth.present[i, k]:
                continue
            px = truth.landmarks[i, k, :, :2] * np.array([w, h])
            if _in_view(px, w, h):
                gts.append(px)
                slots.append(k)
        res.in_view += len(gts)
        res.in_view_dom += sum(1 for k in slots if k == dom)
        res.in_view_core += len(gts) if core[i] else 0
        pairs = sorted(
            ((float(np.linalg.norm(g - d, axis=1).mean()), gi, di)
             for gi, g in enumerate(gts) for di, d in enumerate(dets)), key=lambda p: p[0])
        used_g, used_d = set(), set()
        for dist, gi, di in pairs:
            if gi in used_g or di in used_d:
                continue
            g = gts[gi]
            diag = float(np.linalg.norm(g.max(axis=0) - g.min(axis=0)))
            if dist > diag:  # too far to be this hand
                continue
            used_g.add(gi)
            used_d.add(di)
            res.detected += 1
            res.detected_core += 1 if core[i] else 0
            res.detected_dom += 1 if slots[gi] == dom else 0
            res.errors.append(dist / max(diag, 1e-6))
            res.errors_palm.append(dist / max(float(np.linalg.norm(g[9] - g[0])), 1e-6))
        res.false_positives += len(dets) - len(used_d)
    return res


def summarise(results: list[ClipCheck]) -> dict:
    """Overall, per-sign and per-handshape detection rate and mean error."""

    def agg(rs: list[ClipCheck]) -> dict:
        n = sum(r.in_view for r in rs)
        d = sum(r.detected for r in rs)
        e = [x for r in rs for x in r.errors]
        ep = [x for r in rs for x in r.errors_palm]
        nc = sum(r.in_view_core for r in rs)
        dc = sum(r.detected_core for r in rs)
        nd = sum(r.in_view_dom for r in rs)
        dd = sum(r.detected_dom for r in rs)
        return {"clips": len(rs), "hand_frames_in_view": n, "detected": d,
                "detection_rate": d / n if n else float("nan"),
                "detection_rate_in_sign": dc / nc if nc else float("nan"),
                "detection_rate_dominant": dd / nd if nd else float("nan"),
                "mean_error_bbox": float(np.mean(e)) if e else float("nan"),
                "median_error_bbox": float(np.median(e)) if e else float("nan"),
                "mean_error_palm": float(np.mean(ep)) if ep else float("nan"),
                "false_positives": sum(r.false_positives for r in rs)}

    by_sign: dict[str, list[ClipCheck]] = defaultdict(list)
    by_shape: dict[str, list[ClipCheck]] = defaultdict(list)
    by_signer: dict[str, list[ClipCheck]] = defaultdict(list)
    for r in results:
        by_sign[r.gloss].append(r)
        by_signer[r.signer].append(r)
        for s in r.handshapes:
            by_shape[s].append(r)
    overall = agg(results)
    overall["meets_targets"] = bool(overall["detection_rate"] >= DETECTION_TARGET
                                    and overall["mean_error_bbox"] <= ERROR_TARGET)
    return {"overall": overall, "targets": {"detection_rate": DETECTION_TARGET,
                                            "mean_error_bbox": ERROR_TARGET},
            "per_sign": {g: agg(v) for g, v in sorted(by_sign.items())},
            "per_handshape": {s: agg(v) for s, v in sorted(by_shape.items())},
            "per_signer": {s: agg(v) for s, v in sorted(by_signer.items())}}


def format_table(summary: dict) -> str:
    """A plain-text table of a :func:`summarise` result."""
    lines = []
    for title, key in (("per sign", "per_sign"), ("per handshape", "per_handshape"),
                       ("per signer", "per_signer")):
        lines.append(f"{title:<14} {'clips':>5} {'in view':>8} {'detected':>9} {'rate':>6} "
                     f"{'in sign':>7} {'dominant':>8} {'err/bbox':>9} {'err/palm':>9}")
        for name, a in summary.get(key, {}).items():
            lines.append(f"{name:<14} {a['clips']:>5} {a['hand_frames_in_view']:>8} "
                         f"{a['detected']:>9} {a['detection_rate']:>6.1%} "
                         f"{a['detection_rate_in_sign']:>7.1%} {a['detection_rate_dominant']:>8.1%} "
                         f"{a['mean_error_bbox']:>9.3f} {a['mean_error_palm']:>9.3f}")
        lines.append("")
    o = summary["overall"]
    lines.append(f"overall: {o['detected']}/{o['hand_frames_in_view']} in-view hand-frames detected "
                 f"({o['detection_rate']:.1%}, target >= {DETECTION_TARGET:.0%}; "
                 f"{o['detection_rate_in_sign']:.1%} within the signs, excluding transitions; "
                 f"{o['detection_rate_dominant']:.1%} for the dominant hand); mean error "
                 f"{o['mean_error_bbox']:.3f} of the hand's bbox diagonal (target <= {ERROR_TARGET}); "
                 f"{o['mean_error_palm']:.3f} of wrist-to-middle-MCP; "
                 f"{'MEETS' if o['meets_targets'] else 'MISSES'} the targets")
    return "\n".join(lines)


def check_render(glosses: list[str], signers: list, seed: int = 0, reps: int = 1,
                 stride: int = 1, progress=None, min_tracking_confidence: float = 0.5,
                 optics: bool | None = None) -> dict:
    """Render ``glosses`` x ``signers`` x ``reps`` and score MediaPipe on them (at MediaPipe's
    default thresholds unless told otherwise: the renderer's measure, not the pipeline's).
    ``optics`` renders through each signer's camera lens blur (see HandRenderer)."""
    from signvla.data.synth.generate import render_sign, resolve_signer
    from signvla.data.synth.lexicon import get_sign
    from signvla.data.synth.render import HandRenderer

    results: list[ClipCheck] = []
    jobs = [(s, g, r) for s in signers for g in glosses for r in range(reps)]
    it = progress(jobs) if progress else jobs
    renderers: dict[str, HandRenderer] = {}
    try:
        for s, g, r in it:
            signer = resolve_signer(s, seed)
            if signer.signer_id not in renderers:
                for old in renderers.values():
                    old.close()
                renderers = {signer.signer_id: HandRenderer(signer, optics=optics)}
            frames, truth = render_sign(g, signer, seed=seed, rep=r,
                                        renderer=renderers[signer.signer_id])
            det = MediaPipeHands(min_tracking_confidence=min_tracking_confidence)
            try:
                results.append(check_clip(frames, truth, det, g, signer.signer_id,
                                          get_sign(g).handshapes(), stride))
            finally:
                det.close()
    finally:
        for old in renderers.values():
            old.close()
    return summarise(results)
