"""Synthetic signer: kinematics, lexicons, variation, reproducibility, data sets, streams, I/O."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from signvla.data.dataset import SignDataset
from signvla.data.synth import (
    generate_landmark_sample,
    generate_performance,
    generate_stream,
    get_sign,
    idle_variants,
    load_lexicon,
    make_signer,
)
from signvla.data.synth.camera import Camera
from signvla.data.synth.handshapes import handshape, handshape_names
from signvla.data.synth.kinematics import (
    JOINT_LIMITS,
    HandGeometry,
    clip_angles,
    hand_points,
    hand_rotation,
    mirror_x,
    place_hand,
)
from signvla.data.synth.variation import NO_VARIATION, TrackingNoise, apply_tracking_noise, rng_for
from signvla.errors import InputError
from signvla.landmarks.sequence import HAND_BONES, LEFT, RIGHT
from signvla.vocab import ALPHABET, COMMAND_SIGNS, IDLE


def _bones(p: np.ndarray) -> np.ndarray:
    return np.array([np.linalg.norm(p[c] - p[a]) for a, c in HAND_BONES])


# ---- kinematics --------------------------------------------------------------------------
def test_bone_lengths_preserved_under_any_angles():
    rng = np.random.default_rng(0)
    geom = HandGeometry().scaled(1.1, rng.uniform(0.9, 1.1, (5, 3)), width=0.95)
    want = geom.bone_lengths()
    for _ in range(200):
        angles = rng.uniform(-200, 200, (5, 4))  # far outside the limits too
        pts = hand_points(angles, geom)
        np.testing.assert_allclose(_bones(pts), want, rtol=0, atol=1e-9)
        rot = hand_rotation(rng.normal(size=3), rng.normal(size=3))
        placed = place_hand(angles, rot, rng.normal(size=3), left=bool(rng.integers(2)), geom=geom)
        np.testing.assert_allclose(_bones(placed), want, rtol=0, atol=1e-9)


def test_joint_limits_are_respected():
    rng = np.random.default_rng(1)
    a = rng.uniform(-300, 300, (50, 5, 4))
    c = clip_angles(a)
    assert (c >= JOINT_LIMITS[..., 0]).all() and (c <= JOINT_LIMITS[..., 1]).all()
    # Out-of-range angles give exactly the pose of the clipped angles.
    np.testing.assert_allclose(hand_points(a[0]), hand_points(c[0]))
    for name in handshape_names():
        h = handshape(name)
        assert (h >= JOINT_LIMITS[..., 0]).all() and (h <= JOINT_LIMITS[..., 1]).all(), name


def test_hand_frame_conventions():
    flat = hand_points(handshape("open-B"))
    assert flat[9, 0] == pytest.approx(0.0) and flat[9, 1] > 0.08  # middle MCP on +y
    assert flat[5, 0] > 0 > flat[17, 0]  # right hand: index radial (+x), pinky ulnar
    fist = hand_points(handshape("S"))
    assert fist[6, 2] > 0.03 and fist[8, 2] > 0.005  # flexion moves fingers palmar (+z)
    assert np.linalg.norm(fist[12] - fist[0]) < np.linalg.norm(flat[12] - flat[0]) * 0.7
    rot = hand_rotation([0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_mirroring_left_hand_and_left_handed_signer():
    angles = handshape("L")
    rot = hand_rotation([0.2, 1, 0.3], [0.1, 0.2, 1])
    m = np.diag([-1.0, 1, 1])
    right = place_hand(angles, rot, np.array([-0.1, 0.0, 0.3]), left=False)
    # The mirror image of a right hand is a left hand with the mirrored pose.
    left = place_hand(angles, m @ rot @ m, np.array([0.1, 0.0, 0.3]), left=True)
    np.testing.assert_allclose(mirror_x(right), left, atol=1e-12)
    # A left-handed signer performs the mirror image, with the hand slots swapped.
    s = make_signer(3)
    rh = dataclasses.replace(s, left_handed=False)
    lh = dataclasses.replace(s, left_handed=True)
    pr = generate_performance("BOOK", rh, variation=NO_VARIATION)
    pl = generate_performance("BOOK", lh, variation=NO_VARIATION)
    np.testing.assert_allclose(pl.joints, mirror_x(pr.joints)[:, ::-1], atol=1e-9)
    assert rh.dominant_slot == RIGHT and lh.dominant_slot == LEFT
    # Directional signs keep their physical direction: LEFT moves to the signer's left (+x).
    for signer in (rh, lh):
        p = generate_performance("LEFT", signer, variation=NO_VARIATION)
        seg = p.segments[1]
        dom = p.joints[:, signer.dominant_slot, 0]
        assert dom[seg["end"] - 1, 0] - dom[seg["start"], 0] > 0.1


def test_camera_projection_matches_mediapipe_conventions():
    cam = Camera(pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0), fovy=60, width=640, height=480)
    hand = place_hand(handshape("5"), hand_rotation([0, 1, 0], [0, 0, 1]), np.zeros(3), left=False)
    lm = cam.image_landmarks(hand)
    assert lm[0, :2] == pytest.approx([0.5, 0.5])  # wrist at the optical centre
    assert lm[12, 1] < lm[0, 1]  # fingers up -> smaller y (image y points down)
    assert lm[5, 0] > lm[17, 0]  # signer's right hand palm-on: index on image right
    wl = cam.world_landmarks(hand)
    assert np.linalg.norm(wl[[0, 5, 9, 13, 17]].mean(axis=0)) < 1e-9
    np.testing.assert_allclose(_bones(wl), _bones(hand), atol=1e-9)  # metric, rigid


# ---- lexicons ----------------------------------------------------------------------------
def test_lexicons_cover_the_vocabularies():
    assert set(load_lexicon("commands")) == set(COMMAND_SIGNS)
    assert set(load_lexicon("alphabet")) == set(ALPHABET)
    assert {"rest", "lap", "fidget"} <= set(idle_variants())
    with pytest.raises(KeyError, match="choose a command sign"):
        get_sign("BANANA")
    with pytest.raises(KeyError, match="choose one of"):
        handshape("Q-shape")


@pytest.mark.parametrize("gloss", COMMAND_SIGNS + ALPHABET + (IDLE,))
def test_every_lexicon_entry_generates(gloss):
    signer = make_signer(1)
    seq = generate_landmark_sample(gloss, signer, seed=0, noise=None)
    assert seq.meta["synthetic"] is True and seq.meta["gloss"] == gloss
    assert seq.meta["signer"] == signer.signer_id and seq.meta["seed"] == 0
    assert 20 <= len(seq) <= 120
    assert np.isfinite(seq.landmarks).all()
    if gloss != IDLE:
        seg = [s for s in seq.meta["segments"] if s["gloss"] == gloss][0]
        core = seq.present[seg["start"]:seg["end"], signer.dominant_slot]
        assert core.mean() > 0.9, f"{gloss}: dominant hand out of view in the sign"
        assert 0.4 <= (seg["end"] - seg["start"]) / 30 <= 1.5


def test_signs_differ_from_each_other():
    """Different signs give different clean trajectories (parameters really differ)."""
    signer = make_signer(2)
    feats = {}
    for g in COMMAND_SIGNS:
        p = generate_performance(g, signer, variation=NO_VARIATION)
        seg = p.segments[1]
        j = p.joints[seg["start"]:seg["end"]]
        idx = np.linspace(0, len(j) - 1, 8).astype(int)
        feats[g] = j[idx].ravel()  # body frame: handshape, orientation, place and path
    names = list(feats)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert np.abs(feats[a] - feats[b]).max() > 0.01, f"{a} and {b} are identical"


def test_bad_lexicon_entries_are_named(tmp_path, monkeypatch):
    from signvla.data.synth import lexicon

    bad = {"APPLE": {"dom": {"keys": [{"t": 0, "at": "elbow", "shape": "X", "fingers": "up",
                                       "palm": "fwd"}]}}}
    (tmp_path / "commands.json").write_text(json.dumps(bad))
    (tmp_path / "handshapes.json").write_text((lexicon.LEXICON_DIR / "handshapes.json").read_text())
    monkeypatch.setattr(lexicon, "LEXICON_DIR", tmp_path)
    lexicon.load_lexicon.cache_clear()
    try:
        with pytest.raises(InputError, match="sign 'APPLE'.*unknown location 'elbow'"):
            lexicon.load_lexicon("commands")
    finally:
        lexicon.load_lexicon.cache_clear()


# ---- variation and reproducibility -------------------------------------------------------
def test_samples_are_reproducible_by_seed():
    a = generate_landmark_sample("CUP", 4, seed=7, rep=2)
    b = generate_landmark_sample("CUP", 4, seed=7, rep=2)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    np.testing.assert_array_equal(a.present, b.present)
    np.testing.assert_array_equal(a.world, b.world)
    c = generate_landmark_sample("CUP", 4, seed=7, rep=3)
    d = generate_landmark_sample("CUP", 4, seed=8, rep=2)
    assert a.landmarks.shape != c.landmarks.shape or not np.array_equal(a.landmarks, c.landmarks)
    assert a.landmarks.shape != d.landmarks.shape or not np.array_equal(a.landmarks, d.landmarks)


def test_signer_population_varies():
    signers = [make_signer(i, seed=0) for i in range(40)]
    assert len({s.signer_id for s in signers}) == 40
    assert 1 <= sum(s.left_handed for s in signers) <= 15
    scales = [s.hand.bone_lengths().sum() for s in signers]
    assert max(scales) / min(scales) > 1.15
    assert len({round(s.camera.pos[2], 3) for s in signers}) > 30
    assert len({s.skin for s in signers}) > 30
    np.testing.assert_array_equal(make_signer(5).hand.lengths, make_signer(5).hand.lengths)
    assert make_signer(5, seed=1).speed != make_signer(5, seed=0).speed


def test_tracking_noise_drops_and_swaps():
    t = 400
    lm = np.random.default_rng(0).uniform(0.3, 0.7, (t, 2, 21, 3))
    lm[:, 1] += 1.0  # make the slots distinguishable
    pr = np.ones((t, 2), bool)
    noise = TrackingNoise(miss_start=0.05, swap_start=0.02)
    out, p2, _, score = apply_tracking_noise(lm, pr, lm.copy(), noise, rng_for(1))
    assert 0.05 < 1 - p2.mean() < 0.6  # bursts of missed detections
    swapped = (out[:, 0, 0, 0] > 1.0) & p2[:, 0]
    assert swapped.any()  # some frames carry the other hand's landmarks
    assert (score[~p2] == 0).all() and (score[p2] > 0).all()
    small = np.abs(out[~swapped & p2[:, 0], 0] - lm[~swapped & p2[:, 0], 0])
    assert 0 < small[..., :2].mean() < 0.02
    with pytest.raises(InputError, match="miss_start"):
        TrackingNoise(miss_start=2.0)


def test_flat_z_preset_scales_each_clips_relative_z_and_keeps_the_rest():
    """mediapipe-flatz = mediapipe + one z factor per clip, drawn after every other draw: x, y,
    presence, swaps and scores equal the plain preset's for the same generator."""
    from signvla.data.synth.variation import NOISE_PRESETS

    t = 120
    lm = np.random.default_rng(1).uniform(0.3, 0.7, (t, 2, 21, 3))
    lm[..., 2] -= lm[..., :1, 2]  # wrist-relative z, as the ground truth has it
    pr = np.ones((t, 2), bool)
    plain = apply_tracking_noise(lm, pr, lm.copy(), NOISE_PRESETS["mediapipe"], rng_for(5))
    flat = apply_tracking_noise(lm, pr, lm.copy(), NOISE_PRESETS["mediapipe-flatz"], rng_for(5))
    np.testing.assert_array_equal(plain[0][..., :2], flat[0][..., :2])
    for a, b in zip(plain[1:], flat[1:], strict=True):
        np.testing.assert_array_equal(a, b)  # presence, world, scores

    def factors(seed: int) -> np.ndarray:
        a, b = (apply_tracking_noise(lm, pr, lm.copy(), NOISE_PRESETS[n], rng_for(seed))[0]
                for n in ("mediapipe", "mediapipe-flatz"))
        ra, rb = a[..., 1:, 2] - a[..., :1, 2], b[..., 1:, 2] - b[..., :1, 2]  # not the wrist
        return (rb / ra)[np.abs(ra) > 1e-3]

    k = factors(5)
    assert np.allclose(k, k[0], rtol=1e-3) and 0.2 <= k[0] <= 1.0  # one factor per clip
    ks = [float(np.median(factors(i))) for i in range(30)]
    assert min(ks) >= 0.2 - 1e-3 and max(ks) <= 1.0 + 1e-3 and max(ks) - min(ks) > 0.4
    with pytest.raises(InputError, match="z_scale"):
        TrackingNoise(z_scale=(0.0, 1.0))


# ---- data sets and streams ---------------------------------------------------------------
def test_dataset_is_signer_disjoint_and_resumes(tmp_path):
    from signvla.data.synth.dataset import SynthConfig, generate_dataset

    cfg = SynthConfig(vocab="commands+idle", signers=5, reps=1, seed=3)
    res = generate_dataset(tmp_path / "ds", cfg)
    assert res["samples"] == 5 * 34 and res["generated"] == 5 * 34
    ds = SignDataset.open(tmp_path / "ds")
    ds.check_signer_disjoint()
    assert all(ds.signers(sp) for sp in ("train", "val", "test"))
    assert set(ds.glosses()) == set(COMMAND_SIGNS) | {IDLE}
    seq = ds.load(ds.samples[0])
    assert seq.meta["synthetic"] is True and seq.meta["gloss"] == ds.samples[0].gloss
    # Resume: a lost file is regenerated identically; the others are kept.
    victim = tmp_path / "ds" / ds.samples[7].landmarks
    before = victim.read_bytes()
    victim.unlink()
    res2 = generate_dataset(tmp_path / "ds", cfg)
    assert res2["generated"] == 1 and res2["kept"] == 5 * 34 - 1
    np.testing.assert_array_equal(ds.load(ds.samples[7]).landmarks,
                                  np.load(__import__("io").BytesIO(before))["landmarks"])
    with pytest.raises(InputError, match="other settings"):
        generate_dataset(tmp_path / "ds", dataclasses.replace(cfg, seed=4))


def test_a_bad_size_writes_nothing_and_a_run_that_made_no_clip_does_not_block_the_next(tmp_path):
    from signvla.data.synth.dataset import SynthConfig, generate_dataset

    with pytest.raises(InputError, match="--size 0x0"):
        SynthConfig(signers=3, width=0, height=0)
    assert not (tmp_path / "ds").exists()
    # a run killed after writing its manifest and before its first clip: other settings may go on
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "synth.json").write_text(
        '{"config": {"vocab": "commands", "signers": 3, "seed": 9}, "complete": false}')
    res = generate_dataset(tmp_path / "ds", SynthConfig(signers=3, reps=1))
    assert res["generated"] == res["samples"] == 3 * 33


def test_lexicon_fingerprint_follows_the_files(tmp_path, monkeypatch):
    from signvla.data.synth import lexicon

    real = lexicon.lexicon_digest()
    for path in lexicon.LEXICON_DIR.glob("*.json"):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    monkeypatch.setattr(lexicon, "LEXICON_DIR", tmp_path)
    lexicon.lexicon_digest.cache_clear()
    try:
        assert lexicon.lexicon_digest() == real  # the content, not the place
        edited = tmp_path / "commands.json"
        edited.write_text(edited.read_text().replace('"duration": 0.9', '"duration": 0.95', 1))
        lexicon.lexicon_digest.cache_clear()
        assert lexicon.lexicon_digest() != real
    finally:
        lexicon.lexicon_digest.cache_clear()


def test_dataset_resume_refuses_another_lexicon(tmp_path, monkeypatch, capsys):
    from signvla.data.synth import lexicon
    from signvla.data.synth.dataset import SynthConfig, generate_dataset

    cfg = SynthConfig(vocab="commands", signers=3, reps=1, seed=1)
    out = tmp_path / "ds"
    generate_dataset(out, cfg)
    manifest = json.loads((out / "synth.json").read_text())
    assert manifest["lexicon"] == lexicon.lexicon_digest()
    # A lexicon edit between two runs: the kept samples would be of the old signs.
    monkeypatch.setattr(lexicon, "lexicon_digest", lambda: "sha256:edited")
    with pytest.raises(InputError, match=r"ds was made from another sign lexicon .*remove it"):
        generate_dataset(out, cfg)
    monkeypatch.undo()
    # A set from before fingerprints: used, with a warning that says what cannot be checked.
    del manifest["lexicon"]
    (out / "synth.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    res = generate_dataset(out, cfg)
    assert res["kept"] == res["samples"] and "records no lexicon fingerprint" in capsys.readouterr().err
    assert json.loads((out / "synth.json").read_text())["lexicon"] is None  # still unverified


def test_default_sizes_follow_the_paper():
    from signvla.data.dataset import assign_signer_splits
    from signvla.data.synth.dataset import DEFAULT_REPS, DEFAULT_SIGNERS

    split = assign_signer_splits([f"s{i}" for i in range(DEFAULT_SIGNERS)])
    n = {sp: list(split.values()).count(sp) * 33 * DEFAULT_REPS for sp in ("train", "val", "test")}
    assert abs(n["train"] - 921) <= 30 and abs(n["val"] - 224) <= 30 and abs(n["test"] - 288) <= 30


def test_stream_has_ground_truth_timings():
    st = generate_stream("PICK BUTTER PUT IN BASKET YES", signer=2, seed=0)
    signs = st.sign_segments()
    assert [s["gloss"] for s in signs] == ["PICK", "BUTTER", "PUT", "IN", "BASKET", "YES"]
    for a, b in zip(signs, signs[1:], strict=False):
        assert b["start"] - a["end"] >= 0.4 * 30  # an idle gap (plus transitions) between signs
    for s in signs:
        assert 0.4 <= s["end_s"] - s["start_s"] <= 1.5
    assert st.truth.meta["segments"] == st.segments and len(st.truth) > signs[-1]["end"]
    with pytest.raises(InputError, match="BANANA"):
        generate_stream("PICK BANANA")


def test_cli_stream_and_dataset(tmp_path, capsys):
    from signvla.cli import main

    assert main(["synth", "--out", str(tmp_path / "st"), "--stream", "UP DOWN", "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["synthetic"] and [s["gloss"] for s in doc["segments"] if s["gloss"] != IDLE] == ["UP", "DOWN"]
    saved = json.loads((tmp_path / "st" / "stream.json").read_text())
    assert saved["segments"] == doc["segments"]
    assert main(["synth", "--out", str(tmp_path / "ds"), "--signers", "3", "--vocab", "alphabet",
                 "--noise", "none", "-q"]) == 0
    assert len(SignDataset.open(tmp_path / "ds")) == 3 * 26
    assert main(["synth", "--out", str(tmp_path / "x"), "--signers", "2", "-q"]) == 1
    assert "at least 3" in capsys.readouterr().err


def test_a_resume_keeps_a_rendered_clip_only_when_it_is_whole(tmp_path):
    """A --video resume used to keep any file at the clip's name, a 1000-byte one included."""
    from signvla.data.synth.dataset import _video_ok
    from signvla.data.synth.streams import write_mp4

    frames = (np.random.default_rng(0).random((12, 64, 64, 3)) * 255).astype(np.uint8)
    write_mp4(frames, tmp_path / "clip.mp4", fps=30)
    assert _video_ok(tmp_path / "clip.mp4", 12)
    assert not _video_ok(tmp_path / "clip.mp4", 13)  # not the landmark file's clip
    (tmp_path / "cut.mp4").write_bytes((tmp_path / "clip.mp4").read_bytes()[:1000])
    assert not _video_ok(tmp_path / "cut.mp4", 12)
    assert not _video_ok(tmp_path / "missing.mp4", 12)
