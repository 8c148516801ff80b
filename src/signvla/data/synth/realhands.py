"""Real hand articulation on synthetic motion: the synthetic signer's fingers swapped for real ones.

Real public data holds real hands for only some classes (letters, YES, NO, IDLE, STOP, MILK),
so a model trained on synthetic signing plus real clips can learn "looks like a real camera"
as evidence for exactly those classes; real APPLE and BOOK, of which no licensed recording
exists, are then read as letters or YES (docs/training.md). This module gives every synthetic
class real hands: for each frame, the synthetic hand's articulation (its shape in its own palm
frame) is replaced by the nearest *real* articulation of a bank of real recordings, placed in
the synthetic hand's palm frame (same wrist, palm orientation and hand size). Where the sign
is, how it moves and which way the palm faces stay the synthetic signer's; the finger
geometry, proportions and MediaPipe's own errors become a real person's.

The palm frame (per hand and frame, in an isotropic image space: x scaled by the aspect,
z by the aspect as MediaPipe's z is in image widths): origin the wrist, u towards the middle
MCP, v the index-to-pinky MCP line made orthogonal to u, n = u x v; the scale |middle MCP -
wrist|. A left hand's articulation is the mirror image of a right hand's, which in the palm
frame is n -> -n, so one bank of right-hand-canonical shapes serves both hands.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from signvla.errors import InputError
from signvla.landmarks.sequence import LandmarkSequence

#: landmarks that span the palm frame: wrist, index MCP, middle MCP, pinky MCP
_WRIST, _INDEX_MCP, _MIDDLE_MCP, _PINKY_MCP = 0, 5, 9, 17
#: a palm smaller than this (image heights) is degenerate (a collapsed or far-away hand)
_MIN_PALM = 1e-4


def palm_frames(lm: np.ndarray, present: np.ndarray, aspect: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(local (T, 2, 21, 3) right-hand-canonical shapes, R (T, 2, 3, 3) palm frames as columns,
    scale (T, 2), ok (T, 2)) of MediaPipe-convention landmarks ``lm`` (T, 2, 21, 3)."""
    iso = np.asarray(lm, np.float64) * np.array([aspect, 1.0, aspect])
    rel = iso - iso[:, :, _WRIST:_WRIST + 1]
    u = rel[:, :, _MIDDLE_MCP]
    scale = np.linalg.norm(u, axis=-1)
    ok = np.asarray(present, bool) & (scale > _MIN_PALM)
    safe = np.where(ok, scale, 1.0)
    u = u / safe[..., None]
    w = rel[:, :, _INDEX_MCP] - rel[:, :, _PINKY_MCP]
    v = w - np.sum(w * u, axis=-1, keepdims=True) * u
    vn = np.linalg.norm(v, axis=-1)
    ok &= vn > _MIN_PALM * 0.1
    v = v / np.where(vn > 0, vn, 1.0)[..., None]
    n = np.cross(u, v)
    rot = np.stack([u, v, n], axis=-1)  # columns u, v, n
    local = np.einsum("thkc,thcd->thkd", rel, rot) / safe[..., None, None]
    local[:, 0, :, 2] *= -1.0  # slot 0 is the LEFT hand: mirror it into a right hand
    local[~ok] = 0.0
    return local, rot, scale, ok


@dataclass(frozen=True)
class HandBank:
    """Right-hand-canonical real articulations and the recorder each came from."""

    shapes: np.ndarray  # (N, 21, 3) float32 palm-frame shapes (palm size 1)
    owner: np.ndarray  # (N,) int index into owners: the recorder each shape came from
    owners: tuple[str, ...]  # the recorder's name per owner index (a data set's folder name:
    #   the tutorial sets' participant ids name takes, not people)

    def __post_init__(self) -> None:
        if self.shapes.ndim != 3 or self.shapes.shape[1:] != (21, 3) or not len(self.shapes):
            raise InputError(f"a hand bank needs (N, 21, 3) shapes with N >= 1, got "
                             f"{self.shapes.shape}")
        if self.owner.shape != (len(self.shapes),):
            raise InputError("a hand bank needs one owner per shape")

    @classmethod
    def from_sequences(cls, seqs: Iterable[tuple[str, LandmarkSequence]],
                       max_per_owner: int | None = 20000, seed: int = 0,
                       source: str = "the sequences given") -> HandBank:
        """Every present hand of each (owner, sequence) pair; at most ``max_per_owner`` frames
        (a random subset) per owner, so one prolific recorder does not fill the bank.
        ``source`` names where they came from in the error when there is no hand at all."""
        per: dict[str, list[np.ndarray]] = {}
        for name, seq in seqs:
            local, _, _, ok = palm_frames(seq.landmarks, seq.present, seq.aspect)
            if ok.any():
                per.setdefault(name, []).append(local[ok].astype(np.float32))
        if not per:
            raise InputError(f"no hand in {source} to build a hand bank from")
        rng = np.random.default_rng(seed)
        shapes, owner = [], []
        for i, name in enumerate(sorted(per)):
            arr = np.concatenate(per[name])
            if max_per_owner is not None and len(arr) > max_per_owner:
                arr = arr[np.sort(rng.choice(len(arr), max_per_owner, replace=False))]
            shapes.append(arr)
            owner.append(np.full(len(arr), i, np.int32))
        return cls(np.concatenate(shapes), np.concatenate(owner), tuple(sorted(per)))

    @classmethod
    def from_datasets(cls, roots: Iterable[str | os.PathLike], split: str = "train",
                      max_per_owner: int | None = 20000, seed: int = 0) -> HandBank:
        """The hands of the ``split`` clips of converted data sets (a data set's other splits
        stay unseen, so its validation clips still validate)."""
        from signvla.data.dataset import SignDataset

        def items():
            for root in roots:
                ds = SignDataset.open(root)
                tag = os.path.basename(os.path.normpath(str(root)))
                for s in ds.split(split):
                    if s.landmarks:
                        yield tag, ds.load(s)

        roots = [str(r) for r in roots]
        return cls.from_sequences(items(), max_per_owner=max_per_owner, seed=seed,
                                  source=f"the {split} split of {', '.join(roots)} (are its "
                                         f"landmarks extracted? signvla extract)")

    def __len__(self) -> int:
        return len(self.shapes)

    def describe(self) -> str:
        """One line for a log: how many hands of which recorders."""
        return f"{len(self)} hands of {', '.join(self.owners)}"


def match_keys(local: np.ndarray) -> np.ndarray:
    """What a synthetic and a real articulation are matched on: the palm-plane (u, v) shape
    with v in palm widths (index MCP to pinky MCP), flattened.

    The full palm-frame shapes of the two differ systematically (measured on traduttore's
    letters: the synthetic palm is about 1.5 times as wide and its depth about 5 times as deep
    as MediaPipe reports for real hands), so matching on them pairs a synthetic letter with the
    same real letter 36 % of the time; on these keys 43 %, the rest mostly a letter of the same
    articulation in another orientation (G/L, H/U, K/P)."""
    width = np.maximum(local[..., 5, 1] - local[..., 17, 1], 1e-3)
    keys = local[..., :2].copy()
    keys[..., 1] /= width[..., None]
    return keys.reshape(*local.shape[:-2], -1)


def _nearest(query: np.ndarray, bank: np.ndarray, bank_sq: np.ndarray, k: int,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """For each query row, one of its ``k`` nearest bank rows (uniformly), and its distance."""
    d = bank_sq[None, :] - 2.0 * query @ bank.T + np.sum(query * query, axis=1)[:, None]
    k = min(k, bank.shape[0])
    part = np.argpartition(d, k - 1, axis=1)[:, :k]
    pick = part[np.arange(len(query)), rng.integers(0, k, len(query))]
    return pick, np.sqrt(np.maximum(d[np.arange(len(query)), pick], 0.0))


def _moving_mean(x: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``x`` (T, 2, 21, 3) over ``n`` frames, counting only the
    frames where ``w`` (T, 2) is true."""
    lo, hi = n // 2, n - 1 - n // 2
    xs = np.pad(x * w[..., None, None], [(lo, hi), (0, 0), (0, 0), (0, 0)])
    ws = np.pad(w.astype(np.float64), [(lo, hi), (0, 0)])
    t = len(x)
    num = sum(xs[i:i + t] for i in range(n))
    den = sum(ws[i:i + t] for i in range(n))
    return num / np.maximum(den, 1e-9)[..., None, None]


def transplant_hands(seq: LandmarkSequence, bank: HandBank, rng: np.random.Generator, *,
                     k: int = 5, smooth: int = 3, max_distance: float = np.inf,
                     one_owner: bool = True) -> tuple[LandmarkSequence, float]:
    """``seq`` with each present hand's articulation replaced by a nearby real one.

    ``k``: draw among the k nearest real shapes (variety); ``smooth``: a moving average of
    that many frames over the chosen shapes (one real frame per synthetic frame would jitter);
    ``max_distance``: a frame whose drawn real shape is further than this (in the units of
    :func:`match_keys`) keeps its synthetic hand; ``one_owner``: every hand of the clip from one
    recorder (a person has one hand geometry). Returns the new sequence and the fraction of
    present hands replaced."""
    lm = np.asarray(seq.landmarks, np.float64)
    aspect = seq.aspect
    local, rot, scale, ok = palm_frames(lm, seq.present, aspect)
    if not ok.any():
        return seq, 0.0
    shapes = bank.shapes
    if one_owner:
        o = int(rng.integers(0, len(bank.owners)))
        shapes = bank.shapes[bank.owner == o]
    flat = match_keys(shapes.astype(np.float64))
    q = match_keys(local[ok])
    pick, dist = _nearest(q, flat, np.sum(flat * flat, axis=1), k, rng)
    chosen = np.zeros_like(local)
    use = np.zeros(ok.shape, bool)
    chosen[ok] = shapes[pick].astype(np.float64)
    use[ok] = dist <= max_distance
    if smooth > 1:  # a centred moving average over each hand's replaced frames
        chosen = np.where(use[..., None, None], _moving_mean(chosen, use, smooth), 0.0)
    chosen[:, 0, :, 2] *= -1.0  # back to a left hand in slot 0
    placed = np.einsum("thkd,thcd->thkc", chosen, rot) * scale[..., None, None]
    iso_wrist = lm[:, :, _WRIST:_WRIST + 1] * np.array([aspect, 1.0, aspect])
    new = (placed + iso_wrist) / np.array([aspect, 1.0, aspect])
    out = np.where(use[..., None, None], new, lm).astype(np.float32)
    meta = {**seq.meta, "real_hands": {"replaced": round(float(use.sum() / ok.sum()), 4),
                                       "owner": bank.owners[o] if one_owner else "any"}}
    return (replace(seq, landmarks=out, extractor=f"{seq.extractor} + real hands", meta=meta),
            float(use.sum() / ok.sum()))
