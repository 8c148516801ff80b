"""The left-handed reading: a left-handed signer is a mirrored right-handed one, except that
a side of the signing space changes sides (signvla.recognition.handedness)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch", reason="recognition needs torch (signvla[torch])")

from signvla.cli import main  # noqa: E402
from signvla.data.synth.generate import generate_landmark_sample  # noqa: E402
from signvla.recognition.handedness import (  # noqa: E402
    LeftHandedRecognizer,
    lateral_permutation,
)
from signvla.recognition.ood import check_clip  # noqa: E402
from signvla.recognition.predict import load_recognizer  # noqa: E402


@pytest.fixture(scope="module")
def rec():
    return load_recognizer("commands")


@pytest.mark.parametrize("glosses,want", [
    (("LEFT", "RIGHT", "UP"), [1, 0, 2]),
    (("UP", "RIGHT", "CUP", "LEFT"), [0, 3, 2, 1]),
    (("LEFT", "UP"), [0, 1]),  # half a pair: nothing to swap with
    (("A", "B"), [0, 1]),
])
def test_lateral_pairs_swap_and_nothing_else(glosses, want):
    assert lateral_permutation(glosses).tolist() == want


@pytest.mark.parametrize("gloss", ["YES", "RIGHT", "CUP"])
def test_left_handed_reading_of_the_mirror_image_is_the_plain_reading(rec, gloss):
    """Property: the left-handed reading of a mirrored clip equals the plain reading of the
    clip with LEFT and RIGHT swapped (mirroring twice is the identity)."""
    seq = generate_landmark_sample(gloss, 101, seed=3)
    lefty = LeftHandedRecognizer(rec)
    plain = rec.predict_sequence(seq)
    perm = lateral_permutation(rec.vocab.glosses)
    np.testing.assert_allclose(lefty.predict_sequence(seq.mirrored()), plain[perm], atol=2e-5)
    assert lefty.vocab is rec.vocab and lefty.window == rec.window and lefty.spec is rec.spec


def test_a_left_handers_signs_read_as_signed(rec):
    """A left-hander's RIGHT is the mirror image of a right-hander's LEFT; their YES is the
    mirror image of a right-hander's YES. Read plainly, the mirrored LEFT is RIGHT."""
    lefty = load_recognizer("commands", left_handed=True)
    assert isinstance(lefty, LeftHandedRecognizer) and lefty.kind.startswith("left-handed(")
    for right_handed, meant in (("LEFT", "RIGHT"), ("RIGHT", "LEFT"), ("YES", "YES")):
        signed = generate_landmark_sample(right_handed, 102, seed=1).mirrored()
        top = lefty.top_k(lefty.predict_sequence(signed), 1)[0][0]
        assert top == meant, (right_handed, top)
    plain = rec.top_k(rec.predict_sequence(generate_landmark_sample("LEFT", 102, seed=1)
                                           .mirrored()), 1)[0][0]
    assert plain != "LEFT"


def test_the_ood_guard_checks_what_the_model_sees(rec):
    seq = generate_landmark_sample("YES", 101, seed=0)
    f = rec.spec.compute(seq)
    lefty = LeftHandedRecognizer(rec)
    assert check_clip(lefty, f).to_dict() == check_clip(rec, rec.spec.mirror(f)).to_dict()
    # the live monitor too: the left-handed reading of a far-off input is the plain reading
    # of its mirror image (every feature shifted by 25 here)
    from signvla.recognition.ood import OODMonitor

    far = f.copy()
    far[:, :] += 25.0
    live = [OODMonitor(r, every=len(far), warn=lambda _m: None) for r in (lefty, rec)]
    for row, mirrored in zip(far, rec.spec.mirror(far), strict=True):
        live[0].observe(row)
        live[1].observe(mirrored)
    assert live[0].messages and live[0].messages == live[1].messages


def test_streaming_a_left_hander_commits_what_the_right_hander_does():
    """The live pipeline on a mirrored synthetic stream with the left-handed reading commits
    the glosses the plain pipeline commits on the stream itself (LEFT and RIGHT swapped)."""
    from signvla.data.synth import generate_stream
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    seq = generate_stream("PICK CUP PUT LEFT", signer=103, seed=0, noise="mediapipe").truth

    def commits(recognizer, s):
        pipe = SignPipeline(None, recognizer, get_preset("live"))
        pipe.process_sequence(s)
        return [c.gloss for c in pipe.commits]

    plain = commits(load_recognizer("signs", threads=1), seq)
    lefty = commits(load_recognizer("signs", threads=1, left_handed=True), seq.mirrored())
    swap = {"LEFT": "RIGHT", "RIGHT": "LEFT"}
    assert plain and lefty == [swap.get(g, g) for g in plain], (plain, lefty)


def test_cli_left_handed_flags(tmp_path, capsys):
    seq = generate_landmark_sample("RIGHT", 104, seed=2).mirrored()  # a left-hander's LEFT
    seq.save(tmp_path / "lefty.npz")
    assert main(["recognize", str(tmp_path / "lefty.npz"), "--checkpoint", "commands",
                 "--left-handed", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gloss"] == "LEFT" and out["ood"]["ok"]
    from signvla.app.pipeline import build_pipeline
    from signvla.app.web.config import ServeConfig

    pipe = build_pipeline("signs", "object", "live", "yes", left_handed=True)
    assert isinstance(pipe.streamer.recognizer, LeftHandedRecognizer)
    assert ServeConfig(left_handed=True).left_handed
    for cmd in (["stream", "--help"], ["run", "--help"], ["serve", "--help"], ["evaluate", "--help"]):
        with pytest.raises(SystemExit):
            main(cmd)
        assert "--left-handed" in capsys.readouterr().out


def test_a_pipeline_switched_to_the_left_handed_reading_reads_like_a_fresh_one():
    from signvla.data.synth import generate_stream
    from signvla.errors import InputError
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer("signs", threads=1)
    lefty = LeftHandedRecognizer(rec)
    first = generate_stream("UP YES", signer=105, seed=0, noise="mediapipe").truth
    second = generate_stream("PICK CUP", signer=105, seed=1, noise="mediapipe").truth.mirrored()
    pipe = SignPipeline(None, rec, get_preset("live"))
    pipe.process_sequence(first)
    before = [c.gloss for c in pipe.commits]
    pipe.set_recognizer(lefty)
    pipe.process_sequence(second)
    fresh = SignPipeline(None, lefty, get_preset("live"))
    fresh.process_sequence(second)
    assert before and [c.gloss for c in pipe.commits][len(before):] == [c.gloss for c in fresh.commits]
    with pytest.raises(InputError, match="same vocabulary and window"):
        pipe.set_recognizer(load_recognizer("commands"))

