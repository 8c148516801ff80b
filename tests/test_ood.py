"""The out-of-distribution guard (recognition.ood) against the embedded checkpoints' statistics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from signvla.data.synth.generate import generate_landmark_sample
from signvla.features import FEATURES_V1
from signvla.landmarks.sequence import LandmarkSequence
from signvla.recognition.ood import (
    OODMonitor,
    check_clip,
    check_features,
    summarize,
    summary_warnings,
    training_statistics,
)
from signvla.recognition.predict import load_recognizer


@pytest.fixture(scope="module")
def rec():
    return load_recognizer("alphabet")


def test_training_like_input_passes(rec):
    for g in ("A", "B", "S"):
        r = check_clip(rec, FEATURES_V1.compute(generate_landmark_sample(g, 103)))
        assert r.ok and r.statistics == "training" and not r.warnings(), r.scores
        assert max(r.scores.values()) < 2.0


def test_z_offset_is_named_with_its_cause(rec):
    s = generate_landmark_sample("A", 103)
    lm = s.landmarks.copy()
    lm[..., 2] += 300.0  # a .pose file's z, not run through the seam
    r = check_clip(rec, FEATURES_V1.compute(LandmarkSequence(lm, s.present)))
    assert not r.ok
    groups = {(f["hand"], f["group"]) for f in r.flagged}
    assert ("right", "ABS-z") in groups
    (w,) = [w for w in r.warnings() if "ABS-z" in w]
    assert "right hand ABS-z features are" in w and "not relative to the wrist" in w
    d = r.to_dict()
    assert d["ok"] is False and d["statistics"] == "training" and d["warnings"]
    summ = summarize([r, check_clip(rec, FEATURES_V1.compute(s))])
    assert summ["flagged_clips"] == 1 and "right ABS-z" in summ["groups"]
    assert summary_warnings(summ)[0].startswith("1/2 clips: right ABS-z")


def test_a_hand_near_the_camera_is_named_as_such_not_as_a_conversion_problem(rec):
    """Real close-up photos of letters (the hand 2.6x larger than in training) were told their z
    was not converted; their wrist is at z = 0, so the size is the cause. (The synthetic hand's z
    is flatter than a real one's: it takes 5x, not 2.6x, to be flagged.)"""
    s = generate_landmark_sample("B", 104)
    lm = s.landmarks.copy()
    wrist = lm[:, :, :1, :]
    big = lm.copy()
    big[..., :2] = wrist[..., :2] + 5.0 * (lm[..., :2] - wrist[..., :2])
    big[..., 2] = 5.0 * lm[..., 2]  # MediaPipe's z grows with the hand's size in the image
    r = check_clip(rec, FEATURES_V1.compute(LandmarkSequence(big, s.present)))
    (f,) = [f for f in r.flagged if f["hand"] == "right" and f["group"] == "ABS-z"]
    assert f["kind"] == "near" and 4.0 < f["hand_size_ratio"] < 7.0, f
    assert "larger in the image" in f["cause"] and "not a conversion problem" in f["cause"]
    far = lm.copy()  # the same hand, moved off the wrist: a z offset is still a conversion
    far[..., 2] += 300.0
    r2 = check_clip(rec, FEATURES_V1.compute(LandmarkSequence(far, s.present)))
    (f2,) = [f for f in r2.flagged if f["hand"] == "right" and f["group"] == "ABS-z"]
    assert f2["kind"] == "convention" and "not relative to the wrist" in f2["cause"]
    summ = summarize([r, r, r2])
    assert "larger in the image" in summ["groups"]["right ABS-z"]["cause"]  # the commonest


def test_pixel_coordinates_flag_positions(rec):
    s = generate_landmark_sample("B", 104)
    lm = s.landmarks * np.array([640.0, 480.0, 1.0], np.float32)
    r = check_clip(rec, FEATURES_V1.compute(LandmarkSequence(lm, s.present)))
    assert ("right", "ABS-xy") in {(f["hand"], f["group"]) for f in r.flagged}


def test_no_statistics_means_no_verdict():
    from signvla.recognition.models import ModelConfig, build_model

    model = build_model(ModelConfig(num_classes=3))
    assert training_statistics(model) is None
    r = check_features(training_statistics(model), np.ones((4, 544), np.float32) * 1e3)
    assert r.statistics == "none" and r.warnings() == [] and r.to_dict()["statistics"] == "none"


def test_monitor_warns_once_per_group(rec):
    s = generate_landmark_sample("A", 105)
    lm = s.landmarks.copy()
    lm[..., 2] += 300.0
    feats = FEATURES_V1.compute(LandmarkSequence(lm, s.present))
    said = []
    mon = OODMonitor(rec, every=8, warn=said.append)
    for _ in range(3):
        for f in feats:
            mon.observe(f)
    keys = [w.split(" features")[0] for w in said]
    assert "live input: right hand ABS-z" in keys
    assert len(keys) == len(set(keys))  # each (hand, group) once, though seen three times


def test_recognize_reports_ood_in_json(tmp_path, capsys):
    from signvla.cli import main

    rng = np.random.default_rng(0)
    t = 20
    lm = rng.random((t, 2, 21, 3)).astype(np.float32) * 0.3 + 0.3  # no hand looks like this
    lm[..., 2] -= lm[:, :, :1, 2]
    LandmarkSequence(lm, np.ones((t, 2), bool)).save(tmp_path / "noise.npz")
    assert main(["recognize", str(tmp_path / "noise.npz"), "--checkpoint", "alphabet",
                 "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["ood"]["ok"] is False and out["ood"]["flagged"]
    assert "likely cause" in cap.err
