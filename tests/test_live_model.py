"""The embedded live recognizer ("signs") end to end at the landmark level: held-out SYNTHETIC
signers (ids >= 100, never in training) sign whole commands with MediaPipe-like tracking noise;
the sliding-window model, the live buffer and the YES session must yield the right instruction,
and must never confirm a wrong one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")

REPO = Path(__file__).resolve().parents[1]
CASES = [
    ("object", "PICK BUTTER PUT IN BASKET", "pick up the butter and place it in the basket"),
    ("object", "PICK MILK PUT IN BASKET", "pick up the milk and place it in the basket"),
    ("object", "PICK CREAM CHEESE PUT IN BASKET",
     "pick up the cream cheese and place it in the basket"),
    ("goal", "PUT BOWL ON PLATE", "put the bowl on the plate"),
    ("goal", "MOVE APPLE LEFT", "move the apple to the left"),
    ("goal", "PUT CUP IN BOX", "put the cup in the box"),
]
SIGNERS = (100, 101)


def _read(rec, scene: str, text: str, signer: int):
    from signvla.data.synth import generate_stream
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    seq = generate_stream(f"{text} YES", signer=signer, seed=0, noise="mediapipe").truth
    pipe = SignPipeline(None, rec, get_preset("live"), ControlSession(scene), aspect=seq.aspect)
    pipe.process_sequence(seq)
    cur = pipe.session.current
    return [c.gloss for c in pipe.commits], (cur.instruction if cur else None)


@pytest.mark.slow
def test_live_model_reads_commands_of_unseen_signers_and_never_confirms_a_wrong_one():
    from signvla.recognition.predict import load_recognizer

    rec = load_recognizer("signs", threads=1)
    assert rec.vocab.name == "signs+idle" and rec.window == 32
    right, wrong, lines = 0, [], []
    for scene, text, want in CASES:
        for signer in SIGNERS:
            glosses, got = _read(rec, scene, text, signer)
            lines.append(f"{signer} {text!r} -> {' '.join(glosses)!r} -> {got!r}")
            if got == want:
                right += 1
            elif got is not None:
                wrong.append(lines[-1])
    report = "\n".join(lines)
    assert not wrong, f"a wrong instruction was confirmed:\n{report}"
    # Measured when the checkpoint was made (2026-12-17, trained with real clips too): 12 of
    # 12 (the synthetic-only model before it: 9). Fewer than 10 is a regression.
    assert right >= 10, report


def _read_at(rec, scene: str, text: str, signer: int, fps: float, grid: bool, noise_seed: int):
    """A test command sampled as a camera at ``fps`` would (clean truth resampled, then
    tracking noise at that rate), through the rate adapter (``grid``) or frames as they come."""
    from signvla.data.synth import generate_stream
    from signvla.data.synth.variation import apply_tracking_noise, get_noise
    from signvla.landmarks.base import FrameLandmarks
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.rate import RateAdapter
    from signvla.stream.stabilizer import get_preset

    t = generate_stream(f"{text} YES", signer=signer, seed=0, noise=None).truth.at_fps(fps)
    lm, pr, _, sc = apply_tracking_noise(t.landmarks, t.present, t.world,
                                         get_noise("mediapipe"), np.random.default_rng(noise_seed))
    pipe = SignPipeline(None, rec, get_preset("live"), ControlSession(scene), aspect=t.aspect)
    feed = RateAdapter(pipe) if grid else pipe
    for i in range(len(lm)):
        feed.process_landmarks(FrameLandmarks(lm[i], pr[i], sc[i]), i / fps)
    cur = pipe.session.current
    return [c.gloss for c in pipe.commits], (cur.instruction if cur else None)


@pytest.mark.slow
@pytest.mark.parametrize("fps", [12, 15, 60])
def test_live_model_reads_commands_at_other_camera_rates(fps):
    """The commands above by held-out signers 100 and 101, captured at ``fps``, through the rate
    adapter every live driver has (docs/streaming.md, "Any frame rate"): read about as at 30
    fps, never a wrong instruction."""
    from signvla.recognition.predict import load_recognizer

    rec = load_recognizer("signs", threads=1)
    right, lines, wrong = 0, [], []
    for n, (scene, text, want) in enumerate(CASES):
        for signer in SIGNERS:
            glosses, got = _read_at(rec, scene, text, signer, fps, True, n)
            lines.append(f"{signer} {text!r} at {fps} fps -> {' '.join(glosses)!r} -> {got!r}")
            right += got == want
            if got is not None and got != want:
                wrong.append(lines[-1])
    report = "\n".join(lines)
    assert not wrong, f"a wrong instruction was confirmed:\n{report}"
    # Measured 2026-12-24 with the shipped `signs`: 9, 10 and 11 of 12 at 12, 15 and 60 fps
    # (11 at 30 with this noise); frames fed as they come, without the adapter: 1, 5 and 10.
    assert right >= 8, report


def _stream_cli(source, *extra: str) -> subprocess.CompletedProcess:
    """`signvla stream --source SOURCE --headless --json ...` as a user runs it (a fresh
    process); it must succeed."""
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "stream", "--source", str(source),
                        "--headless", "--json", *extra],
                       capture_output=True, text=True, timeout=900,
                       env={"PYTHONPATH": str(REPO / "src"), "SIGNVLA_NO_PROGRESS": "1",
                            "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr[-2000:]
    return r


@pytest.mark.slow
@pytest.mark.mediapipe
def test_stream_cli_json_on_rendered_video(tmp_path):
    """`signvla stream --json` on a rendered synthetic clip: one JSON line per commit with
    (gloss, t, frame, confidence), then the summary with per-stage latencies."""
    from signvla.data.synth import generate_stream, write_mp4

    st = generate_stream("YES", signer=100, seed=0, render=True)
    clip = write_mp4(st.frames, tmp_path / "yes.mp4", st.truth.fps)
    r = _stream_cli(clip, "--out", str(tmp_path / "annotated.mp4"))
    lines = [json.loads(x) for x in r.stdout.strip().splitlines()]
    *commits, summary = lines
    for c in commits:
        assert c["event"] == "commit" and set(c) >= {"gloss", "t", "frame", "confidence"}
    assert summary["frames"] == len(st.frames) and summary["ok"] is True
    assert [c["gloss"] for c in commits] == summary["glosses"]
    assert {"landmarks", "features", "model", "buffer"} <= set(summary["timing"])
    assert summary["timing"]["landmarks"]["count"] == len(st.frames)
    assert (tmp_path / "annotated.mp4").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.mediapipe
def test_stream_cli_reads_a_rendered_multi_sign_command(tmp_path):
    """Issue 5's end-to-end criterion: a rendered SYNTHETIC-signer video of a whole command with
    idle gaps (held-out signer 100), read by the real MediaPipe through `signvla stream --json`,
    commits the signed glosses in order and the translator yields LIBERO's instruction."""
    from signvla.data.synth import generate_stream, write_mp4

    signed = "PICK BUTTER PUT IN BASKET YES"
    st = generate_stream(signed, signer=100, seed=0, render=True)
    clip = write_mp4(st.frames, tmp_path / "command.mp4", st.truth.fps)
    r = _stream_cli(clip, "--scene", "object")
    *commits, summary = [json.loads(x) for x in r.stdout.strip().splitlines()]
    assert summary["glosses"] == signed.split(), (summary["glosses"], st.sign_segments())
    assert summary["instruction"] == "pick up the butter and place it in the basket"
    # Each commit lands inside or just after its sign (30 fps frames).
    for c, seg in zip(commits, st.sign_segments(), strict=True):
        assert seg["start"] <= c["frame"] <= seg["end"] + 30, (c, seg)

    # The same signing as a phone records it in a dim room: 30 fps, then every other frame
    # (15 fps) from the second sign on, one file with a variable frame rate. Its timestamps
    # put the frames back on the model's 30 Hz grid (docs/streaming.md, "Any frame rate").
    pytest.importorskip("av", reason="PyAV (the 'sim' extra) writes variable-rate video")
    from videos import write_vfr_mp4

    cut = st.sign_segments()[1]["start"]
    keep = [i for i in range(len(st.frames)) if i < cut or (i - cut) % 2 == 0]
    vfr = write_vfr_mp4(tmp_path / "vfr.mp4", st.frames[keep], [i / st.truth.fps for i in keep])
    r = _stream_cli(vfr, "--scene", "object")
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["camera_frames"] == len(keep) and summary["frames"] >= len(st.frames) - 2
    assert summary["glosses"] == signed.split(), summary["glosses"]
    assert summary["instruction"] == "pick up the butter and place it in the basket"
