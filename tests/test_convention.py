"""One sign through every landmark convention gives the same features and the same prediction.

The seam is ``signvla.landmarks.convention.canonicalize``, applied where landmarks come in
(``recognition.predict.load_clip``, ``.pose`` reading, the GISLR and npy adapters, dataset
loading). Each test writes the same synthetic sign in another source's convention with that
source's own writer (pose-format's for ``.pose``, pyarrow for parquet, np.save for the
tutorials' per-frame vectors) and reads it back through the seam.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from signvla.data.synth.generate import generate_landmark_sample
from signvla.features import DIR, FEATURES_V1, REL, SHAPE, hand_slice
from signvla.landmarks.convention import (
    CANONICAL_CENTER,
    CANONICAL_HAND_SIZE,
    Z_TOLERANCE,
    canonicalize,
    classify,
)
from signvla.landmarks.sequence import LandmarkSequence
from signvla.recognition.predict import load_clip, load_recognizer

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def rec():
    return load_recognizer("commands")


def sign(gloss: str = "YES", signer: int = 101, size=(640, 480)) -> LandmarkSequence:
    s = generate_landmark_sample(gloss, signer)
    # a MediaPipe clip: wrist z exactly where MediaPipe has it (~0)
    lm = s.landmarks.copy()
    lm[..., 2] -= lm[:, :, :1, 2]
    return LandmarkSequence(lm, s.present, s.score, None, s.fps, "synthetic:test", "test", size,
                            {"gloss": gloss})


def with_body(seq: LandmarkSequence) -> LandmarkSequence:
    """Add a Holistic body whose shoulders sit at fixed image places (pose-format normalises by
    them)."""
    t = len(seq)
    pose = np.zeros((t, 33, 4), np.float32)
    pose[:, 11] = [0.62, 0.55, -0.1, 1.0]  # LEFT_SHOULDER (the signer's left: image right)
    pose[:, 12] = [0.38, 0.55, -0.1, 1.0]
    pose[:, 0] = [0.5, 0.3, -0.3, 1.0]
    return replace(seq, pose=pose)


def position_free(f: np.ndarray) -> np.ndarray:
    return np.concatenate([f[:, hand_slice(h, p)] for h in (0, 1) for p in (REL, DIR, SHAPE)], 1)


def assert_same(seq: LandmarkSequence, back: LandmarkSequence, rec, atol: float = 2e-5) -> None:
    fa, fb = FEATURES_V1.compute(seq), FEATURES_V1.compute(back)
    np.testing.assert_array_equal(back.present, seq.present)
    np.testing.assert_allclose(fb, fa, atol=atol)
    pa, pb = rec.predict_features(fa), rec.predict_features(fb)
    assert int(np.argmax(pa)) == int(np.argmax(pb))
    np.testing.assert_allclose(pb, pa, atol=1e-3)


def test_our_own_files_are_left_exactly_as_they_are(tmp_path):
    s = generate_landmark_sample("PICK", 7, noise="heavy")  # wrist z moved by tracking noise
    assert np.abs(s.landmarks[s.present][:, 0, 2]).max() < Z_TOLERANCE
    assert classify(s)["xy"] == "normalised"
    back = load_clip(s.save(tmp_path / "a.npz"))
    np.testing.assert_array_equal(back.landmarks, s.landmarks)
    assert back.meta["convention"]["steps"] == []


def test_z_offset_is_removed_at_the_wrist(tmp_path, rec):
    seq = sign()
    off = seq.landmarks.copy()
    # Holistic-in-a-body-frame / camera-space z: an offset of a few hundred that varies
    off[..., 2] += (300.0 + np.arange(len(seq)))[:, None, None]
    bad = replace(seq, landmarks=np.where(seq.present[:, :, None, None], off, 0))
    # without the seam the features are far off (what the issue saw: one answer for all)
    assert np.abs(FEATURES_V1.compute(bad) - FEATURES_V1.compute(seq)).max() > 100
    back = load_clip(bad.save(tmp_path / "z.npz"))
    assert "z-wrist" in back.meta["convention"]["steps"]
    assert_same(seq, back, rec, atol=2e-3)  # float32 z near 300 keeps ~3e-5 of a width


def test_pose_file_in_pixels_through_pose_formats_writer(tmp_path, rec):
    pf = pytest.importorskip("pose_format", reason="pose-format (dev extra) is not installed")
    from signvla.landmarks.pose_format import to_pose_format

    seq = with_body(sign())
    pose = to_pose_format(seq)  # a pose_format.Pose in pixels of 640x480
    assert isinstance(pose, pf.Pose) and pose.header.dimensions.width == 640
    # and z with an offset, as tools that keep Holistic's body-frame z write it
    pose.body.data[:, :, 33 + 468:33 + 468 + 42, 2] += 250.0
    with open(tmp_path / "pix.pose", "wb") as f:
        pose.write(f)  # pose-format's own writer
    back = load_clip(tmp_path / "pix.pose")
    assert back.image_size == (640, 480)
    assert_same(seq, back, rec, atol=2e-3)


def test_pose_file_in_pixel_z(tmp_path, rec):
    pytest.importorskip("pose_format", reason="pose-format (dev extra) is not installed")
    from signvla.landmarks.pose_format import to_pose_format

    seq = sign()
    pose = to_pose_format(seq)
    pose.body.data[:, :, 33 + 468:33 + 468 + 42, 2] *= 640.0  # z in pixels like x
    with open(tmp_path / "zpix.pose", "wb") as f:
        pose.write(f)
    back = load_clip(tmp_path / "zpix.pose")
    assert back.meta["convention"]["detected"]["z"] == "pixels"
    # the scale of z is estimated from the hand's own extent: shape parts agree closely
    fa, fb = FEATURES_V1.compute(seq), FEATURES_V1.compute(back)
    assert np.abs(position_free(fb) - position_free(fa)).max() < 0.5
    np.testing.assert_allclose(fb[:, :2], fa[:, :2], atol=1e-5)


def test_pose_file_normalised_by_pose_format(tmp_path, rec):
    """pose-format's Pose.normalize() (shoulder-centred, shoulder widths) leaves no image
    frame: the seam places the hands canonically. Hand shape and movement survive exactly;
    a sign made at the canonical place comes back exactly, prediction included."""
    pytest.importorskip("pose_format", reason="pose-format (dev extra) is not installed")
    from pose_format.utils.generic import pose_normalization_info

    from signvla.landmarks.pose_format import to_pose_format

    seq = with_body(sign(size=(480, 480)))
    pose = to_pose_format(seq)
    pose.normalize(pose_normalization_info(pose.header))
    with open(tmp_path / "norm.pose", "wb") as f:
        pose.write(f)
    back = load_clip(tmp_path / "norm.pose")
    assert back.meta["convention"]["detected"]["xy"] == "unplaced"
    fa, fb = FEATURES_V1.compute(seq), FEATURES_V1.compute(back)
    np.testing.assert_allclose(position_free(fb), position_free(fa), atol=2e-4)
    # a sign placed where the seam places signs: everything equal
    lm = seq.landmarks.astype(np.float64)
    pres = seq.present
    size = np.median(np.linalg.norm(lm[:, :, 9, :2] - lm[:, :, 0, :2], axis=-1)[pres])
    k = CANONICAL_HAND_SIZE / size
    c = lm[:, :, 0, :2][pres].mean(axis=0)
    lm[..., :2] = (lm[..., :2] - c) * k + CANONICAL_CENTER
    lm[..., 2] *= k
    placed = replace(seq, landmarks=np.where(pres[:, :, None, None], lm, 0).astype(np.float32))
    pose = to_pose_format(with_body(placed))
    pose.normalize(pose_normalization_info(pose.header))
    with open(tmp_path / "norm2.pose", "wb") as f:
        pose.write(f)
    assert_same(placed, load_clip(tmp_path / "norm2.pose"), rec, atol=2e-4)


def write_parquet(seq: LandmarkSequence, path) -> None:
    """``seq``'s hands as a GISLR parquet file (pyarrow, GISLR's columns; absent hands NaN)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = {"frame": [], "row_id": [], "type": [], "landmark_index": [], "x": [], "y": [], "z": []}
    for t in range(len(seq)):
        for slot, name in ((0, "left_hand"), (1, "right_hand")):
            for j in range(21):
                p = seq.landmarks[t, slot, j] if seq.present[t, slot] else [np.nan] * 3
                rows["frame"].append(t + 20)
                rows["row_id"].append(f"{t}-{name}-{j}")
                rows["type"].append(name)
                rows["landmark_index"].append(j)
                # GISLR's hand z is Holistic's: here with an offset, which the seam removes
                rows["x"].append(float(p[0]))
                rows["y"].append(float(p[1]))
                rows["z"].append(float(p[2]) + 0.5)
    pq.write_table(pa.table(rows), path)


def test_gislr_parquet_convention(tmp_path, rec):
    pytest.importorskip("pyarrow", reason="pyarrow is not installed")
    from signvla.data.adapters.gislr import read_parquet_clip

    seq = sign(size=(0, 0))  # GISLR publishes no frame size: aspect 1
    write_parquet(seq, tmp_path / "clip.parquet")
    back = read_parquet_clip(tmp_path / "clip.parquet")
    assert_same(seq, back, rec)


def npy_take(seq: LandmarkSequence, layout: int) -> np.ndarray:
    """``seq`` (with a body) as the tutorials' (frames, layout) vectors."""
    from signvla.data.adapters.npy import REDUCED_POSE

    out = []
    for t in range(len(seq)):
        hands = seq.landmarks[t].reshape(-1).astype(np.float64)
        pose = seq.pose[t]
        body = {1662: np.concatenate([pose.reshape(-1), np.zeros(1404)]),
                170: pose[list(REDUCED_POSE)].reshape(-1), 126: np.zeros(0)}[layout]
        out.append(np.concatenate([body, hands]))
    return np.stack(out)


def tutorial_sign() -> LandmarkSequence:
    seq = with_body(sign(size=(0, 0)))
    # trailing frames without hands cannot be told from padding in a hands-only vector
    return seq.slice(0, int(np.nonzero(seq.present.any(axis=1))[0][-1]) + 1)


@pytest.mark.parametrize("layout", [1662, 170, 126])
def test_per_frame_npy_vectors(tmp_path, rec, layout):
    from signvla.data.adapters.npy import read_npy_clip, take_files

    seq = tutorial_sign()
    for t, v in enumerate(npy_take(seq, layout)):
        assert v.size == layout
        f = tmp_path / "hello" / "0" / f"{t}.npy"
        f.parent.mkdir(parents=True, exist_ok=True)
        np.save(f, v)
    np.save(tmp_path / "hello" / "0" / f"{len(seq)}.npy", np.zeros(layout))  # padding frame
    back, bad = read_npy_clip(take_files(tmp_path / "hello" / "0"))
    assert bad == 0 and len(back) == len(seq)
    assert_same(seq, back, rec)


def test_canonicalize_choices_are_named():
    with pytest.raises(ValueError, match="unknown xy space 'weird'; choose one of"):
        canonicalize(sign(), xy="weird")


def test_recognize_reads_pose_and_mirrors_landmark_files(tmp_path, capsys):
    import json

    from signvla.cli import main
    from signvla.landmarks.pose_format import write_pose

    seq = sign("YES")
    write_pose(seq, tmp_path / "yes.pose")
    assert main(["recognize", str(tmp_path / "yes.pose"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["gloss"] == "YES" and out["ood"]["ok"]
    # --mirrored on a landmark file: the mirror image of the mirrored clip is the clip
    seq.mirrored().save(tmp_path / "m.npz")
    assert main(["recognize", str(tmp_path / "m.npz"), "--mirrored", "--json"]) == 0
    out2 = json.loads(capsys.readouterr().out)
    assert out2["gloss"] == "YES"
    assert abs(out2["confidence"] - out["confidence"]) < 1e-3
    assert main(["recognize", str(tmp_path / "m.npz"), "--json"]) == 0
    out3 = json.loads(capsys.readouterr().out)
    assert abs(out3["confidence"] - out["confidence"]) > 1e-3 or out3["gloss"] != "YES"


def test_recognize_reads_every_landmark_file_a_user_has_alike(tmp_path, capsys):
    """One sign as each landmark input ``signvla recognize`` takes (our .npz, a .pose, a GISLR
    .parquet, a tutorial take folder, its frames stacked in one .npy array, a batch of one, its
    hands as (frames, 42, 3) points):
    the same answer from each; a single frame's .npy and a wrong width are refused by name."""
    import json

    from signvla.cli import main
    from signvla.landmarks.pose_format import write_pose

    pytest.importorskip("pyarrow", reason="pyarrow is not installed")
    seq = tutorial_sign()
    frames = npy_take(seq, 1662)
    take = tmp_path / "MP_Data" / "yes" / "0"
    take.mkdir(parents=True)
    for t, v in enumerate(frames):
        np.save(take / f"{t}.npy", v)
    np.save(tmp_path / "take.npy", frames)
    np.save(tmp_path / "batch.npy", frames[None])
    np.save(tmp_path / "points.npy", npy_take(seq, 126).reshape(len(frames), 42, 3))
    seq.save(tmp_path / "yes.npz")
    write_pose(seq, tmp_path / "yes.pose")
    write_parquet(seq, tmp_path / "yes.parquet")
    got = {}
    for name in ("yes.npz", "yes.pose", "yes.parquet", "MP_Data/yes/0", "take.npy", "batch.npy",
                 "points.npy"):
        assert main(["recognize", str(tmp_path / name), "--json"]) == 0, name
        got[name] = json.loads(capsys.readouterr().out)
    assert {o["gloss"] for o in got.values()} == {"YES"}, got
    conf = [o["confidence"] for o in got.values()]
    assert max(conf) - min(conf) < 2e-3, conf
    assert got["take.npy"]["confidence"] == got["MP_Data/yes/0"]["confidence"]
    assert all(o["ood"]["ok"] for o in got.values())

    def refused(path, needle):
        assert main(["recognize", str(path), "--json"]) == 1
        out = json.loads(capsys.readouterr().out)
        assert out["ok"] is False and needle in out["error"], out

    refused(take / "3.npy", f"one frame's vector (1662 values); pass its take folder ({take})")
    np.save(tmp_path / "wide.npy", np.zeros((30, 100)))
    refused(tmp_path / "wide.npy", "frame vectors of 100 values; expected one of 1662 (holistic)")
    np.save(tmp_path / "cube.npy", np.zeros((2, 30, 1662)))
    refused(tmp_path / "cube.npy", "an array of shape (2, 30, 1662); expected (frames, values)")
    refused(tmp_path / "gone.parquet", "clip not found")
    (tmp_path / "bad.parquet").write_bytes(b"PAR1 truncated")
    refused(tmp_path / "bad.parquet", "cannot read parquet file")
