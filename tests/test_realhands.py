"""Real hand articulation on synthetic motion (signvla.data.synth.realhands, synth --real-hands)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from signvla.data.dataset import Sample, SignDataset, write_splits
from signvla.data.synth import generate_landmark_sample
from signvla.data.synth.realhands import HandBank, match_keys, palm_frames, transplant_hands
from signvla.errors import InputError
from signvla.landmarks.sequence import LEFT, RIGHT


def _clip(gloss: str, signer: int, noise: str | None = None):
    return generate_landmark_sample(gloss, signer=signer, seed=0, noise=noise)


def _two_handed():
    seq = _clip("BOOK", 2)
    assert seq.present[:, LEFT].any() and seq.present[:, RIGHT].any()
    return seq


def test_palm_frames_are_orthonormal_and_put_the_palm_on_its_axes():
    seq = _two_handed()
    local, rot, scale, ok = palm_frames(seq.landmarks, seq.present, seq.aspect)
    r = rot[ok]
    np.testing.assert_allclose(np.einsum("nij,nik->njk", r, r), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-9)
    loc = local[ok]
    np.testing.assert_allclose(loc[:, 0], 0.0, atol=1e-9)  # the wrist is the origin
    np.testing.assert_allclose(loc[:, 9], np.broadcast_to([1.0, 0.0, 0.0], loc[:, 9].shape),
                               atol=1e-9)  # the middle MCP one palm length along u
    # the index-to-pinky MCP line lies in the palm plane (u, v)
    np.testing.assert_allclose(loc[:, 5, 2], loc[:, 17, 2], atol=1e-9)
    assert (loc[:, 5, 1] > loc[:, 17, 1]).all()
    assert (local[~ok] == 0).all() and (scale[ok] > 0).all()


def test_a_hand_and_its_mirror_image_have_one_canonical_shape():
    """Slot 0 (LEFT) is mirrored into a right hand, so one bank serves both hands."""
    seq = _two_handed()
    mir = seq.mirrored()
    a = palm_frames(seq.landmarks, seq.present, seq.aspect)[0]
    b = palm_frames(mir.landmarks, mir.present, mir.aspect)[0]
    ok = seq.present[:, RIGHT]
    np.testing.assert_allclose(a[ok, RIGHT], b[ok, LEFT], atol=1e-5)


def test_transplanting_a_clip_into_itself_changes_nothing():
    """Round trip: with the clip's own hands as the bank, the nearest shape of each frame is
    its own, placed back in its own palm frame."""
    seq = _two_handed()
    bank = HandBank.from_sequences([("self", seq)])
    new, frac = transplant_hands(seq, bank, np.random.default_rng(0), k=1, smooth=1)
    assert frac == 1.0
    np.testing.assert_allclose(new.landmarks, seq.landmarks, atol=2e-5)
    np.testing.assert_array_equal(new.present, seq.present)
    assert new.meta["real_hands"] == {"replaced": 1.0, "owner": "self"}


def test_transplant_keeps_where_the_hand_is_and_how_it_faces():
    """The real articulation takes the synthetic hand's wrist, palm frame and size: location,
    movement and orientation stay the synthetic signer's, the fingers become the bank's."""
    seq = _two_handed()
    donor = _clip("V", 7)  # another signer, another handshape
    bank = HandBank.from_sequences([("donor", donor)])
    new, _ = transplant_hands(seq, bank, np.random.default_rng(1), k=3, smooth=3)
    _, r0, s0, ok = palm_frames(seq.landmarks, seq.present, seq.aspect)
    loc1, r1, s1, ok1 = palm_frames(new.landmarks, new.present, new.aspect)
    np.testing.assert_array_equal(ok, ok1)
    np.testing.assert_allclose(new.landmarks[:, :, 0], seq.landmarks[:, :, 0], atol=1e-6)
    np.testing.assert_allclose(r1[ok], r0[ok], atol=1e-4)
    np.testing.assert_allclose(s1[ok], s0[ok], rtol=1e-4)
    # the fingers now come from the donor: each new shape is near a donor shape
    keys = match_keys(bank.shapes.astype(np.float64))
    q = match_keys(loc1[ok])
    near = np.sqrt(((q[:, None] - keys[None]) ** 2).sum(-1)).min(1)
    before = match_keys(palm_frames(seq.landmarks, seq.present, seq.aspect)[0][ok])
    far = np.sqrt(((before[:, None] - keys[None]) ** 2).sum(-1)).min(1)
    assert np.median(near) < 0.5 * np.median(far)
    assert (new.landmarks[~new.present] == 0).all()  # absent hands stay absent


def test_one_owner_draws_every_frame_from_one_recorder():
    seq = _two_handed()
    bank = HandBank.from_sequences([("a", _clip("V", 7)), ("b", _clip("Y", 8))])
    assert bank.owners == ("a", "b")
    for s in range(4):
        new, _ = transplant_hands(seq, bank, np.random.default_rng(s), k=1, smooth=1)
        own = new.meta["real_hands"]["owner"]
        shapes = bank.shapes[bank.owner == bank.owners.index(own)]
        loc = palm_frames(new.landmarks, new.present, new.aspect)[0][new.present]
        d = np.abs(loc[:, None] - shapes[None]).max(axis=(-1, -2)).min(1)
        assert d.max() < 1e-4


def test_bank_limits_each_owner_and_refuses_an_empty_source():
    seq = _clip("BOOK", 2)
    bank = HandBank.from_sequences([("a", seq)], max_per_owner=5)
    assert len(bank) == 5
    empty = seq.__class__.empty(10)
    with pytest.raises(InputError, match="no hand in the sequences given"):
        HandBank.from_sequences([("a", empty)])


def _real_standin(root, glosses=("V", "Y", "B")):
    """A converted data set in the contract, standing in for a real one (its hands are another
    signer population's, the point being only that they are not the synthetic signer's)."""
    samples = []
    for i, g in enumerate(glosses):
        for split, signer in (("train", 50 + i), ("val", 60 + i)):
            rel = f"landmarks/{split}-{g}.npz"
            (root / "landmarks").mkdir(parents=True, exist_ok=True)
            _clip(g, signer, noise="mediapipe").save(root / rel)
            samples.append(Sample(participant=f"p{signer}", video="", gloss=g, split=split,
                                  landmarks=rel))
    write_splits(root, samples)
    return root


def test_a_bank_of_folders_without_landmarks_is_named(tmp_path):
    root = tmp_path / "raw"
    root.mkdir()
    write_splits(root, [Sample(participant="p1", video="a.mp4", gloss="A")])
    with pytest.raises(InputError, match=f"no hand in the train split of {root}.*signvla extract"):
        HandBank.from_datasets([root])


def test_from_datasets_reads_only_the_train_split(tmp_path):
    root = _real_standin(tmp_path / "real")
    bank = HandBank.from_datasets([root])
    ds = SignDataset.open(root)
    n_train = sum(int(ds.load(s).present.sum()) for s in ds.split("train"))
    assert len(bank) == n_train and bank.owners == ("real",)


def test_synth_with_real_hands_writes_them_and_keeps_the_old_fingerprint(tmp_path):
    from signvla.data.synth.dataset import SynthConfig, generate_dataset

    real = _real_standin(tmp_path / "real")
    plain = SynthConfig(vocab="commands", signers=3, seed=1, noise="none")
    generate_dataset(tmp_path / "plain", plain)
    doc = json.loads((tmp_path / "plain" / "synth.json").read_text())
    assert "real_hands" not in doc["config"]  # older sets resume as before
    cfg = SynthConfig(vocab="commands", signers=3, seed=1, noise="none", real_hands=(str(real),))
    res = generate_dataset(tmp_path / "rh", cfg)
    assert res["samples"] == 3 * 33
    a, b = SignDataset.open(tmp_path / "plain"), SignDataset.open(tmp_path / "rh")
    for sa, sb in zip(a.samples[:5], b.samples[:5], strict=True):
        x, y = a.load(sa), b.load(sb)
        assert y.meta["real_hands"]["replaced"] > 0.9
        np.testing.assert_array_equal(x.present, y.present)
        np.testing.assert_allclose(x.landmarks[:, :, 0], y.landmarks[:, :, 0], atol=1e-6)
        assert not np.allclose(x.landmarks, y.landmarks, atol=1e-3)
    assert json.loads((tmp_path / "rh" / "synth.json").read_text())["config"]["real_hands"] == [str(real)]
    # the same settings resume; a set made without real hands does not resume with them
    assert generate_dataset(tmp_path / "rh", cfg)["kept"] == 3 * 33
    with pytest.raises(InputError, match="other settings"):
        generate_dataset(tmp_path / "plain", cfg)
    half = SynthConfig(vocab="commands", signers=3, seed=1, noise="none", real_hands=(str(real),),
                       real_hands_p=0.5)
    generate_dataset(tmp_path / "half", half)
    hs = SignDataset.open(tmp_path / "half")
    got = sum("real_hands" in hs.load(s).meta for s in hs.samples)
    assert 0.3 * len(hs) < got < 0.7 * len(hs)


@pytest.mark.parametrize("kw, msg", [
    ({"real_hands": ("nowhere",)}, "not a converted data set"),
    ({"real_hands_p": 0.0}, "--real-hands-p 0.0"),
    ({"real_hands_p": 1.5}, "--real-hands-p 1.5"),
])
def test_bad_real_hands_settings_are_named(kw, msg):
    from signvla.data.synth.dataset import SynthConfig

    with pytest.raises(InputError, match=msg):
        SynthConfig(**kw)


def test_real_hands_refuse_video(tmp_path):
    from signvla.data.synth.dataset import SynthConfig

    real = _real_standin(tmp_path / "real")
    with pytest.raises(InputError, match="cannot go with --video"):
        SynthConfig(real_hands=(str(real),), video=True)


def test_cli_real_hands_error_is_one_line(tmp_path, capsys):
    from signvla.cli import main

    assert main(["synth", "--out", str(tmp_path / "x"), "--signers", "3",
                 "--real-hands", str(tmp_path / "missing"), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and "missing" in doc["error"]


def test_streams_with_real_hands_keep_their_scripts_timing_and_wrists():
    from signvla.data.synth import generate_stream
    from signvla.recognition.streamdata import random_streams
    from signvla.vocab import get_vocabulary

    bank = HandBank.from_sequences([("donor", _clip("V", 7)), ("other", _clip("B", 9))])
    plain = generate_stream("BOOK CUP", signer=1, seed=0, noise=None)
    real = generate_stream("BOOK CUP", signer=1, seed=0, noise=None, real_hands=bank)
    assert real.segments == plain.segments
    np.testing.assert_array_equal(real.truth.present, plain.truth.present)
    np.testing.assert_allclose(real.truth.landmarks[:, :, 0], plain.truth.landmarks[:, :, 0],
                               atol=1e-6)
    assert not np.allclose(real.truth.landmarks, plain.truth.landmarks, atol=1e-3)
    with pytest.raises(InputError, match="cannot go with render"):
        generate_stream("BOOK", signer=1, render=True, real_hands=bank)
    vocab = get_vocabulary("commands+idle")
    base = list(random_streams(vocab, 6, [0, 1], seed=3, noise=None))
    none = list(random_streams(vocab, 6, [0, 1], seed=3, noise=None, real_hands=None,
                               real_hands_p=1.0))
    some = list(random_streams(vocab, 6, [0, 1], seed=3, noise=None, real_hands=bank,
                               real_hands_p=0.5))
    for (sa, ca, a), (sb, cb, b), (sc, cc, _) in zip(base, none, some, strict=True):
        assert (sa, ca) == (sb, cb) == (sc, cc)  # the same scripts by the same signers
        np.testing.assert_array_equal(a.truth.landmarks, b.truth.landmarks)
    changed = [not np.array_equal(a.truth.landmarks, c.truth.landmarks)
               for (_, _, a), (_, _, c) in zip(base, some, strict=True)]
    assert 0 < sum(changed) < len(changed)


def test_cli_stream_takes_real_hands_and_refuses_what_cannot_have_them(tmp_path, capsys):
    from signvla.cli import main
    from signvla.landmarks.sequence import LandmarkSequence

    real = _real_standin(tmp_path / "real")
    assert main(["synth", "--stream", "BOOK CUP", "--out", str(tmp_path / "st"), "--noise",
                 "none", "--real-hands", str(real), "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["real_hands"] == [str(real)]
    seq = LandmarkSequence.load(tmp_path / "st" / "stream.npz")
    assert seq.meta["real_hands"]["replaced"] > 0.9
    for extra, needle in ((["--stream", "BOOK", "--video"], "cannot go with --video"),
                          (["--check-render"], "--check-render reads rendered video"),
                          (["--stream", "BOOK", "--real-hands-p", "0.5"], "applies to data sets"),
                          (["--real-hands-p", "0.5"], None)):
        argv = ["synth", "--out", str(tmp_path / "x"), *extra, "--json", "-q"]
        if needle is not None:
            argv += ["--real-hands", str(real)]
        assert main(argv) == 1
        out = json.loads(capsys.readouterr().out)
        assert out["ok"] is False
        assert (needle or "--real-hands-p 0.5 needs --real-hands") in out["error"]
    assert not (tmp_path / "x").exists()
