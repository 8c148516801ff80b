"""Frame sources, hand-slot resolution, and the real MediaPipe extractors on real frames."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.landmarks.base import anatomical_slot, assign_hands, extract_clip
from signvla.landmarks.drawn_hand import draw_hands, hand_clip
from signvla.landmarks.sequence import (
    LEFT,
    NUM_POSE_LANDMARKS,
    POSE_MIRROR,
    RIGHT,
    LandmarkSequence,
)
from signvla.sources import (
    ArraySource,
    FrameSource,
    ImageFolderSource,
    VideoFileSource,
    open_source,
    write_video,
)

cv2 = pytest.importorskip("cv2", reason="opencv (the 'vision' extra) is not installed")


# ---- sources --------------------------------------------------------------------------------

def _colour_frames(n=5, w=48, h=32):
    frames = np.zeros((n, h, w, 3), np.uint8)
    for i in range(n):
        frames[i, :, :, 0] = 200  # red in RGB
        frames[i, :, : 4 + 4 * i, 2] = 255  # a growing blue bar marks the frame order
    return frames


def test_video_file_source_reads_rgb_in_order(tmp_path):
    path = write_video(tmp_path / "c.mp4", _colour_frames(), fps=12)
    src = open_source(path)
    assert isinstance(src, VideoFileSource) and isinstance(src, FrameSource)
    assert src.size == (48, 32) and src.fps == pytest.approx(12) and src.num_frames == 5
    frames = list(src)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert [f.t for f in frames] == [i / 12 for i in range(5)]  # its timestamps, on the grid
    img = frames[0].image
    assert img.dtype == np.uint8 and img.shape == (32, 48, 3)
    assert img[:, -1, 0].mean() > 150 and img[:, -1, 2].mean() < 60  # RGB, not BGR
    bars = [int((f.image[16, :, 2] > 128).sum()) for f in frames]
    assert bars == sorted(bars) and bars[0] < bars[-1]
    assert len(list(src)) == 5  # a second pass works too
    src.close()


def test_video_file_source_keeps_a_variable_frame_rate(tmp_path):
    """A phone video at 30 fps, then 15 (a dim room): each frame's time is its own timestamp,
    not index / the average rate OpenCV reports; an explicit fps overrides the timestamps."""
    times = [k / 30 for k in range(30)] + [1 + k / 15 for k in range(15)]
    frames = _colour_frames(45, w=64, h=48)
    pytest.importorskip("av", reason="PyAV (the 'sim' extra) writes variable-rate video")
    from videos import write_vfr_mp4

    path = write_vfr_mp4(tmp_path / "vfr.mp4", frames, times)
    src = open_source(path)
    assert src.fps != pytest.approx(30)  # the container's average rate
    got = [f.t for f in src]
    assert got == pytest.approx(times, abs=1e-3)
    assert [f.t for f in VideoFileSource(path, fps=30)] == pytest.approx([i / 30 for i in range(45)])
    seq = extract_clip(open_source(path), _ValueExtractor())  # stored on an even 30 fps grid
    assert seq.fps == 30 and len(seq) == 59 and seq.meta["retimed"]["frames"] == 45


def test_bad_videos_are_named_with_the_reason(tmp_path):
    (tmp_path / "empty.mp4").write_bytes(b"")
    (tmp_path / "junk.mp4").write_bytes(b"\x00garbage" * 100)
    for name, why in (("empty.mp4", "empty"), ("junk.mp4", "cannot open video"),
                      ("missing.mp4", "not found")):
        with pytest.raises(InputError, match=why) as e:
            open_source(tmp_path / name)
        assert name in str(e.value)
    with pytest.raises(InputError, match="single image"):
        (tmp_path / "a.png").write_bytes(b"x")
        open_source(tmp_path / "a.png")
    with pytest.raises(InputError, match="webcam:INDEX"):
        open_source("webcam0")


def test_missing_webcam_is_a_clear_error():
    with pytest.raises(InputError, match=r"cannot open webcam 97 \(webcam:97\)"):
        open_source("webcam:97")


def test_image_folder_natural_order_and_errors(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    frames = _colour_frames(n=11)
    for i, f in enumerate(frames):  # frame2 must come before frame10
        cv2.imwrite(str(d / f"frame{i}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    (d / "notes.txt").write_text("ignored")
    src = open_source(d, fps=10)
    assert isinstance(src, ImageFolderSource) and src.num_frames == 11 and src.size == (48, 32)
    got = [int((f.image[16, :, 2] > 128).sum()) for f in src]
    assert got == [4 + 4 * i for i in range(11)]
    cv2.imwrite(str(d / "frame11.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="frame11.png is 10x10"):
        list(open_source(d))
    (d / "frame11.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="cannot read image .*frame11.png"):
        list(open_source(d))
    e = tmp_path / "nothing"
    e.mkdir()
    with pytest.raises(InputError, match="no images"):
        open_source(e)


def test_array_source_validates():
    with pytest.raises(InputError, match="no frames"):
        ArraySource([])
    with pytest.raises(InputError, match="uint8 RGB"):
        ArraySource(np.zeros((2, 8, 8), np.uint8))
    src = ArraySource(np.zeros((3, 8, 8, 3), np.uint8), fps=10, timestamps=[0, 0.5, 0.7])
    assert [f.t for f in src] == [0, 0.5, 0.7]


def test_prefetch_keeps_order_raises_in_order_and_stops_early():
    import threading

    from signvla.sources import Frame, prefetch

    img = np.zeros((4, 4, 3), np.uint8)

    def gen(n, fail_at=None):
        for i in range(n):
            if i == fail_at:
                raise InputError(f"frame {i} is corrupt")
            yield Frame(img, i / 10, i)

    assert [f.index for f in prefetch(gen(20), depth=3)] == list(range(20))
    got = []
    with pytest.raises(InputError, match="frame 5 is corrupt"):
        for f in prefetch(gen(9, fail_at=5), depth=2):
            got.append(f.index)
    assert got == [0, 1, 2, 3, 4]  # everything before the error arrives first
    it = prefetch(gen(10_000), depth=2)
    next(it)
    it.close()  # the reader thread must not be left blocked on a full queue
    assert not [t for t in threading.enumerate() if t.name == "frame-prefetch" and t.is_alive()]


# ---- slot resolution (pure) -----------------------------------------------------------------

def test_anatomical_slot_table():
    # MediaPipe Hands labels assume a mirrored image: on a plain camera image they are swapped
    assert anatomical_slot("Left", mirrored=False) == RIGHT
    assert anatomical_slot("Right", mirrored=False) == LEFT
    assert anatomical_slot("Left", mirrored=True) == LEFT
    # Holistic names hands from the body pose: right as-is on a plain image
    assert anatomical_slot("Left", False, "anatomical") == LEFT
    assert anatomical_slot("Left", True, "anatomical") == RIGHT
    with pytest.raises(InputError, match="handedness label 'Up'"):
        anatomical_slot("Up", False)


def _hand_at(x):
    h = np.zeros((21, 3), np.float32)
    h[:, 0] = x
    h[:, 1] = 0.5
    return h


def test_assign_hands_unmirrors_and_resolves_collisions():
    r = assign_hands(["Right"], [0.9], [_hand_at(0.2)], [np.ones((21, 3))], mirrored=False)
    assert r.present.tolist() == [True, False] and r.score[0] == pytest.approx(0.9)
    assert r.landmarks[0, 0, 0] == pytest.approx(0.2) and r.world[0, 0, 0] == 1.0
    # a mirrored image: same label means the other hand, and x is stored un-mirrored
    r = assign_hands(["Right"], [0.9], [_hand_at(0.2)], [np.ones((21, 3))], mirrored=True)
    assert r.present.tolist() == [False, True]
    assert r.landmarks[1, 0, 0] == pytest.approx(0.8) and r.world[1, 0, 0] == -1.0
    # two hands with one label: the one on the image's left is the signer's right
    r = assign_hands(["Left", "Left"], [0.6, 0.9], [_hand_at(0.7), _hand_at(0.3)], None, False)
    assert r.present.all() and r.world is None
    assert r.landmarks[RIGHT, 0, 0] == pytest.approx(0.3)
    assert r.landmarks[LEFT, 0, 0] == pytest.approx(0.7)
    assert r.score.tolist() == pytest.approx([0.6, 0.9])


def test_sequence_pose_field_round_trip_and_mirror(tmp_path):
    t = 3
    pose = np.zeros((t, NUM_POSE_LANDMARKS, 4), np.float32)
    pose[:, 15] = [0.3, 0.5, 0.0, 1.0]  # LEFT_WRIST
    seq = LandmarkSequence.empty(t, pose=pose, image_size=(64, 48))
    back = LandmarkSequence.load(seq.save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.pose, pose)
    m = seq.mirrored()
    assert POSE_MIRROR[15] == 16
    np.testing.assert_allclose(m.pose[:, 16], [[0.7, 0.5, 0.0, 1.0]] * t)
    assert not m.pose[:, 15].any()
    with pytest.raises(InputError, match="pose must have shape"):
        LandmarkSequence.empty(t, pose=np.zeros((t, 5, 4)))
    old = LandmarkSequence.empty(2)  # files without a pose still load, pose None
    assert LandmarkSequence.load(old.save(tmp_path / "o.npz")).pose is None


# ---- real MediaPipe -------------------------------------------------------------------------

mp = pytest.importorskip("mediapipe", reason="mediapipe (the 'vision' extra) is not installed")
from signvla.landmarks.extractors import (  # noqa: E402
    ExtractorConfig,
    check_task_model,
    extractor_name,
    make_extractor,
)


@pytest.fixture(scope="module")
def hands():
    ex = make_extractor(ExtractorConfig(static_image_mode=True))
    yield ex
    ex.close()


@pytest.mark.mediapipe
def test_blank_and_noise_frames_give_no_hand(hands):
    rng = np.random.default_rng(0)
    for img in (np.zeros((240, 320, 3), np.uint8), np.full((120, 160, 3), 255, np.uint8),
                rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)):
        r = hands.process(img)
        assert not r.present.any() and not r.landmarks.any() and not r.score.any()
        assert r.world is not None and not r.world.any()


@pytest.mark.mediapipe
def test_drawn_left_hand_lands_in_slot_0_near_the_truth(hands):
    """A synthetic drawn LEFT hand (palm to an un-mirrored camera, thumb on the image's left):
    MediaPipe labels it "Right" (its selfie convention) and we store it in slot 0."""
    img, truth = draw_hands(hands=((LEFT, 320, 330, 90),))
    r = hands.process(img)
    assert r.present.tolist() == [True, False]
    assert 0.5 < r.score[0] <= 1.0
    assert np.abs(r.landmarks[0, :, :2] - truth[LEFT]).max() < 0.07
    w = r.world[0]
    assert 0.05 < np.linalg.norm(w[9] - w[0]) * 2 < 0.5  # metres: a hand-sized hand


@pytest.mark.mediapipe
def test_two_drawn_hands_fill_both_slots(hands):
    img, truth = draw_hands(hands=((LEFT, 420, 330, 80), (RIGHT, 220, 330, 80)))
    r = hands.process(img)
    assert r.present.all()
    for s in (LEFT, RIGHT):
        assert np.abs(r.landmarks[s, :, :2] - truth[s]).max() < 0.07


@pytest.mark.mediapipe
def test_mirrored_option_undoes_a_selfie_mirror():
    """The same hand seen through a mirror (np.fliplr) with mirrored=True gives the same slot
    and (un-mirrored) coordinates as the plain image with mirrored=False."""
    img, _ = draw_hands(hands=((LEFT, 320, 330, 90),))
    plain = make_extractor(ExtractorConfig(static_image_mode=True))
    mirror = make_extractor(ExtractorConfig(static_image_mode=True, mirrored=True))
    try:
        a = plain.process(img)
        b = mirror.process(np.ascontiguousarray(img[:, ::-1]))
        wrong = plain.process(np.ascontiguousarray(img[:, ::-1]))  # mirror, not declared
    finally:
        plain.close()
        mirror.close()
    assert a.present.tolist() == b.present.tolist() == [True, False]
    assert np.abs(a.landmarks[0, :, :2] - b.landmarks[0, :, :2]).max() < 0.04
    assert wrong.present.tolist() == [False, True]  # why the option exists
    assert extractor_name(ExtractorConfig(mirrored=True)) != extractor_name(ExtractorConfig())


@pytest.mark.mediapipe
def test_extract_clip_tracks_and_resets():
    ex = make_extractor("hands")
    try:
        clip = hand_clip(6, two_hands=True)
        seq = extract_clip(ArraySource(clip, fps=15, name="synthetic:two"), ex,
                           meta={"gloss": "TEST"})
        assert seq.hand_counts() == {"frames": 6, "hands0": 0, "hands1": 0, "hands2": 6}
        assert seq.fps == 15 and seq.source == "synthetic:two" and seq.image_size == (640, 480)
        assert seq.extractor.startswith("mediapipe-hands") and seq.meta == {"gloss": "TEST"}
        assert seq.world is not None and seq.world[:, 0].any()
        # the hands slide right: slot 0 (left hand) stays on the image's right
        assert (seq.landmarks[:, LEFT, 0, 0] > seq.landmarks[:, RIGHT, 0, 0]).all()
        assert seq.landmarks[-1, LEFT, 0, 0] > seq.landmarks[0, LEFT, 0, 0]
        blank = extract_clip(ArraySource(np.zeros((3, 120, 160, 3), np.uint8)), ex)
        assert blank.hand_counts()["hands0"] == 3  # no tracking leaks from the previous clip
    finally:
        ex.close()


class _ValueExtractor:
    """Each frame's "landmarks" are its pixel value: which frames an output frame came from."""

    name, has_world, has_pose = "test-value", False, False

    def process(self, rgb, timestamp_ms=None):
        from signvla.landmarks.base import FrameLandmarks

        lm = np.full((2, 21, 3), float(rgb[0, 0, 0]), np.float32)
        return FrameLandmarks(lm, np.ones(2, bool), np.ones(2, np.float32))

    def reset(self):
        pass

    def close(self):
        pass


def test_extract_clip_puts_a_variable_rate_clip_on_an_even_grid():
    """A phone's clip at 30 fps, then 15: the stored clip is an even 30 fps (the rate most of it
    was taken at), each frame where the signing was at that time; an even clip is as it was."""
    times = [k / 30 for k in range(30)] + [1 + k / 15 for k in range(15)]
    frames = np.zeros((45, 4, 4, 3), np.uint8)
    frames[..., 0] = np.round(np.array(times) * 100)[:, None, None]  # the value is 100 t
    seq = extract_clip(ArraySource(frames, fps=23.7, name="phone", timestamps=times),
                       _ValueExtractor())
    assert seq.fps == 30 and len(seq) == 59 and seq.meta["retimed"]["frames"] == 45
    assert np.allclose(seq.landmarks[:, 0, 0, 0], 100 * np.arange(59) / 30, atol=0.51)
    even = extract_clip(ArraySource(frames[:10], fps=30, name="even"), _ValueExtractor())
    assert even.fps == 30 and len(even) == 10 and "retimed" not in even.meta
    assert np.array_equal(even.landmarks[:, 0, 0, 0], frames[:10, 0, 0, 0])


class _InterruptedSource(ArraySource):
    """Frames, then Ctrl-C (what a live recording ends with)."""

    def __iter__(self):
        yield from super().__iter__()
        raise KeyboardInterrupt


@pytest.mark.mediapipe
@pytest.mark.parametrize("prefetch_frames", [0, 3])
def test_ctrl_c_ends_a_live_recording_without_losing_it(hands, prefetch_frames):
    src = _InterruptedSource(np.zeros((4, 60, 80, 3), np.uint8), name="webcam:0")
    seq = extract_clip(src, hands, prefetch_frames=prefetch_frames, stop_on_interrupt=True)
    assert len(seq) == 4 and seq.meta["interrupted"] is True
    with pytest.raises(KeyboardInterrupt):
        extract_clip(src, hands, prefetch_frames=prefetch_frames)


@pytest.mark.mediapipe
def test_holistic_runs_and_stores_pose():
    ex = make_extractor("holistic")
    try:
        seq = extract_clip(ArraySource(hand_clip(3)), ex)
    finally:
        ex.close()
    # no body in a drawn-hand frame: Holistic finds its hands via the pose, so none here
    assert seq.pose is not None and seq.pose.shape == (3, NUM_POSE_LANDMARKS, 4)
    assert seq.world is None and seq.extractor.startswith("mediapipe-holistic")
    assert seq.hand_counts()["frames"] == 3


def test_tasks_api_needs_a_task_file(tmp_path):
    with pytest.raises(InputError, match="--task-model"):
        ExtractorConfig(kind="tasks")
    with pytest.raises(InputError, match="task model not found"):
        check_task_model(str(tmp_path / "hand_landmarker.task"))
    (tmp_path / "fake.task").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a MediaPipe .task bundle"):
        check_task_model(str(tmp_path / "fake.task"))
    with pytest.raises(KeyError, match="choose one of: hands, holistic, tasks"):
        ExtractorConfig(kind="openpose")
    with pytest.raises(ValueError, match="model_complexity"):
        ExtractorConfig(model_complexity=2)


def _bundled_task(tmp_path: Path) -> Path:
    """A HandLandmarker .task in the upstream bundle layout (a zip holding hand_detector.tflite
    and hand_landmarks_detector.tflite), assembled from the palm-detection and hand-landmark
    models that ship inside the mediapipe wheel: a local stand-in for MediaPipe's download."""
    import zipfile

    mods = Path(mp.__file__).parent / "modules"
    parts = {"hand_detector.tflite": mods / "palm_detection" / "palm_detection_full.tflite",
             "hand_landmarks_detector.tflite": mods / "hand_landmark" / "hand_landmark_full.tflite"}
    if not all(f.is_file() for f in parts.values()):
        pytest.skip(f"this mediapipe wheel lacks the bundled hand models in {mods}")
    out = tmp_path / "bundled_hand_landmarker.task"
    with zipfile.ZipFile(out, "w") as z:
        for name, f in parts.items():
            z.write(f, name)
    return out


@pytest.mark.mediapipe
def test_tasks_api_agrees_with_legacy_hands_on_slots(tmp_path, hands):
    """The Tasks HandLandmarker names hands the other way round from legacy Hands (same model
    weights, same image); after our conventions both put every hand in the same slot."""
    task = _bundled_task(tmp_path)
    ex = make_extractor(ExtractorConfig(kind="tasks", task_model=str(task)))
    raw = mp.tasks.vision.HandLandmarker.create_from_options(mp.tasks.vision.HandLandmarkerOptions(
        base_options=mp.tasks.BaseOptions(model_asset_path=str(task)), num_hands=2))
    try:
        img, truth = draw_hands(hands=((LEFT, 320, 330, 90),))
        tasks_label = raw.detect(mp.Image(image_format=mp.ImageFormat.SRGB, data=img))
        legacy_label = hands._impl.process(img)
        assert tasks_label.handedness[0][0].category_name == "Left"
        assert legacy_label.multi_handedness[0].classification[0].label == "Right"
        one = extract_clip(ArraySource(hand_clip(4)), ex)
        assert one.present[:, LEFT].all() and not one.present[:, RIGHT].any()
        assert one.world is not None and one.world[:, LEFT].any()
        img2, truth2 = draw_hands(hands=((LEFT, 420, 330, 80), (RIGHT, 220, 330, 80)))
        ex.reset()
        a, b = hands.process(img2), ex.process(img2, 0)
        assert a.present.all() and b.present.all()
        for s in (LEFT, RIGHT):
            assert np.abs(b.landmarks[s, :, :2] - truth2[s]).max() < 0.07
    finally:
        ex.close()
        raw.close()


@pytest.mark.mediapipe
@pytest.mark.skipif(not os.environ.get("SIGNVLA_TASK_MODEL"),
                    reason="set SIGNVLA_TASK_MODEL=/path/hand_landmarker.task to run the Tasks API "
                           "(no .task file is bundled or downloaded)")
def test_tasks_api_with_a_real_task_file():
    ex = make_extractor(ExtractorConfig(kind="tasks", task_model=os.environ["SIGNVLA_TASK_MODEL"]))
    try:
        seq = extract_clip(ArraySource(hand_clip(4)), ex)
        assert seq.present[:, LEFT].all() and not seq.present[:, RIGHT].any()
    finally:
        ex.close()


@pytest.mark.mediapipe
def test_mediapipe_start_up_noise_stays_off_the_terminal():
    code = textwrap.dedent("""
        import numpy as np
        from signvla.landmarks.drawn_hand import hand_clip
        from signvla.landmarks.extractors import make_extractor
        from signvla.landmarks.base import extract_clip
        from signvla.sources import ArraySource
        ex = make_extractor("hands")
        for _ in range(2):  # a second clip restarts the graph, which logs again
            s = extract_clip(ArraySource(hand_clip(3)), ex)
        import sys; print("hands", int(s.present.sum()), file=sys.stderr)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("GLOG_minloglevel",
                                                             "SIGNVLA_MEDIAPIPE_LOGS")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=Path(__file__).parent, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "hands 3", r.stderr


@pytest.fixture(scope="module")
def synthetic_cup():
    """One rendered sign of the 3-D synthetic signer (issue 3's renderer: un-mirrored camera,
    body and both hands with known anatomy and landmarks), rendered once for the module."""
    synth = pytest.importorskip("signvla.data.synth.generate",
                                reason="the synthetic signer (issue 3) is not available")
    try:
        return synth.render_sign("CUP", signer=0, seed=0)
    except Exception as exc:  # no offscreen GL here: that is the renderer's business
        pytest.skip(f"synthetic signer cannot render here: {type(exc).__name__}: {exc}")


def _agreement(seq, truth, min_fraction):
    for s in (LEFT, RIGHT):
        want = truth.present[:, s]
        both = want & seq.present[:, s]
        assert both.sum() >= min_fraction * want.sum(), (s, both.sum(), want.sum())
        err = np.abs(seq.landmarks[both, s, :, :2] - truth.landmarks[both, s, :, :2]).max(axis=(1, 2))
        assert np.median(err) < 0.05, (s, np.median(err))
    wrong = seq.present & ~truth.present
    assert wrong.sum() <= 0.1 * len(seq)


@pytest.mark.mediapipe
@pytest.mark.sim
@pytest.mark.slow
def test_hands_slots_match_the_synthetic_signers_ground_truth(synthetic_cup):
    """Real MediaPipe Hands + our slot resolution put each detected hand of the rendered signer
    in the slot of the hand it is (selfie labels swapped for the un-mirrored camera)."""
    frames, truth = synthetic_cup
    ex = make_extractor("hands")
    try:
        seq = extract_clip(ArraySource(frames, fps=truth.fps, name="synthetic:CUP"), ex)
    finally:
        ex.close()
    _agreement(seq, truth, 0.8)


def _portrait():
    """A real photograph of a person facing the camera, un-mirrored: matplotlib's sample
    grace_hopper.jpg (hands not in view)."""
    mpl = pytest.importorskip("matplotlib", reason="matplotlib (its sample photo) is not installed")
    path = Path(mpl.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    if not path.is_file():
        pytest.skip(f"matplotlib's sample photo is missing: {path}")
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.mark.mediapipe
def test_holistic_body_left_is_the_persons_left_on_a_real_photo():
    """Holistic takes its hands from the pose's LEFT/RIGHT wrists. On a real, un-mirrored
    photo the pose's LEFT eye/ear/shoulder are on the image's right: the person's own left,
    which is why Holistic's hands are not swapped. Through a mirror (--mirrored) the stored
    pose comes back un-mirrored. (The synthetic signer's featureless mannequin is no test of
    this: the pose model cannot tell its front from its back.)"""
    img = _portrait()
    plain = make_extractor(ExtractorConfig(kind="holistic", static_image_mode=True))
    mirror = make_extractor(ExtractorConfig(kind="holistic", static_image_mode=True,
                                            mirrored=True))
    try:
        a = plain.process(img).pose
        b = mirror.process(np.ascontiguousarray(img[:, ::-1])).pose
    finally:
        plain.close()
        mirror.close()
    for left, right in ((2, 5), (7, 8), (11, 12)):  # eyes, ears, shoulders
        assert a[left, 3] > 0.5 and a[right, 3] > 0.5
        assert a[left, 0] > a[right, 0] + 0.05
        assert abs(b[left, 0] - a[left, 0]) < 0.06 and abs(b[right, 0] - a[right, 0]) < 0.06
