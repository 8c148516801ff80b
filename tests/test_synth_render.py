"""Synthetic signer rendering: pixels where the ground truth says, video files, the FrameSource,
and the real MediaPipe finding the rendered hands."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from signvla._optional import available  # noqa: E402
from signvla.data.synth import generate_performance, make_signer, render_sign  # noqa: E402
from signvla.data.synth.streams import SyntheticSource, read_y4m, write_mp4, write_y4m  # noqa: E402
from signvla.data.synth.variation import NO_VARIATION  # noqa: E402

pytestmark = [pytest.mark.sim, pytest.mark.skipif(not available("mujoco"), reason="mujoco not installed")]


@pytest.fixture(scope="module")
def clip():
    return render_sign("BOOK", signer=make_signer(2), seed=0)


def test_rendered_hands_are_where_the_ground_truth_is(clip):
    from signvla.data.synth.render import HandRenderer

    frames, truth = clip
    assert frames.dtype == np.uint8 and frames.shape[1:] == (480, 640, 3)
    assert len(frames) == len(truth) and truth.meta["synthetic"] is True
    perf = generate_performance("BOOK", make_signer(2), seed=0)
    seg = [s for s in perf.segments if s["gloss"] == "BOOK"][0]
    i = (seg["start"] + seg["end"]) // 2
    away = perf.joints[i].copy()
    away[..., 1] -= 5.0  # hands 5 m below the frame
    with HandRenderer(perf.signer) as r:
        with_hands = r.render_frame(perf.joints[i], perf.elbows[i], perf.shoulders)
        without = r.render_frame(away, perf.elbows[i] - [0, 5, 0], perf.shoulders)
    changed = np.abs(with_hands.astype(int) - without.astype(int)).sum(axis=-1) > 30
    for h in range(2):
        assert truth.present[i, h]
        px = (truth.landmarks[i, h, :, :2] * [640, 480]).astype(int)
        hit = changed[np.clip(px[:, 1], 0, 479), np.clip(px[:, 0], 0, 639)]
        assert hit.mean() > 0.9, f"hand {h}: only {hit.mean():.0%} of landmarks fall on the rendered hand"
    # Away from both hands and arms nothing changed (hands are not drawn elsewhere).
    assert not changed[:40, :40].any()


def test_optical_blur_is_a_normalised_symmetric_lens():
    """The lens blur keeps a flat image flat, spreads an impulse symmetrically with the
    sigma asked for, and 0 leaves the frame untouched."""
    from signvla.data.synth.render import optical_blur

    flat = np.full((20, 30, 3), 137, np.uint8)
    assert np.array_equal(optical_blur(flat, 1.5), flat)
    img = np.zeros((41, 41, 3), np.uint8)
    img[20, 20] = 255
    out = optical_blur(img, 1.5).astype(float)[..., 0]
    assert np.allclose(out, out[::-1, :], atol=1) and np.allclose(out, out.T, atol=1)
    row = out[20] / out[20].sum()
    sd = np.sqrt((row * (np.arange(41) - 20) ** 2).sum())
    assert abs(sd - 1.5) < 0.25, sd
    assert optical_blur(img, 0.0) is img


def test_the_camera_records_through_its_lens():
    """HandRenderer records through each signer's lens blur by default (drawn per signer from
    its own seed stream); optics=False is the pixel-sharp render of RENDER_VERSION 2."""
    from signvla.data.synth.render import HandRenderer

    signers = [make_signer(i) for i in range(6)]
    assert all(1.1 <= s.camera_blur <= 1.8 for s in signers)
    assert len({round(s.camera_blur, 4) for s in signers}) == 6
    perf = generate_performance("BOOK", make_signer(2), seed=0)
    i = len(perf) // 2
    with HandRenderer(perf.signer) as lens, HandRenderer(perf.signer, optics=False) as sharp:
        assert lens.blur == pytest.approx(perf.signer.camera_blur) and sharp.blur == 0.0
        a = lens.capture(perf.joints[i], perf.elbows[i], perf.shoulders)
        b = sharp.capture(perf.joints[i], perf.elbows[i], perf.shoulders)
        assert np.array_equal(b, sharp.render_frame(perf.joints[i], perf.elbows[i], perf.shoulders))

    def edges(x):
        return np.abs(np.diff(x.astype(float), axis=1)).mean()

    assert edges(a) < 0.8 * edges(b)  # blurred: weaker pixel-to-pixel edges
    assert abs(a.astype(float).mean() - b.astype(float).mean()) < 1.0  # same exposure
    with pytest.raises(Exception, match="camera_blur"):
        from dataclasses import replace

        replace(make_signer(0), camera_blur=9.0)


def test_video_writers_round_trip(clip, tmp_path):
    cv2 = pytest.importorskip("cv2", reason="opencv not installed")
    frames = clip[0][:12]
    y4m = write_y4m(frames, tmp_path / "c.y4m")
    back, fps = read_y4m(y4m)
    assert fps == 30 and back.shape == frames.shape
    assert np.abs(back.astype(int) - frames.astype(int)).mean() < 4  # 4:2:0 chroma loss only
    assert y4m.read_bytes().startswith(b"YUV4MPEG2 W640 H480 F30:1")
    # An independent decoder (FFmpeg's, through OpenCV) sees the same colours: the file is in
    # the video range players and Chromium's fake camera assume (full range came out of them
    # contrast-stretched).
    cap = cv2.VideoCapture(str(y4m))
    ok, first = cap.read()
    cap.release()
    assert ok and np.abs(first[:, :, ::-1].astype(int) - frames[0].astype(int)).mean() < 3  # 5.9 before
    mp4 = write_mp4(frames, tmp_path / "c.mp4")
    cap = cv2.VideoCapture(str(mp4))
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f[:, :, ::-1])
    cap.release()
    assert len(got) == len(frames)
    assert np.abs(np.stack(got).astype(int) - frames.astype(int)).mean() < 12
    with pytest.raises(Exception, match="uint8"):
        write_y4m(frames.astype(np.float32), tmp_path / "bad.y4m")


def test_synthetic_source_yields_frames_and_timestamps():
    with SyntheticSource("UP", signer=make_signer(1), variation=NO_VARIATION,
                         gap=(0.2, 0.2), lead=(0.1, 0.1)) as src:
        n = len(src)
        got = list(src)
    from signvla.sources import FrameSource

    assert isinstance(src, FrameSource)
    assert len(got) == n == len(src.truth) == src.num_frames
    f = got[5]
    assert f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
    assert f.t == pytest.approx(5 / 30) and f.index == 5 and src.size == (640, 480)
    assert [s["gloss"] for s in src.segments if s["gloss"] != "IDLE"] == ["UP"]


def test_video_dataset_and_stream_cli(tmp_path, monkeypatch, capsys):
    """--video writes one MP4 per sample next to its landmark file; --stream --video --y4m writes
    the rendered stream in both formats with its timings."""
    import json

    import signvla.vocab as vocab
    from signvla.cli import main
    from signvla.data.dataset import SignDataset

    real = vocab.get_vocabulary
    monkeypatch.setattr(vocab, "get_vocabulary",
                        lambda name: vocab.Vocabulary(name, ("UP",)) if name == "commands" else real(name))
    assert main(["synth", "--out", str(tmp_path / "ds"), "--signers", "3", "--video",
                 "--size", "320x240", "-q"]) == 0
    ds = SignDataset.open(tmp_path / "ds")
    assert len(ds) == 3 and all(s.video.endswith(".mp4") for s in ds)
    for s in ds:
        assert (tmp_path / "ds" / s.video).stat().st_size > 1000
        assert ds.load(s).meta["synthetic"] is True
    assert main(["synth", "--out", str(tmp_path / "st"), "--stream", "YES", "--video", "--y4m",
                 "--size", "320x240", "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["files"]["video"] == "stream.mp4" and doc["files"]["y4m"] == "stream.y4m"
    frames, fps = read_y4m(tmp_path / "st" / "stream.y4m")
    assert len(frames) == doc["frames"] and fps == 30 and frames.shape[1:3] == (240, 320)


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.skipif(not available("mediapipe"), reason="mediapipe not installed")
def test_real_mediapipe_on_the_rendered_signer():
    """Issue 3's targets on a small fixed sample (every 6th command sign, one signer) of the
    default renderer (through the camera lens): mean landmark error <= 10% of the hand's bbox
    diagonal, and detection >= 80% of in-view hand-frames, at MediaPipe's default thresholds
    (86.5% over the whole lexicon and four signers, docs/synthetic.md; 88.7% on this sample)."""
    from signvla.data.synth.check import DETECTION_TARGET, ERROR_TARGET, check_render
    from signvla.vocab import COMMAND_SIGNS

    summary = check_render(list(COMMAND_SIGNS[::6]), [3], seed=0, stride=2)
    o = summary["overall"]
    rates = {g: round(a["detection_rate"], 2) for g, a in summary["per_sign"].items()}
    assert o["hand_frames_in_view"] > 100
    assert o["mean_error_bbox"] <= ERROR_TARGET, summary["per_sign"]
    assert o["detection_rate"] >= DETECTION_TARGET, rates
