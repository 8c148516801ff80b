"""Training-time augmentation of feature clips (FeatureSpec v1), all driven by one numpy Generator.

The paper uses Gaussian noise and temporal masking; SignVLA adds what helps signer-independent
recognition and streaming: mirroring (a left-handed signer looks like a mirrored right-handed
one; the mirrored clip's features are computed from mirrored landmarks, see
``LandmarkSequence.mirrored``, or, for windows cut from streams, mirrored in feature space by
:meth:`signvla.features.FeatureSpec.mirror`), random crops (a live 32-frame window often holds only part of a
sign), time warping (signers differ in speed), and scaling/shifting of the absolute positions
(signers differ in size and in where they stand). Geometric features (REL, DIR, SHAPE) are
scale- and translation-free by construction, so scaling only touches ABS and VEL.

Glosses whose meaning is lateral (LEFT, RIGHT) are never mirrored: a mirrored LEFT is RIGHT.
Optional slot swaps and per-frame hand drops imitate what MediaPipe gets wrong on real (and
rendered) video: the handedness label flips, and a hand is missed for some frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from signvla.features import ABS, FEATURES_V1, PER_HAND, VEL
from signvla.recognition.sequence import to_window

# Glosses a mirror would turn into another gloss.
NO_MIRROR = ("LEFT", "RIGHT")


@dataclass(frozen=True)
class AugmentConfig:
    """Probabilities and ranges of each augmentation (0 turns one off)."""

    noise_std: float = 0.05  # Gaussian noise, in units of each feature's training std
    temporal_mask_p: float = 0.5  # probability of zeroing one span of frames
    temporal_mask_max: float = 0.2  # longest masked span, as a fraction of the valid frames
    mirror_p: float = 0.5  # probability of using the mirrored clip (never for NO_MIRROR glosses)
    crop_p: float = 0.3  # probability of a random contiguous crop
    crop_min: float = 0.6  # shortest crop, as a fraction of the clip
    crop_keep: float = 0.7  # a crop keeps at least this fraction of the sign's core, when known
    warp_p: float = 0.5  # probability of a speed change
    warp_max: float = 1.3  # speed factor drawn log-uniformly in [1/warp_max, warp_max]
    scale_max: float = 0.15  # ABS/VEL scaled by a factor in [1 - s, 1 + s] about the image centre
    shift_max: float = 0.05  # ABS x, y shifted by up to this (image fraction)
    swap_p: float = 0.0  # probability of swapping the hand slots (a handedness mistake, no mirror)
    hand_drop_p: float = 0.0  # probability that a clip loses one hand in random frames
    hand_drop_frac: float = 0.3  # fraction of frames a dropping clip loses the hand in

    def __post_init__(self) -> None:
        for name in ("temporal_mask_p", "mirror_p", "crop_p", "warp_p", "swap_p", "hand_drop_p",
                     "hand_drop_frac"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must be a probability, got {v}")
        for name in ("noise_std", "scale_max", "shift_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"AugmentConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.temporal_mask_max < 1.0:
            raise ValueError(f"AugmentConfig.temporal_mask_max must be in [0, 1), got "
                             f"{self.temporal_mask_max}")
        if not 0.0 < self.crop_min <= 1.0:
            raise ValueError(f"AugmentConfig.crop_min must be in (0, 1], got {self.crop_min}")
        if not 0.0 < self.crop_keep <= 1.0:
            raise ValueError(f"AugmentConfig.crop_keep must be in (0, 1], got {self.crop_keep}")
        if self.warp_max < 1.0:
            raise ValueError(f"AugmentConfig.warp_max must be >= 1, got {self.warp_max}")
        if self.scale_max >= 1.0:
            raise ValueError(f"AugmentConfig.scale_max must be < 1, got {self.scale_max}")

    def to_dict(self) -> dict:
        return asdict(self)


NO_AUGMENT = AugmentConfig(noise_std=0.0, temporal_mask_p=0.0, mirror_p=0.0, crop_p=0.0,
                           warp_p=0.0, scale_max=0.0, shift_max=0.0, swap_p=0.0, hand_drop_p=0.0)

_VEL_IDX = np.concatenate([np.arange(VEL.start, VEL.stop) + h * PER_HAND for h in range(2)])
_ABS_XY = np.concatenate([np.arange(ABS.start, ABS.stop).reshape(21, 3)[:, :2].ravel()
                          + h * PER_HAND for h in range(2)])
_ABS_Z = np.concatenate([np.arange(ABS.start + 2, ABS.stop, 3) + h * PER_HAND for h in range(2)])


def crop_range(n: int, cfg: AugmentConfig, rng: np.random.Generator,
               core: tuple[int, int] | None = None) -> tuple[int, int]:
    """``(start, stop)`` of a random crop of an ``n``-frame clip.

    With ``core`` (the frames where the sign itself happens, known for synthetic clips) the crop
    keeps at least ``crop_keep`` of it, so a crop of the resting hands before a sign is never
    labelled as the sign; that is how a live window that caught only part of a sign looks."""
    lo = max(1, int(np.ceil(cfg.crop_min * n)))
    length = int(rng.integers(lo, n + 1))
    if core is None:
        start = int(rng.integers(0, n - length + 1))
        return start, start + length
    c0, c1 = max(0, int(core[0])), min(n, int(core[1]))
    need = max(1, int(np.ceil(cfg.crop_keep * max(1, c1 - c0))))
    length = max(length, min(n, need))
    # start s such that overlap(s, s + length; c0, c1) >= need
    s_min = max(0, c0 + need - length)
    s_max = min(n - length, c1 - need)
    if s_max < s_min:
        s_min = s_max = max(0, min(n - length, c0))
    start = int(rng.integers(s_min, s_max + 1))
    return start, start + length


def augment_clip(feats: np.ndarray, mirrored: np.ndarray | None, gloss: str, cfg: AugmentConfig,
                 rng: np.random.Generator, t: int, std: np.ndarray,
                 core: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One augmented ``(window (t, D), mask (t,))`` from a clip's features ``(n, D)``.

    ``core``: optional (start, stop) frames of the sign inside the clip (see :func:`crop_range`)."""
    x = feats
    if mirrored is not None and gloss not in NO_MIRROR and rng.random() < cfg.mirror_p:
        x = mirrored
    elif (mirrored is None and cfg.mirror_p > 0 and gloss not in NO_MIRROR
          and rng.random() < cfg.mirror_p):
        # no mirrored landmarks (windows cut from streams): mirror the features themselves
        x = FEATURES_V1.mirror(feats)
    n = x.shape[0]
    if n > 2 and rng.random() < cfg.crop_p:
        start, stop = crop_range(n, cfg, rng, core)
        x = x[start:stop]
        n = stop - start
    if n > 1 and rng.random() < cfg.warp_p:
        f = float(np.exp(rng.uniform(-np.log(cfg.warp_max), np.log(cfg.warp_max))))
        m = max(2, int(round(n / f)))
        x = x[np.rint(np.linspace(0, n - 1, m)).astype(np.int64)]
    w, mask = to_window(x, t)
    w = w.copy()
    valid = int(mask.sum())
    if cfg.swap_p > 0 and rng.random() < cfg.swap_p:
        w = np.concatenate([w[:, PER_HAND:], w[:, :PER_HAND]], axis=1)
    if cfg.hand_drop_p > 0 and rng.random() < cfg.hand_drop_p:
        h = int(rng.integers(0, 2))
        drop = rng.random(t) < cfg.hand_drop_frac
        w[drop, h * PER_HAND:(h + 1) * PER_HAND] = 0.0
    blocks = w.reshape(t, 2, PER_HAND)
    present = np.abs(blocks).max(axis=2) > 0  # (t, 2)
    if cfg.scale_max > 0 or cfg.shift_max > 0:
        s = 1.0 + rng.uniform(-cfg.scale_max, cfg.scale_max)
        shift = rng.uniform(-cfg.shift_max, cfg.shift_max, size=2)
        # A camera nearer or farther: x, y scale about the image centre, z (wrist-relative,
        # at MediaPipe's image scale) about the wrist's 0. Until 2026-12-25 z too was scaled
        # about 0.5, which moved every wrist off z = 0 by up to 0.5 * scale_max (the training
        # data's wrist z has a std near 0.002): the shipped checkpoints were trained so.
        pres_xy = np.repeat(present, 42, axis=1)  # (t, 84) aligned with _ABS_XY
        xy = w[:, _ABS_XY]
        w[:, _ABS_XY] = np.where(pres_xy, 0.5 + s * (xy - 0.5), xy)
        w[:, _ABS_Z] *= s  # an absent hand's zeros stay zeros
        xy = w[:, _ABS_XY]
        sh = np.tile(shift, 42)[None, :]
        w[:, _ABS_XY] = np.where(pres_xy, xy + sh, xy)
        w[:, _VEL_IDX] *= s
    if cfg.noise_std > 0:
        noise = rng.standard_normal(w.shape).astype(np.float32) * (cfg.noise_std * std)[None, :]
        pres_full = np.repeat(present, PER_HAND, axis=1)
        w = np.where(pres_full, w + noise, w)
    if valid > 3 and cfg.temporal_mask_p > 0 and rng.random() < cfg.temporal_mask_p:
        span = int(rng.integers(1, max(2, int(cfg.temporal_mask_max * valid) + 1)))
        start = int(rng.integers(0, valid - span + 1))
        w[start:start + span] = 0.0
    w[~mask] = 0.0
    return w.astype(np.float32), mask


__all__ = ["NO_AUGMENT", "NO_MIRROR", "AugmentConfig", "augment_clip", "crop_range"]
