"""FeatureSpec v1, index by index, on hand-built landmarks whose features are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.features import (
    ABS,
    CURL,
    DIR,
    FEATURES_V1,
    PALM_NORMAL,
    PER_HAND,
    REL,
    SHAPE,
    TIP_DIST,
    TIP_PAIRS,
    TIP_WRIST,
    TIPS,
    VEL,
    FeatureSpec,
    get_feature_spec,
    hand_slice,
)
from signvla.landmarks.sequence import HAND_BONES, LandmarkSequence

S = 0.1  # hand size |middle MCP - wrist| of the canonical hand
WRIST = np.array([0.5, 0.6, 0.0])


def flat_hand() -> np.ndarray:
    """An open, flat hand in the image plane: wrist at WRIST, fingers straight up (-y).

    Finger f (thumb..pinky) has its base at x offset (-2..2)*0.3*S, MCP at y -S, and joints
    every 0.4*S further up, so every bone of a finger points exactly (0, -1, 0) except the
    wrist->base bones."""
    p = np.zeros((21, 3))
    p[0] = WRIST
    for f in range(5):
        base = 1 + 4 * f
        x = (f - 2) * 0.3 * S
        for k in range(4):
            p[base + k] = WRIST + [x, -S - 0.4 * S * k, 0.0]
    p[9] = WRIST + [0.0, -S, 0.0]  # middle MCP exactly S above the wrist
    return p


def clip(*frames_left, right=None, present=None):
    lm = np.zeros((len(frames_left), 2, 21, 3))
    for t, f in enumerate(frames_left):
        if f is not None:
            lm[t, 0] = f
    if right is not None:
        for t, f in enumerate(right):
            if f is not None:
                lm[t, 1] = f
    if present is None:
        present = np.zeros((len(frames_left), 2), bool)
        present[:, 0] = [f is not None for f in frames_left]
        if right is not None:
            present[:, 1] = [f is not None for f in right]
    return lm, np.asarray(present)


def test_layout_covers_544_without_gaps():
    parts = [ABS, REL, DIR, SHAPE, VEL]
    assert [p.start for p in parts] == [0, 63, 126, 186, 209]
    assert all(a.stop == b.start for a, b in zip(parts[:-1], parts[1:], strict=True))
    assert VEL.stop == PER_HAND == 272 and FEATURES_V1.dim == 544
    assert (TIP_DIST.start, PALM_NORMAL.start, CURL.start, TIP_WRIST.start, TIP_WRIST.stop) == \
        (186, 196, 199, 204, 209)
    assert hand_slice(1, REL) == slice(335, 398) and hand_slice(0, VEL) == slice(209, 272)
    assert len(TIP_PAIRS) == 10 and len(HAND_BONES) == 20


def test_known_values_index_by_index():
    p = flat_hand()
    lm, pres = clip(p)
    f = FEATURES_V1.compute(lm, pres)[0]
    assert f.shape == (544,) and f.dtype == np.float32
    # ABS: the raw coordinates, landmark j at 3j..3j+2
    np.testing.assert_allclose(f[ABS], p.ravel(), atol=1e-7)
    # REL: wrist-relative / hand size; the wrist is 0 and the middle MCP exactly (0, -1, 0)
    rel = f[REL].reshape(21, 3)
    np.testing.assert_allclose(rel[0], 0.0, atol=1e-7)
    np.testing.assert_allclose(rel[9], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(rel, (p - p[0]) / S, atol=1e-5)
    # DIR: unit bone vectors; finger bones (not the wrist->MCP ones) point straight up
    d = f[DIR].reshape(20, 3)
    for k, (a, _b) in enumerate(HAND_BONES):
        if a != 0:
            np.testing.assert_allclose(d[k], [0, -1, 0], atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(d[k]), 1.0, atol=1e-6)
    # SHAPE: fingertip-pair distances / S; tip f is at x (f-2)*0.3*S, all at the same height
    tips_x = [(f_ - 2) * 0.3 for f_ in range(5)]
    want = [abs(tips_x[TIPS.index(a)] - tips_x[TIPS.index(b)]) for a, b in TIP_PAIRS]
    np.testing.assert_allclose(f[TIP_DIST], want, atol=1e-5)
    # palm normal: cross(index MCP - wrist, pinky MCP - wrist) of a hand in the z=0 plane is +-z
    np.testing.assert_allclose(np.abs(f[PALM_NORMAL]), [0, 0, 1], atol=1e-6)
    # straight fingers do not curl
    np.testing.assert_allclose(f[CURL], 0.0, atol=1e-6)
    # tip-to-wrist distance / S: tip at height S + 1.2 S, x offset (f-2)*0.3
    np.testing.assert_allclose(f[TIP_WRIST], [np.hypot(x, 2.2) for x in tips_x], atol=1e-5)
    # VEL on the first frame: zero
    assert not f[VEL].any()
    # the absent right hand is 272 zeros
    assert not f[PER_HAND:].any()


def test_curl_of_bent_and_folded_fingers():
    p = flat_hand()
    # index finger (5..8): bend the last bone 90 degrees (towards +z), curl = (1 - cos)/2 = 0.5
    p[8] = p[7] + [0, 0, 0.4 * S]
    # pinky (17..20): fold the last bone straight back down, curl = 1
    p[20] = p[19] + [0, 0.4 * S, 0]
    f = FEATURES_V1.compute(*clip(p))[0]
    np.testing.assert_allclose(f[CURL], [0.0, 0.5, 0.0, 0.0, 1.0], atol=1e-6)


def test_translation_changes_only_position_parts():
    p = flat_hand()
    q = p + [0.2, -0.1, 0.05]
    fp, fq = (FEATURES_V1.compute(*clip(h))[0] for h in (p, q))
    for part in (REL, DIR, SHAPE):
        np.testing.assert_allclose(fq[part], fp[part], atol=1e-5)
    np.testing.assert_allclose(fq[ABS] - fp[ABS], np.tile([0.2, -0.1, 0.05], 21), atol=1e-6)


def test_scaling_about_the_wrist_keeps_relative_parts():
    p = flat_hand()
    q = p[0] + 2.5 * (p - p[0])
    fp, fq = (FEATURES_V1.compute(*clip(h))[0] for h in (p, q))
    for part in (REL, DIR, SHAPE):
        np.testing.assert_allclose(fq[part], fp[part], atol=1e-5)
    assert not np.allclose(fq[ABS], fp[ABS])


def test_rotation_in_plane_keeps_distances_and_curls():
    p = flat_hand()
    a = np.deg2rad(30)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    q = p[0] + (p - p[0]) @ r.T
    fp, fq = (FEATURES_V1.compute(*clip(h))[0] for h in (p, q))
    for part in (TIP_DIST, CURL, TIP_WRIST):
        np.testing.assert_allclose(fq[part], fp[part], atol=1e-5)
    assert not np.allclose(fq[DIR], fp[DIR])  # directions do turn


def test_aspect_makes_geometry_isotropic():
    """MediaPipe's x is a fraction of the width: on a 2:1 image the same hand spans half the
    x range. With aspect=2 its geometric features equal the square-image hand's."""
    p = flat_hand()
    p[:, 0] = 0.5 + (p[:, 0] - 0.5) * 3.0  # make the hand wide enough that x matters
    squeezed = p.copy()
    squeezed[:, 0] = 0.5 + (p[:, 0] - 0.5) / 2.0
    squeezed[:, 2] = p[:, 2] / 2.0
    f1 = FEATURES_V1.compute(*clip(p), aspect=1.0)[0]
    f2 = FEATURES_V1.compute(*clip(squeezed), aspect=2.0)[0]
    for part in (REL, DIR, SHAPE):
        np.testing.assert_allclose(f2[part], f1[part], atol=1e-5)
    f3 = FEATURES_V1.compute(*clip(squeezed), aspect=1.0)[0]
    assert not np.allclose(f3[REL], f1[REL])


def test_velocity_still_moving_and_after_absence():
    p = flat_hand()
    step = np.array([0.01, 0.0, 0.0])
    lm, pres = clip(p, p, p + step, None, p, p)
    f = FEATURES_V1.compute(lm, pres)
    assert not f[1, VEL].any()  # a still hand has zero velocity
    np.testing.assert_allclose(f[2, VEL], np.tile(step, 21), atol=1e-6)
    assert not f[3].any()  # absent: all 544 zero
    assert not f[4, VEL].any()  # back after absence: no velocity from the zeros
    assert not f[5, VEL].any()


def test_two_hands_are_independent_blocks():
    p = flat_hand()
    q = p + [0.1, 0, 0]
    lm, pres = clip(p, right=[q])
    f = FEATURES_V1.compute(lm, pres)[0]
    only_left = FEATURES_V1.compute(*clip(p))[0]
    np.testing.assert_array_equal(f[:PER_HAND], only_left[:PER_HAND])
    np.testing.assert_allclose(f[hand_slice(1, ABS)], q.ravel(), atol=1e-6)
    np.testing.assert_allclose(f[hand_slice(1, REL)], f[REL], atol=1e-5)


def test_mirrored_sequence_features():
    """A mirrored clip swaps the hands, negates x of REL and DIR, keeps distances and curls,
    and turns the palm normal (n_x, n_y, n_z) into (n_x, -n_y, -n_z) (a reflection flips
    the handedness of the cross product)."""
    p = flat_hand()
    p[8] = p[7] + [0.02, 0.0, 0.03]  # make it asymmetric
    p[:, 2] += np.linspace(0, 0.02, 21)
    seq = LandmarkSequence(*clip(p), fps=30)
    m = seq.mirrored()
    f, g = FEATURES_V1.compute(seq)[0], FEATURES_V1.compute(m)[0]
    assert not g[:PER_HAND].any() and g[PER_HAND:].any()
    left, right = f[:PER_HAND], g[PER_HAND:]
    sx = np.tile([-1.0, 1.0, 1.0], 21)
    np.testing.assert_allclose(right[REL], left[REL] * sx, atol=1e-5)
    np.testing.assert_allclose(right[DIR], left[DIR] * sx[:60], atol=1e-5)
    np.testing.assert_allclose(right[ABS][0::3], 1.0 - left[ABS][0::3], atol=1e-6)
    for part in (TIP_DIST, CURL, TIP_WRIST):
        np.testing.assert_allclose(right[part], left[part], atol=1e-5)
    n = left[PALM_NORMAL]
    np.testing.assert_allclose(right[PALM_NORMAL], [n[0], -n[1], -n[2]], atol=1e-5)


@pytest.mark.parametrize("aspect_size", [(0, 0), (640, 480), (480, 640)])
def test_mirror_in_feature_space_equals_features_of_the_mirrored_clip(aspect_size):
    """FeatureSpec.mirror (training mirrors stream windows with it) gives the features of
    ``seq.mirrored()``, for any aspect, hands missing in some frames (VEL across gaps), and
    is its own inverse."""
    rng = np.random.default_rng(3)
    lm = rng.uniform(0.15, 0.85, (24, 2, 21, 3)).astype(np.float32)
    lm[..., 2] -= 0.5
    present = rng.random((24, 2)) > 0.3
    present[5] = False
    seq = LandmarkSequence(lm, present, image_size=aspect_size)
    f = FEATURES_V1.compute(seq)
    np.testing.assert_allclose(FEATURES_V1.mirror(f), FEATURES_V1.compute(seq.mirrored()),
                               atol=2e-5)
    np.testing.assert_allclose(FEATURES_V1.mirror(FEATURES_V1.mirror(f)), f, atol=1e-6)
    assert not FEATURES_V1.mirror(f)[5].any()  # no hand stays no hand
    with pytest.raises(InputError, match="544 values per frame"):
        FEATURES_V1.mirror(f[:, :100])


def test_streaming_equals_batch_bit_for_bit():
    rng = np.random.default_rng(3)
    t = 25
    lm = rng.random((t, 2, 21, 3))
    pres = rng.random((t, 2)) > 0.3
    pres[5:8, 0] = False
    batch = FEATURES_V1.compute(lm, pres, aspect=16 / 9)
    st = FEATURES_V1.stream(aspect=16 / 9)
    live = np.stack([st.push(lm[i], pres[i]) for i in range(t)])
    np.testing.assert_array_equal(live, batch)
    st.reset()
    first = FEATURES_V1.compute(lm[3:4], pres[3:4], aspect=16 / 9)[0]
    np.testing.assert_array_equal(st.push(lm[3], pres[3]), first)


def test_degenerate_hand_gives_zeros_not_nan():
    p = np.tile(WRIST, (21, 1))  # every landmark on the wrist: size 0
    f = FEATURES_V1.compute(*clip(p))[0]
    assert np.isfinite(f).all()
    assert not f[REL.start:SHAPE.stop].any()
    np.testing.assert_allclose(f[ABS], p.ravel(), atol=1e-7)


def test_bad_inputs_are_named():
    with pytest.raises(InputError, match=r"\(T, 2, 21, 3\)"):
        FEATURES_V1.compute(np.zeros((4, 21, 3)))
    with pytest.raises(InputError, match="present must have shape"):
        FEATURES_V1.compute(np.zeros((4, 2, 21, 3)), np.ones((3, 2), bool))
    lm = np.zeros((2, 2, 21, 3))
    lm[1, 0, 3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        FEATURES_V1.compute(lm, np.ones((2, 2), bool))
    # NaN in an absent hand is ignored (absent means "no data")
    pres = np.array([[True, True], [False, True]])
    assert np.isfinite(FEATURES_V1.compute(lm, pres)).all()


def test_spec_is_named_versioned_and_checked():
    assert FEATURES_V1.id == "signvla-hands-v1"
    assert get_feature_spec("v1") is FEATURES_V1 and get_feature_spec("signvla-hands-v1") is FEATURES_V1
    with pytest.raises(KeyError, match="choose one of"):
        get_feature_spec("v9")
    with pytest.raises(ValueError, match="available"):
        FeatureSpec(version=2)
    FEATURES_V1.check_compatible(FEATURES_V1.to_dict())
    with pytest.raises(InputError, match="feature spec mismatch"):
        FEATURES_V1.check_compatible({"name": "signvla-hands", "version": 2, "dim": 544})
    with pytest.raises(InputError, match="600 dims"):
        FEATURES_V1.check_compatible({"name": "signvla-hands", "version": 1, "dim": 600})
