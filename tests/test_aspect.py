"""The aspect estimate of landmark files that store no frame size (signvla.landmarks.aspect).

The fixture is the synthetic signer's hands given a real hand's palm proportions (the width
between the index and pinky knuckles PALM_RATIO of the palm's length), written as a camera of a
known aspect would write them: x and z in image widths, y in heights. The estimate must find
that aspect back, whatever it was."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from signvla.data.synth.generate import generate_landmark_sample
from signvla.landmarks.aspect import MIN_FRAMES, PALM_RATIO, estimate_aspect, hand_frames
from signvla.landmarks.sequence import LandmarkSequence


def real_palms(seq: LandmarkSequence) -> np.ndarray:
    """The clip's hands in isotropic image units (height = 1) with the palm width made
    PALM_RATIO of its length, keeping the knuckles' midpoint and direction."""
    iso = seq.landmarks.astype(np.float64) * np.array([seq.aspect, 1.0, seq.aspect])
    length = np.linalg.norm(iso[:, :, 9] - iso[:, :, 0], axis=-1, keepdims=True)
    w = iso[:, :, 17] - iso[:, :, 5]
    mid = (iso[:, :, 17] + iso[:, :, 5]) / 2
    w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-12) * length * PALM_RATIO
    iso[:, :, 5], iso[:, :, 17] = mid - w / 2, mid + w / 2
    return iso


def recorded_at(glosses, aspect: float, signer: int = 101) -> list[LandmarkSequence]:
    """Clips as a camera of this aspect stores them, without the frame size."""
    out = []
    for g in glosses:
        s = generate_landmark_sample(g, signer, noise=None)
        file = real_palms(s) / np.array([aspect, 1.0, aspect])
        out.append(replace(s, landmarks=np.where(s.present[:, :, None, None], file, 0.0)
                           .astype(np.float32), image_size=(0, 0)))
    return out


GLOSSES = ("YES", "NO", "STOP", "BOOK", "APPLE", "PICK")


@pytest.mark.parametrize("aspect", [9 / 16, 1.0, 4 / 3, 16 / 9])
def test_estimate_finds_the_cameras_aspect(aspect):
    est = estimate_aspect(recorded_at(GLOSSES, aspect))
    assert est is not None
    assert est.aspect == pytest.approx(aspect, rel=0.03), est.describe()
    assert est.low <= est.aspect <= est.high
    assert est.frames >= MIN_FRAMES


def test_estimate_is_the_same_whatever_the_aspect_it_is_read_at():
    """The estimate looks at the file's numbers only: reading a 16:9 file as if it were 4:3
    (a wrong size written in) must not change what the hands say."""
    clips = recorded_at(GLOSSES, 16 / 9)
    sized = [replace(c, image_size=(640, 480)) for c in clips]
    assert estimate_aspect(clips).aspect == estimate_aspect(sized).aspect


def test_too_few_hands_give_no_estimate():
    clip = recorded_at(("YES",), 4 / 3)[0]
    few = clip.slice(0, 5)
    assert estimate_aspect([few]) is None
    assert estimate_aspect([LandmarkSequence.empty(40)]) is None
    assert hand_frames([]).shape == (0, 21, 3)


def test_nominal_image_size_has_the_aspect():
    est = estimate_aspect(recorded_at(GLOSSES, 16 / 9))
    w, h = est.image_size()
    assert h == 1000 and w / h == pytest.approx(est.aspect, abs=1e-3)
    assert "hand-frames" in est.describe()


# ---- the converter writes the frame size into files that have none ---------------------------

def write_npy_corpus(root, clips) -> None:
    """The tutorials' per-frame layout (GLOSS/SEQ/FRAME.npy, 1662 Holistic values: body, face,
    left hand, right hand), with no frame size anywhere."""
    for i, c in enumerate(clips):
        for t in range(len(c)):
            v = np.zeros(1662)
            for h, start in ((0, 1536), (1, 1599)):
                if c.present[t, h]:
                    v[start:start + 63] = c.landmarks[t, h].reshape(-1)
            f = root / c.meta["gloss"].lower() / str(i) / f"{t}.npy"
            f.parent.mkdir(parents=True, exist_ok=True)
            np.save(f, v)


@pytest.mark.parametrize("mode", ["keep", "estimate", "1280x720"])
def test_dataset_conversion_gives_sizeless_files_a_frame_size(tmp_path, mode):
    from signvla.data.adapters import AdapterConfig, convert
    from signvla.data.dataset import SignDataset

    clips = recorded_at(GLOSSES * 2, 16 / 9)
    write_npy_corpus(tmp_path / "MP_Data", clips)
    rep = convert("npy", tmp_path / "MP_Data", tmp_path / "ds",
                  AdapterConfig(vocabulary="all", image_size=mode))
    ds = SignDataset.open(tmp_path / "ds")
    seqs = [ds.load(s) for s in ds]
    if mode == "keep":
        assert rep["image_size"]["files"] == 0 and all(s.image_size == (0, 0) for s in seqs)
        return
    assert rep["image_size"]["files"] == len(seqs) == len(clips)
    assert {s.image_size for s in seqs} == {tuple(rep["image_size"]["image_size"])}
    assert seqs[0].aspect == pytest.approx(16 / 9, rel=0.03)
    assert "image_size_source" in seqs[0].meta
    if mode == "estimate":
        assert rep["image_size"]["hand_frames"] >= MIN_FRAMES
    else:
        assert seqs[0].image_size == (1280, 720)


def test_dataset_cli_refuses_a_bad_image_size(tmp_path, capsys):
    import json

    from signvla.cli import main

    write_npy_corpus(tmp_path / "MP_Data", recorded_at(("YES",), 4 / 3))
    code = main(["dataset", "npy", str(tmp_path / "MP_Data"), "--json", "--out",
                 str(tmp_path / "ds"), "--vocab", "all", "--image-size", "wide"])
    out = json.loads(capsys.readouterr().out)
    assert code != 0 and out["ok"] is False
    assert "'wide'" in out["error"] and "estimate" in out["error"]
    assert not (tmp_path / "ds" / "splits.csv").exists()


def test_recognize_reads_a_sizeless_landmark_file_at_the_given_frame_size(tmp_path, capsys):
    """`recognize --image-size WxH` gives a sizeless file the camera's aspect: the clip written
    at 16:9 without its size reads as the same clip with its size stored; a bad value or a
    video is refused before any work."""
    import json

    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.cli import main

    clip = recorded_at(("YES",), 16 / 9)[0]
    clip.save(tmp_path / "bare.npz")
    replace(clip, image_size=(1280, 720)).save(tmp_path / "sized.npz")

    def run(*argv):
        capsys.readouterr()
        code = main(["recognize", *argv, "--json", "-q"])
        return code, json.loads(capsys.readouterr().out)

    _, sized = run(str(tmp_path / "sized.npz"))
    _, bare = run(str(tmp_path / "bare.npz"))
    _, given = run(str(tmp_path / "bare.npz"), "--image-size", "1280x720")
    assert bare["image_size"] == [0, 0] and given["image_size"] == [1280, 720]
    assert given["top"] == sized["top"] and bare["top"] != sized["top"]
    code, bad = run(str(tmp_path / "bare.npz"), "--image-size", "estimate")
    assert code != 0 and bad["ok"] is False and "'estimate'" in bad["error"]
    code, vid = run(str(tmp_path / "clip.mp4"), "--image-size", "640x480")
    assert code != 0 and "landmark files" in vid["error"]


def test_a_data_set_of_two_cameras_is_flagged_as_uncertain(tmp_path, capsys):
    from signvla.data.adapters import AdapterConfig, convert

    clips = recorded_at(GLOSSES, 1.0) + recorded_at(GLOSSES, 21 / 9, signer=102)
    write_npy_corpus(tmp_path / "MP_Data", clips)
    rep = convert("npy", tmp_path / "MP_Data", tmp_path / "ds",
                  AdapterConfig(vocabulary="all", image_size="estimate"))
    assert rep["image_size"]["uncertain"] is True
    assert "disagree on the aspect" in capsys.readouterr().err
    write_npy_corpus(tmp_path / "One", recorded_at(GLOSSES * 2, 21 / 9))
    one = convert("npy", tmp_path / "One", tmp_path / "ds1",
                  AdapterConfig(vocabulary="all", image_size="estimate"))
    assert one["image_size"]["uncertain"] is False  # one camera
