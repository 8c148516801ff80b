"""Any camera frame rate reaches the recognizer on its 30 Hz grid.

The window and the buffer count frames at the rate the models were trained at; a 15 fps webcam
or a 60 fps phone video must read like the same signing at 30 (docs/streaming.md, "Any frame
rate"). Properties: at the grid's rate the adapter is the identity, frame for frame; a 60 fps
capture of 30 fps frames reads exactly as those frames; resampling round-trips.
"""

from __future__ import annotations

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.landmarks.sequence import LandmarkSequence

COMMAND = "PICK BUTTER PUT IN BASKET YES"
WANT = "pick up the butter and place it in the basket"


def _seq(n: int = 9, fps: float = 30.0) -> LandmarkSequence:
    rng = np.random.default_rng(0)
    lm = rng.random((n, 2, 21, 3)).astype(np.float32)
    present = np.ones((n, 2), bool)
    present[3, 0] = False  # hand 0 lost for one frame
    return LandmarkSequence(lm, present, rng.random((n, 2)).astype(np.float32),
                            rng.random((n, 2, 21, 3)).astype(np.float32), fps, "test",
                            image_size=(640, 480))


def test_at_fps_samples_a_camera_of_another_rate():
    s = _seq()
    same = s.at_fps(30)
    assert np.array_equal(same.landmarks, s.landmarks) and same is not s
    half = s.at_fps(15)  # every other frame, exactly
    assert half.fps == 15 and len(half) == 5
    assert np.array_equal(half.landmarks, s.landmarks[::2])
    assert np.array_equal(half.present, s.present[::2])
    double = s.at_fps(60)
    assert len(double) == 17 and double.image_size == s.image_size
    assert double.meta["resampled_from_fps"] == 30
    # between two frames where a hand is seen in both: the mean; seen in one: the nearer frame's
    assert np.allclose(double.landmarks[1], 0.5 * (s.landmarks[0] + s.landmarks[1]))
    assert np.allclose(double.world[1], 0.5 * (s.world[0] + s.world[1]))
    assert double.present[5].tolist() == [False, True]  # halfway 2 -> 3: a tie goes to 3
    assert np.allclose(double.landmarks[5, 1], 0.5 * (s.landmarks[2, 1] + s.landmarks[3, 1]))
    assert double.present[6].tolist() == [False, True]  # frame 3 itself: hand 0 absent
    assert double.present[7].tolist() == [True, True]  # halfway 3 -> 4: frame 4's hand 0
    assert np.array_equal(double.landmarks[7, 0], s.landmarks[4, 0])
    back = double.at_fps(30)  # the round trip gives the original frames back, bit for bit
    for name in ("landmarks", "present", "score", "world"):
        assert np.array_equal(getattr(back, name), getattr(s, name)), name
    assert len(s.at_fps(7.5)) == 3  # 0, 0.133, 0.267 s of a 0.267 s clip
    for bad in (0, -5, float("nan"), "30", True):
        with pytest.raises(InputError, match="fps must be a number"):
            s.at_fps(bad)


def test_rate_adapter_rejects_a_bad_grid():
    from signvla.stream.rate import RateAdapter

    for bad in (0, 500, "30", True):
        with pytest.raises(InputError, match="grid's frame rate"):
            RateAdapter(object(), bad)
    with pytest.raises(InputError, match="max_gap_s"):
        RateAdapter(object(), 30, 0)


@pytest.fixture(scope="module")
def signs():
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.recognition.predict import load_recognizer

    return load_recognizer("signs", threads=1)


@pytest.fixture(scope="module")
def stream30():
    from signvla.data.synth import generate_stream

    return generate_stream(COMMAND, signer=100, seed=0, noise="mediapipe").truth


def _read(rec, seq, grid: bool, frames=None):
    from signvla.landmarks.base import FrameLandmarks
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.rate import RateAdapter
    from signvla.stream.stabilizer import get_preset

    pipe = SignPipeline(None, rec, get_preset("live"), ControlSession("object"), aspect=seq.aspect)
    feed = RateAdapter(pipe) if grid else pipe
    for i in (range(len(seq)) if frames is None else frames):
        feed.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i], seq.score[i]),
                               i / seq.fps)
    return pipe, feed


def test_at_the_grid_rate_the_adapter_is_the_identity(signs, stream30):
    bare, _ = _read(signs, stream30, grid=False)
    pipe, feed = _read(signs, stream30, grid=True)
    assert feed.camera_frames == pipe.frames == bare.frames == len(stream30)
    assert np.array_equal(np.stack(pipe.probs), np.stack(bare.probs))
    assert pipe.prob_times == bare.prob_times
    assert [c.to_dict() for c in pipe.commits] == [c.to_dict() for c in bare.commits]
    assert pipe.session.current.instruction == WANT


def test_a_60fps_capture_reads_as_its_30fps_frames(signs, stream30):
    """Every other frame of a 60 fps stream made from 30 fps frames *is* one of them: the
    adapter hands exactly those to the model, at their times."""
    bare, _ = _read(signs, stream30, grid=False)
    seq60 = stream30.at_fps(60)
    pipe, feed = _read(signs, seq60, grid=True)
    assert feed.camera_frames == len(seq60) == 2 * len(stream30) - 1
    assert pipe.frames == len(stream30)
    assert np.array_equal(np.stack(pipe.probs), np.stack(bare.probs))
    assert np.allclose(pipe.prob_times, bare.prob_times, atol=1e-9)
    assert [c.gloss for c in pipe.commits] == [c.gloss for c in bare.commits]
    assert feed.summary()["camera_frames"] == len(seq60) and feed.summary()["grid_fps"] == 30


def test_frames_a_busy_machine_drops_are_filled_on_the_grid(signs, stream30):
    """A webcam whose frames are dropped when the sign side falls behind (a third of them
    here, at random) still gives the model every grid step, and the command is read."""
    keep = np.sort(np.random.default_rng(3).choice(len(stream30), len(stream30) * 2 // 3,
                                                   replace=False))
    keep = np.unique(np.r_[0, keep])
    pipe, feed = _read(signs, stream30, grid=True, frames=keep)
    assert feed.camera_frames == len(keep)
    assert pipe.frames == keep[-1] + 1  # one grid step per 1/30 s of the stream's span
    assert pipe.session.current is not None and pipe.session.current.instruction == WANT


def test_build_pipeline_puts_every_live_driver_on_the_grid(signs, stream30):
    from signvla.app.pipeline import build_pipeline
    from signvla.stream.live import SignPipeline
    from signvla.stream.rate import RateAdapter

    pipe = build_pipeline("signs", "object", "live", "yes", extractor=False)
    assert isinstance(pipe, RateAdapter) and pipe.fps == 30.0
    pipe.process_sequence(stream30.at_fps(15))  # through the grid, not around it
    assert pipe.camera_frames == (len(stream30) + 1) // 2 and pipe.frames == len(stream30)
    bare = build_pipeline("signs", "object", "live", "yes", extractor=False, grid_fps=None)
    assert isinstance(bare, SignPipeline)


def test_retimed_puts_frames_taken_at_uneven_times_on_a_grid():
    s = _seq(5)
    times = [0.0, 0.1, 0.2, 0.3, 0.5]  # 10 fps, then a dropped frame (median interval 0.1 s)
    r = s.retimed(times)
    assert r.fps == 10 and len(r) == 6 and r.meta["retimed"] == {"frames": 5, "span_s": 0.5}
    assert np.array_equal(r.landmarks[[0, 1, 2, 3, 5]], s.landmarks)  # on a frame: that frame
    assert np.allclose(r.landmarks[4, 1], 0.5 * (s.landmarks[3, 1] + s.landmarks[4, 1]))
    assert len(s.retimed(times, fps=20)) == 11
    with pytest.raises(InputError, match="times: 4 for a clip of 5 frames"):
        s.retimed(times[:4])
    with pytest.raises(InputError, match=r"increasing; not at frames \[2\]"):
        s.retimed([0.0, 0.1, 0.1, 0.2, 0.3])
