"""The buffer's grammar prior (``StabilizerConfig.unexpected_weight``) through the live pipeline:
it acts only while a complete command waits for YES / NO, it never touches the model's
probabilities, and an offline replay that asks the session the same question gives the online
commits exactly. The embedded live model reads a held-out SYNTHETIC signer's landmark stream."""

from __future__ import annotations

import numpy as np
import pytest

COMMAND = "PICK BUTTER PUT IN BASKET YES"
WANT = "pick up the butter and place it in the basket"


@pytest.fixture(scope="module")
def signs():
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.recognition.predict import load_recognizer

    return load_recognizer("signs", threads=1)


@pytest.fixture(scope="module")
def stream():
    from signvla.data.synth import generate_stream

    return generate_stream(COMMAND, signer=100, seed=0, noise="mediapipe").truth


def _run(rec, seq, weight: float):
    from signvla.landmarks.base import FrameLandmarks
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    pipe = SignPipeline(None, rec, get_preset("live", unexpected_weight=weight),
                        ControlSession("object"), aspect=seq.aspect)
    masks = []
    for i in range(len(seq)):
        masks.append((pipe.session.waiting is not None, pipe.expected()))
        pipe.process_landmarks(FrameLandmarks(seq.landmarks[i], seq.present[i], seq.score[i]),
                               i / seq.fps)
    return pipe, masks


def test_the_prior_asks_the_session_only_while_a_command_waits(signs, stream):
    from signvla.vocab import GLOSS_KIND, GlossKind

    plain, plain_masks = _run(signs, stream, 1.0)
    prior, masks = _run(signs, stream, 0.1)
    assert all(m is None for _, m in plain_masks)  # weight 1: no prior, nothing asked
    assert any(w for w, _ in masks), "the command never waited for YES"
    g = prior.vocab.glosses
    for waiting, m in masks:
        assert (m is not None) == waiting
        if m is not None:
            assert m[g.index("YES")] and m[g.index("NO")] and m[g.index("STOP")]
            assert not any(m[i] for i, x in enumerate(g) if GLOSS_KIND.get(x) == GlossKind.LETTER)
    # the model's outputs are the same; only the buffer's votes may differ
    assert np.array_equal(np.stack(prior.probs), np.stack(plain.probs))
    assert plain.session.current.instruction == prior.session.current.instruction == WANT


def test_an_offline_replay_with_the_same_question_gives_the_online_commits(signs, stream):
    from signvla.language.session import ControlSession
    from signvla.stream.stabilizer import BufferStabilizer, get_preset

    online, _ = _run(signs, stream, 0.0)
    stab = BufferStabilizer(online.vocab, get_preset("live", unexpected_weight=0.0))
    sess = ControlSession("object")
    commits = []
    for p, t in zip(online.probs, online.prob_times, strict=True):
        mask = (np.array([sess.acts_on(x) for x in online.vocab.glosses])
                if sess.waiting is not None else None)
        e = stab.push(p, t, mask)
        if e is not None:
            commits.append(e)
            sess.feed(e.gloss, e.t)
        else:
            sess.tick(t)
    assert [(c.gloss, c.t, c.confidence) for c in commits] == \
        [(c.gloss, c.t, c.confidence) for c in online.commits]
    assert sess.current.instruction == online.session.current.instruction == WANT


def test_a_new_session_or_state_recomputes_the_mask(signs):
    from signvla.language.session import ControlSession
    from signvla.stream.live import SignPipeline
    from signvla.stream.stabilizer import get_preset

    pipe = SignPipeline(None, signs, get_preset("live", unexpected_weight=0.1),
                        ControlSession("object"))
    g = pipe.vocab.glosses
    for x in ["PICK", "BUTTER", "PUT", "IN", "BASKET"]:
        pipe.session.feed(x, 0.0)
    first = pipe.expected()
    assert first is not None and first[g.index("YES")] and first[g.index("BASKET")]
    pipe.session = ControlSession("goal")  # a new scene: the cached mask must not be reused
    assert pipe.expected() is None
    for x in ["PUT", "CUP", "IN", "BOX"]:
        pipe.session.feed(x, 0.0)
    second = pipe.expected()
    assert second is not None and second[g.index("YES")] and not second[g.index("BASKET")]
