"""FeatureSpec v1: 544 floats per frame (272 per hand), the paper's feature layout made exact.

Per hand, at offset 0 (left hand) or 272 (right hand); see docs/features.md for every index:

==========  =====  ===========================================================================
range       size   content
==========  =====  ===========================================================================
[0, 63)     63     ABS: image coordinates x, y, z of the 21 landmarks (landmark j at 3j..3j+2)
[63, 126)   63     REL: (p_j - p_wrist) / s, s = |p_middle_mcp - p_wrist|, aspect-corrected
[126, 186)  60     DIR: unit direction of the 20 bones (parent -> child), bone k ends at k+1
[186, 209)  23     SHAPE: 10 fingertip-pair distances / s, palm normal (3), 5 finger curls,
                   5 fingertip-to-wrist distances / s
[209, 272)  63     VEL: ABS(t) - ABS(t-1); zero on the first frame and when the hand was absent
==========  =====  ===========================================================================

An absent hand is 272 zeros. Geometric parts (REL, DIR, SHAPE) are computed in an isotropic frame
(x and z multiplied by the image aspect width/height) and divided by the hand's own size, so
hand size and position in the frame do not dominate; ABS and VEL keep where and how fast the
hand moves, which signs such as UP/DOWN/LEFT/RIGHT need.

A spec is versioned and named (:attr:`FeatureSpec.id`); checkpoints store the id and refuse a
mismatched spec. :class:`FeatureStream` computes the same features frame by frame for live use,
bit-for-bit equal to :meth:`FeatureSpec.compute` on the whole clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from signvla.errors import InputError
from signvla.landmarks.sequence import HAND_BONES, NUM_HAND_LANDMARKS, LandmarkSequence

_PARENTS = np.array([p for p, _ in HAND_BONES])
_CHILDREN = np.array([c for _, c in HAND_BONES])
TIPS = (4, 8, 12, 16, 20)
TIP_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (a, b) for i, a in enumerate(TIPS) for b in TIPS[i + 1:]
)
# (first bone, last bone) of each finger for the curl: thumb CMC->MCP vs IP->TIP, etc.
CURL_BONES: tuple[tuple[tuple[int, int], tuple[int, int]], ...] = (
    ((1, 2), (3, 4)), ((5, 6), (7, 8)), ((9, 10), (11, 12)), ((13, 14), (15, 16)),
    ((17, 18), (19, 20)),
)
WRIST, INDEX_MCP, MIDDLE_MCP, PINKY_MCP = 0, 5, 9, 17
_EPS = 1e-6

ABS = slice(0, 63)
REL = slice(63, 126)
DIR = slice(126, 186)
SHAPE = slice(186, 209)
TIP_DIST = slice(186, 196)
PALM_NORMAL = slice(196, 199)
CURL = slice(199, 204)
TIP_WRIST = slice(204, 209)
VEL = slice(209, 272)
PER_HAND = 272


def hand_slice(hand: int, part: slice) -> slice:
    """Index range of ``part`` (e.g. :data:`REL`) for hand 0 (left) or 1 (right)."""
    off = hand * PER_HAND
    return slice(part.start + off, part.stop + off)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > _EPS, v / np.maximum(n, _EPS), 0.0)


def _static_hand(p: np.ndarray, aspect: float) -> np.ndarray:
    """Position-free features (REL, DIR, SHAPE) for hands ``p`` of shape (N, 21, 3)."""
    q = p.astype(np.float64).copy()
    q[..., 0] *= aspect
    q[..., 2] *= aspect
    wrist = q[:, WRIST:WRIST + 1]
    s = np.linalg.norm(q[:, MIDDLE_MCP] - q[:, WRIST], axis=-1)[:, None, None]
    ok = s > _EPS
    inv = np.where(ok, 1.0 / np.maximum(s, _EPS), 0.0)
    rel = (q - wrist) * inv
    bones = _unit(q[:, _CHILDREN] - q[:, _PARENTS])
    a = np.array([i for i, _ in TIP_PAIRS])
    b = np.array([j for _, j in TIP_PAIRS])
    tip_d = np.linalg.norm(rel[:, a] - rel[:, b], axis=-1)
    normal = _unit(np.cross(q[:, INDEX_MCP] - q[:, WRIST], q[:, PINKY_MCP] - q[:, WRIST]))
    first = _unit(q[:, [f[0][1] for f in CURL_BONES]] - q[:, [f[0][0] for f in CURL_BONES]])
    last = _unit(q[:, [f[1][1] for f in CURL_BONES]] - q[:, [f[1][0] for f in CURL_BONES]])
    curl = (1.0 - np.sum(first * last, axis=-1)) / 2.0
    tip_w = np.linalg.norm(rel[:, list(TIPS)], axis=-1)
    n = p.shape[0]
    out = np.concatenate([rel.reshape(n, -1), bones.reshape(n, -1), tip_d, normal, curl, tip_w],
                         axis=1)
    return np.where(ok[:, :, 0], out, 0.0)


@dataclass(frozen=True)
class FeatureSpec:
    """A named, versioned per-frame feature layout."""

    name: str = "signvla-hands"  # family name; changes only with a new kind of feature
    version: int = 1  # bumped whenever any index's meaning changes
    dim: int = 544  # floats per frame

    def __post_init__(self) -> None:
        if (self.name, self.version) not in _IMPLEMENTED:
            raise ValueError(f"no feature spec {self.name}-v{self.version}; "
                             f"available: {', '.join(f'{n}-v{v}' for n, v in _IMPLEMENTED)}")
        if self.dim != 2 * PER_HAND:
            raise ValueError(f"spec {self.id} has {2 * PER_HAND} dims, not {self.dim}")

    @property
    def id(self) -> str:
        return f"{self.name}-v{self.version}"

    def compute(self, landmarks: np.ndarray | LandmarkSequence, present: np.ndarray | None = None,
                aspect: float = 1.0) -> np.ndarray:
        """Features (T, 544) float32 for a whole clip (T, 2, 21, 3) with presence (T, 2)."""
        if isinstance(landmarks, LandmarkSequence):
            seq = landmarks
            landmarks, present, aspect = seq.landmarks, seq.present, seq.aspect
        lm = np.asarray(landmarks, dtype=np.float64)
        if lm.ndim != 4 or lm.shape[1:] != (2, NUM_HAND_LANDMARKS, 3):
            raise InputError(f"landmarks must have shape (T, 2, 21, 3), got {lm.shape}")
        t = lm.shape[0]
        pres = (np.ones((t, 2), bool) if present is None else np.asarray(present).astype(bool))
        if pres.shape != (t, 2):
            raise InputError(f"present must have shape ({t}, 2), got {pres.shape}")
        if not np.isfinite(lm[pres]).all():
            raise InputError("landmarks of present hands contain NaN/inf")
        out = np.zeros((t, self.dim), np.float64)
        for h in range(2):
            o = h * PER_HAND
            m = pres[:, h]
            if not m.any():
                continue
            p = lm[:, h]
            out[m, o + ABS.start:o + ABS.stop] = p[m].reshape(-1, 63)
            out[m, o + REL.start:o + SHAPE.stop] = _static_hand(p[m], aspect)
            both = m.copy()
            both[0] = False
            both[1:] &= m[:-1]
            idx = np.nonzero(both)[0]
            out[idx, o + VEL.start:o + VEL.stop] = (p[idx] - p[idx - 1]).reshape(-1, 63)
        return out.astype(np.float32)

    def mirror(self, features: np.ndarray) -> np.ndarray:
        """The features of the mirrored clip, from the features alone.

        Equal (to float32 rounding) to ``compute(seq.mirrored())``: the hands swap slots, x
        becomes 1 - x, so ABS x -> 1 - x and REL, DIR and VEL x change sign; distances, curls
        and fingertip-wrist distances stay; the palm normal, a cross product of two mirrored
        vectors, becomes (n_x, -n_y, -n_z). Training uses it to mirror windows that were cut
        from streams (no landmarks at hand): a left-handed signer is a mirrored right-handed one.
        """
        f = np.asarray(features, np.float32)
        if f.ndim < 1 or f.shape[-1] != self.dim:
            raise InputError(f"features must have {self.dim} values per frame, got shape {f.shape}")
        out = np.concatenate([f[..., PER_HAND:], f[..., :PER_HAND]], axis=-1).copy()
        for h in range(2):
            o = h * PER_HAND
            present = np.abs(out[..., o:o + PER_HAND]).sum(axis=-1) > 0
            ax = np.arange(o + ABS.start, o + ABS.stop, 3)
            out[..., ax] = np.where(present[..., None], 1.0 - out[..., ax], 0.0)
            for part in (REL, DIR, VEL):
                out[..., np.arange(o + part.start, o + part.stop, 3)] *= -1.0
            out[..., o + PALM_NORMAL.start + 1:o + PALM_NORMAL.stop] *= -1.0
        return out + 0.0  # no negative zeros

    def stream(self, aspect: float = 1.0) -> FeatureStream:
        return FeatureStream(self, aspect)

    def to_dict(self) -> dict:
        return {"name": self.name, "version": self.version, "dim": self.dim, "id": self.id}

    def check_compatible(self, other: dict | FeatureSpec | str) -> None:
        """Raise a clear error when ``other`` (e.g. a checkpoint's spec) is not this spec."""
        oid = (other if isinstance(other, str) else
               other.id if isinstance(other, FeatureSpec) else
               f"{other.get('name')}-v{other.get('version')}")
        odim = None if isinstance(other, str) else (
            other.dim if isinstance(other, FeatureSpec) else other.get("dim"))
        if oid != self.id or (odim is not None and odim != self.dim):
            raise InputError(
                f"feature spec mismatch: expected {self.id} ({self.dim} dims), got {oid}"
                f"{f' ({odim} dims)' if odim is not None else ''}. Re-extract features with the "
                f"matching spec or use a checkpoint trained on {self.id}.")


class FeatureStream:
    """Frame-by-frame features, equal to :meth:`FeatureSpec.compute` over the same frames."""

    def __init__(self, spec: FeatureSpec, aspect: float = 1.0) -> None:
        self.spec = spec
        self.aspect = float(aspect)
        self.reset()

    def reset(self) -> None:
        self._prev: np.ndarray | None = None
        self._prev_present = np.zeros(2, bool)

    def push(self, landmarks: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Features (544,) of one frame (2, 21, 3) with presence (2,)."""
        lm = np.asarray(landmarks, np.float64)[None]
        pres = np.asarray(present, bool).reshape(1, 2)
        if self._prev is None:
            feats = self.spec.compute(lm, pres, self.aspect)[0]
        else:
            two = self.spec.compute(np.concatenate([self._prev[None], lm]),
                                    np.concatenate([self._prev_present[None], pres]), self.aspect)
            feats = two[1]
        self._prev = np.where(pres[0][:, None, None], lm[0], 0.0)
        self._prev_present = pres[0].copy()
        return feats


_IMPLEMENTED = {("signvla-hands", 1)}
FEATURES_V1 = FeatureSpec()
SPECS: dict[str, FeatureSpec] = {"v1": FEATURES_V1, FEATURES_V1.id: FEATURES_V1}


def get_feature_spec(name: str = "v1") -> FeatureSpec:
    """Look a spec up by short or full name; a bad name lists the choices."""
    try:
        return SPECS[name]
    except KeyError:
        raise KeyError(f"unknown feature spec {name!r}; choose one of: {', '.join(SPECS)}") from None
