"""Streaming recognition equals batch recognition; the live pipeline replays exactly."""

from __future__ import annotations

import time

import numpy as np
import pytest

from signvla.features import FEATURES_V1
from signvla.landmarks.base import FrameLandmarks
from signvla.recognition.sequence import to_window
from signvla.stream.live import SignPipeline
from signvla.stream.recognizer import StreamConfig, StreamingRecognizer
from signvla.stream.stabilizer import StabilizerConfig, replay
from signvla.stream.timing import StageTimer
from signvla.vocab import get_vocabulary

torch = pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")


@pytest.fixture(scope="module")
def recognizer():
    from signvla.recognition.models import ModelConfig, build_model
    from signvla.recognition.predict import TorchRecognizer

    vocab = get_vocabulary("commands+idle")
    torch.manual_seed(0)
    model = build_model(ModelConfig(num_classes=len(vocab), hidden=16, attn_dim=8))
    return TorchRecognizer(model, vocab, 32)


def _walk(n: int, seed: int = 0, drop: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    base = rng.uniform(0.3, 0.7, (1, 2, 21, 3))
    lm = base + np.cumsum(rng.normal(0, 0.005, (n, 2, 21, 3)), axis=0)
    present = np.ones((n, 2), bool)
    present[:, 0] = rng.random(n) > 0.3
    for i in drop:
        present[i] = False
    return lm.astype(np.float32), present


def test_streaming_probabilities_equal_batch_windows(recognizer):
    lm, present = _walk(45, drop=(10, 11))
    sr = StreamingRecognizer(recognizer, StreamConfig(min_frames=4, no_hands_is_idle=False),
                             aspect=4 / 3)
    feats = FEATURES_V1.compute(lm, present, aspect=4 / 3)
    for i in range(len(lm)):
        p = sr.push(lm[i], present[i])
        if i + 1 < 4:
            assert p is None
            continue
        window, mask = to_window(feats[max(0, i + 1 - 32): i + 1])
        np.testing.assert_allclose(p, recognizer.predict_proba(window, mask), atol=1e-6)


def test_stride_runs_the_model_every_nth_frame(recognizer):
    lm, present = _walk(20)
    sr = StreamingRecognizer(recognizer, StreamConfig(stride=3, min_frames=5))
    ran = [i for i in range(20) if sr.push(lm[i], present[i]) is not None]
    assert ran == [4, 7, 10, 13, 16, 19]


def test_no_hands_reads_as_idle_without_calling_the_model(recognizer):
    sr = StreamingRecognizer(recognizer, StreamConfig(min_frames=2, idle_after=3))
    z = np.zeros((2, 21, 3), np.float32)
    outs = [sr.push(z, np.zeros(2, bool)) for _ in range(5)]
    idle = recognizer.vocab.idle_index
    assert outs[0] is None
    assert outs[1] is not None and outs[1][idle] < 1.0  # only 2 empty frames: the model ran
    for p in outs[2:]:
        assert p[idle] == 1.0 and p.sum() == 1.0


def test_config_is_validated(recognizer):
    with pytest.raises(ValueError, match="stride"):
        StreamConfig(stride=0)
    with pytest.raises(ValueError, match="exceeds the model window"):
        StreamingRecognizer(recognizer, StreamConfig(min_frames=40))


def test_pipeline_replay_gives_the_online_commits(recognizer):
    """Whatever the (here untrained) model says, replaying its recorded stream through a fresh
    buffer reproduces the online commits exactly."""
    lm, present = _walk(120, seed=3)
    cfg = StabilizerConfig(threshold=0.0, consecutive=2, cooldown=3)
    pipe = SignPipeline(None, recognizer, cfg, stream=StreamConfig(min_frames=4))
    for i in range(len(lm)):
        pipe.process_landmarks(FrameLandmarks(lm[i], present[i], present[i].astype(np.float32)),
                               i / 30)
    stream = pipe.probability_stream()
    assert len(stream) == 120 - 3
    again = replay(stream, cfg)
    assert again, "the test stream should commit something"
    assert [(c.gloss, c.t) for c in again] == [(c.gloss, c.t) for c in pipe.commits]
    # commits are reported at stream frame numbers (the buffer saw 3 frames fewer)
    assert [c.frame for c in pipe.commits] == [c.frame + 3 for c in again]
    s = pipe.summary()
    assert s["frames"] == 120 and {"features", "model", "buffer"} <= set(s["timing"])


def test_stage_timer_percentiles():
    t = StageTimer()
    for ms in range(1, 101):
        t.add("x", float(ms))
    s = t.summary()["x"]
    assert s["count"] == 100 and s["p50_ms"] == pytest.approx(50.5) and s["p95_ms"] == pytest.approx(95.05)


def test_stream_imports_nothing_from_language_or_later_stages():
    """The sign side comes before the language stage: no module under signvla/stream imports
    (even lazily, inside a function) language, policy, sim, rollout, app, doctor or cli."""
    import ast
    from pathlib import Path

    import signvla.stream

    later = ("language", "policy", "sim", "rollout", "app", "doctor", "cli")
    files = sorted(Path(signvla.stream.__file__).parent.glob("*.py"))
    assert len(files) >= 6, files
    bad = []
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                # `from signvla import language` names the stage in the imported names
                names = [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            bad += [f"{f.name}: {n}" for n in names
                    if n.startswith("signvla.") and n.split(".")[1] in later]
    assert not bad, bad


# -- the pipelined sign side (issue 22): threads change nothing but the speed -------------------

class _WalkExtractor:
    """A landmark extractor stand-in for failure injection: the random walk's landmarks, frame
    by frame, raising on frame ``fail_at``."""

    def __init__(self, n: int, fail_at: int | None = None) -> None:
        self.lm, self.present = _walk(n, seed=5)
        self.fail_at = fail_at
        self.i = 0

    def process(self, rgb, timestamp_ms=None) -> FrameLandmarks:
        i, self.i = self.i, self.i + 1
        if i == self.fail_at:
            raise RuntimeError(f"extractor crashed on frame {i}")
        return FrameLandmarks(self.lm[i], self.present[i], self.present[i].astype(np.float32))

    def reset(self) -> None:
        self.i = 0

    def close(self) -> None:
        pass


def _frames(n: int):
    from signvla.sources import Frame

    img = np.zeros((8, 8, 3), np.uint8)
    return [Frame(img, i / 30, i) for i in range(n)]


def _sign_threads() -> list[str]:
    import threading

    return [t.name for t in threading.enumerate()
            if t.name in ("sign-decode", "sign-landmarks") and t.is_alive()]


def test_pipeline_config_is_validated():
    from signvla.stream.pipelining import PipelineConfig

    for bad in ({"queue_size": 0}, {"queue_size": 1.5}, {"pipelined": "yes"},
                {"drop_oldest": 1}, {"decode_thread": "auto"}, {"gil_switch_ms": 0},
                {"gil_switch_ms": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PipelineConfig(**bad)
    assert PipelineConfig.for_source(type("S", (), {"name": "webcam:0"})()).drop_oldest
    assert not PipelineConfig.for_source(type("S", (), {"name": "clip.mp4"})()).drop_oldest


def test_switch_interval_is_held_while_pipelined_runs_iterate_and_restored(recognizer):
    """Two overlapping runs (the web app's sessions): the shortest asked-for interval holds while
    any runs; Python's own comes back when the last one ends, also after breaking out."""
    import sys

    from signvla.stream.pipelining import PipelineConfig

    before = sys.getswitchinterval()
    a = SignPipeline(_WalkExtractor(50), recognizer, StabilizerConfig(),
                     stream=StreamConfig(min_frames=4))
    b = SignPipeline(_WalkExtractor(50), recognizer, StabilizerConfig(),
                     stream=StreamConfig(min_frames=4))
    seen = []
    with a.run(_frames(50), PipelineConfig(gil_switch_ms=2.0)) as ra:
        for fa, _ in ra:
            if fa.index == 3:
                seen.append(sys.getswitchinterval())
                with b.run(_frames(50), PipelineConfig(gil_switch_ms=0.5)) as rb:
                    for fb, _ in rb:
                        if fb.index == 2:
                            seen.append(sys.getswitchinterval())
                            break
                seen.append(sys.getswitchinterval())
    assert seen == pytest.approx([0.002, 0.0005, 0.002])
    assert sys.getswitchinterval() == pytest.approx(before)
    a.reset()
    with a.run(_frames(10), PipelineConfig(pipelined=False)) as rs:  # sequential: untouched
        for _ in rs:
            assert sys.getswitchinterval() == pytest.approx(before)


def test_a_crash_in_the_landmark_thread_is_raised_in_the_consumer(recognizer):
    """The extractor raising on frame 7 of 40 on the landmark thread: the caller gets frames
    0..6, then that very exception (with a note naming the thread), no hang, no thread left."""
    import threading

    from signvla.stream.pipelining import LOSSLESS

    pipe = SignPipeline(_WalkExtractor(40, fail_at=7), recognizer, StabilizerConfig(),
                        stream=StreamConfig(min_frames=4))
    got: list[int] = []
    caught: list[BaseException] = []

    def consume():
        try:
            with pipe.run(_frames(40), LOSSLESS) as run:
                for _frame, out in run:
                    got.append(out.index)
        except RuntimeError as exc:
            caught.append(exc)

    th = threading.Thread(target=consume, daemon=True)
    th.start()
    th.join(timeout=120)  # a guard against a hang, not a speed check
    assert not th.is_alive(), "the consumer hung after the landmark thread crashed"
    assert got == list(range(7))
    assert len(caught) == 1 and "crashed on frame 7" in str(caught[0])
    assert any("sign-landmarks" in n for n in getattr(caught[0], "__notes__", []))
    assert not _sign_threads()


def test_a_decode_error_is_raised_in_the_consumer_in_order(recognizer):
    """A source that fails on frame 5 (a corrupt video) read on the decode thread: the error
    reaches the caller through the landmark thread, after frames 0..4."""
    from signvla.errors import InputError
    from signvla.stream.pipelining import PipelineConfig

    def source():
        for f in _frames(12):
            if f.index == 5:
                raise InputError("clip.mp4: frame 5 is corrupt")
            yield f

    pipe = SignPipeline(_WalkExtractor(12), recognizer, StabilizerConfig(),
                        stream=StreamConfig(min_frames=4))
    got = []
    with (pytest.raises(InputError, match="frame 5 is corrupt"),
          pipe.run(source(), PipelineConfig(decode_thread=True)) as run):
        for frame, _ in run:
            got.append(frame.index)
    assert got == [0, 1, 2, 3, 4]
    assert not _sign_threads()


def test_leaving_a_run_early_stops_its_threads(recognizer):
    from signvla.stream.pipelining import PipelineConfig

    pipe = SignPipeline(_WalkExtractor(200), recognizer, StabilizerConfig(),
                        stream=StreamConfig(min_frames=4))
    with pipe.run(_frames(200), PipelineConfig(decode_thread=True)) as run:
        for frame, _ in run:
            if frame.index == 10:
                break
    assert not _sign_threads()
    assert pipe.frames == 11 and pipe.summary()["pipeline"]["frames_done"] == 11


def test_background_iterator_drop_oldest_keeps_the_newest_and_counts():
    """A consumer that does not take anything until 50 items were produced into a 3-deep
    queue: the oldest 47 are dropped and counted, the last 3 (the newest) arrive in order."""
    import threading

    from signvla.sources import BackgroundIterator

    done = threading.Event()

    def items():
        yield from range(50)
        done.set()

    with BackgroundIterator(items(), depth=3, drop_oldest=True, name="test-drop") as it:
        assert done.wait(60)
        got = list(it)
    assert got == [47, 48, 49] and it.dropped == 47 and it.produced == 50


@pytest.fixture(scope="module")
def signer_clip(tmp_path_factory):
    """A short rendered SYNTHETIC-signer clip (signer 100 signs YES), in memory and as an MP4."""
    pytest.importorskip("mediapipe", reason="runs the real MediaPipe Hands (extra 'mediapipe')")
    from signvla.data.synth import generate_stream, write_mp4
    from signvla.sources import Frame

    st = generate_stream("YES", signer=100, seed=0, render=True)
    fps = float(st.truth.fps)
    clip = write_mp4(st.frames, tmp_path_factory.mktemp("clip") / "yes.mp4", fps)
    return [Frame(f, i / fps, i) for i, f in enumerate(st.frames)], clip


def _real_pipeline(aspect: float):
    from signvla.app.pipeline import build_pipeline

    return build_pipeline("signs", "object", "live", "yes", aspect=aspect)


def _trace(pipe, outs):
    return {
        "index": [o.index for o in outs], "t": [o.t for o in outs],
        "landmarks": np.stack([o.hands.landmarks for o in outs]),
        "present": np.stack([o.hands.present for o in outs]),
        "probs": [None if o.probs is None else o.probs.tolist() for o in outs],
        "commits": [c.to_dict() for c in pipe.commits],
        "events": pipe.summary()["events"],
    }


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.parametrize("from_file", [False, True], ids=["memory", "video-file"])
def test_pipelined_run_equals_the_sequential_run_on_real_mediapipe(signer_clip, from_file):
    """The real MediaPipe on a rendered clip, once with every stage on one thread and once
    pipelined (landmark thread; for the file also a decode thread): the same frames in the same
    order with the same timestamps, bit-identical landmarks and probabilities, the same commits
    and session events."""
    from signvla.sources import VideoFileSource
    from signvla.stream.pipelining import LOSSLESS, SEQUENTIAL

    frames, clip = signer_clip
    h, w = frames[0].image.shape[:2]
    traces = []
    for config in (SEQUENTIAL, LOSSLESS):
        pipe = _real_pipeline(w / h)
        src = VideoFileSource(clip) if from_file else frames
        try:
            with pipe.run(src, config) as run:
                outs = [out for _, out in run]
        finally:
            pipe.extractor.close()
        st = run.stats()
        assert st["pipelined"] is config.pipelined and st["decode_thread"] is (
            config.pipelined and from_file)
        assert st["frames_done"] == st["frames_read"] == len(frames) and st["dropped_total"] == 0
        traces.append(_trace(pipe, outs))
    seq, par = traces
    assert seq["index"] == par["index"] == list(range(len(frames)))
    assert seq["t"] == par["t"] == [f.t for f in frames]
    np.testing.assert_array_equal(seq["landmarks"], par["landmarks"])
    np.testing.assert_array_equal(seq["present"], par["present"])
    assert seq["probs"] == par["probs"]
    assert seq["commits"] == par["commits"] and seq["events"] == par["events"]
    assert [c["gloss"] for c in seq["commits"]] == ["YES"]  # the clip reads as what was signed


@pytest.mark.slow
@pytest.mark.mediapipe
def test_backpressure_drops_the_oldest_frames_and_counts_them(signer_clip):
    """A consumer that falls behind (it stalls on its first frame until the landmark thread
    has had to drop one): with ``drop_oldest`` the dropped frames are counted in the run's stats
    and the pipeline summary; what arrives is in order, with its own timestamps, newest last;
    and the model still gets one step per 1/30 s (the rate adapter interpolates the gap)."""
    from signvla.stream.pipelining import PipelineConfig

    frames, _ = signer_clip
    h, w = frames[0].image.shape[:2]
    pipe = _real_pipeline(w / h)
    got = []
    try:
        with pipe.run(frames, PipelineConfig(queue_size=2, drop_oldest=True)) as run:
            for frame, out in run:
                if not got:  # a stalled consumer: wait for the first drop (60 s at most)
                    for _ in range(600):
                        if run.stats()["dropped_total"]:
                            break
                        time.sleep(0.1)
                got.append((frame.index, frame.t, out.t))
    finally:
        pipe.extractor.close()
    st = run.stats()
    idx = [g[0] for g in got]
    assert st["dropped"]["landmarks"] >= 1 and st["dropped_total"] == len(frames) - len(got)
    assert st["frames_read"] == len(frames) and st["frames_done"] == len(got) == pipe.camera_frames
    assert idx == sorted(set(idx)) and idx[0] == 0 and idx[-1] == len(frames) - 1
    # the rate adapter fills the time the dropped frames covered: the model saw every grid step
    assert pipe.frames == len(frames)
    assert all(t == frames[i].t == o for i, t, o in got)
    assert pipe.summary()["pipeline"]["dropped_total"] == st["dropped_total"]


def test_stream_cli_replays_a_landmark_recording_like_the_pipeline(tmp_path, capsys):
    """`signvla stream --source FILE` for landmarks another tool wrote (.npz, .pose here): no
    MediaPipe, the same commits and instruction as the live pipeline on the same landmarks;
    with --left-handed on the mirror image, the same again; --out is refused (no frames)."""
    import json

    from signvla.app.pipeline import build_pipeline
    from signvla.cli import main
    from signvla.data.synth import generate_stream
    from signvla.landmarks.pose_format import write_pose

    seq = generate_stream("PICK BUTTER PUT IN BASKET YES", signer=106, seed=0,
                          noise="mediapipe").truth
    seq.save(tmp_path / "s.npz")
    write_pose(seq, tmp_path / "s.pose")
    seq.mirrored().save(tmp_path / "lefty.npz")
    pipe = build_pipeline("signs", "object", "live", "yes", extractor=False)
    assert pipe.extractor is None
    pipe.process_sequence(seq)
    want = [c.gloss for c in pipe.commits]
    assert want[-1] == "YES"
    got = {}
    for name, extra in (("s.npz", []), ("s.pose", []), ("lefty.npz", ["--left-handed"])):
        assert main(["stream", "--source", str(tmp_path / name), "--headless", "--json",
                     *extra]) == 0
        lines = capsys.readouterr().out.strip().splitlines()
        got[name] = json.loads(lines[-1])
        commits = [json.loads(x)["gloss"] for x in lines[:-1]]
        assert commits == got[name]["glosses"], name
    assert got["s.npz"]["glosses"] == want
    assert {tuple(g["glosses"]) for g in got.values()} == {tuple(want)}
    assert got["s.npz"]["instruction"] == "pick up the butter and place it in the basket"
    assert main(["stream", "--source", str(tmp_path / "s.npz"), "--out", str(tmp_path / "a.mp4"),
                 "--json"]) == 1
    assert "holds landmarks, no frames to draw on" in json.loads(capsys.readouterr().out)["error"]


def test_stream_cli_reads_a_60fps_recording_on_the_30hz_grid(tmp_path, capsys):
    """A 60 fps landmark file made from 30 fps frames streams as those frames: the same commits
    and instruction, 2n - 1 camera frames on n grid frames, and the start line says so."""
    import json

    from signvla.cli import main
    from signvla.data.synth import generate_stream

    seq = generate_stream("PICK BUTTER PUT IN BASKET YES", signer=106, seed=0,
                          noise="mediapipe").truth
    seq.save(tmp_path / "s30.npz")
    seq.at_fps(60).save(tmp_path / "s60.npz")
    got = {}
    for name in ("s30.npz", "s60.npz"):
        assert main(["stream", "--source", str(tmp_path / name), "--headless", "--json"]) == 0
        cap = capsys.readouterr()
        got[name] = json.loads(cap.out.strip().splitlines()[-1])
        got[name]["stderr"] = cap.err
    a, b = got["s30.npz"], got["s60.npz"]
    assert b["glosses"] == a["glosses"] and a["glosses"][-1] == "YES"
    assert b["instruction"] == a["instruction"] == "pick up the butter and place it in the basket"
    assert a["camera_frames"] == a["frames"] == len(seq) and a["grid_fps"] == 30
    assert b["camera_frames"] == 2 * len(seq) - 1 and b["frames"] == len(seq)
    assert "@ 60 fps, resampled to the model's 30 Hz" in b["stderr"]
    assert "resampled" not in a["stderr"]


def test_stream_cli_fps_says_what_rate_a_file_is(tmp_path, capsys):
    """--fps tells the rate of a file that does not carry one (an image folder, per-frame
    .npy) or carries a wrong one: a 30 fps recording declared as 60 fps spans half the time,
    so the model's grid gets about half as many frames."""
    import json

    from signvla.cli import main
    from signvla.data.synth import generate_stream

    seq = generate_stream("YES", signer=106, seed=0, noise="mediapipe").truth
    seq.save(tmp_path / "s.npz")
    assert main(["stream", "--source", str(tmp_path / "s.npz"), "--headless", "--json",
                 "--fps", "60"]) == 0
    cap = capsys.readouterr()
    r = json.loads(cap.out.strip().splitlines()[-1])
    assert r["camera_frames"] == len(seq) and r["frames"] == (len(seq) - 1) // 2 + 1
    assert "@ 60 fps, resampled to the model's 30 Hz" in cap.err
