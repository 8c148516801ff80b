"""Stream-window labels for the live recognizer: a sign right after it ends, IDLE otherwise."""

import numpy as np
import pytest

from signvla.recognition.streamdata import StreamWindowConfig, stream_windows, window_labels
from signvla.vocab import IDLE, get_vocabulary

SEGS = [{"gloss": "IDLE", "start": 0, "end": 9}, {"gloss": "CUP", "start": 10, "end": 29},
        {"gloss": "IDLE", "start": 30, "end": 44}, {"gloss": "BOX", "start": 45, "end": 64}]


def test_labels_by_frame():
    cfg = StreamWindowConfig(window=32, after=8, before=1, min_cover=0.7)
    lab = window_labels(SEGS, 80, cfg)
    assert lab[:10] == [IDLE] * 10  # before any sign
    assert lab[10:28] == [None] * 18  # the sign is still going on: left out
    assert lab[28:38] == ["CUP"] * 10  # from 1 frame before its end to 8 after
    assert lab[38:45] == [IDLE] * 7  # pause after the sign
    assert lab[45:63] == [None] * 18
    assert lab[63:73] == ["BOX"] * 10
    assert lab[73:] == [IDLE] * 7


def test_windows_during_a_sign_can_be_idle_instead_of_left_out():
    """during="idle" (the live mixture's command expert): a window that ends while the sign
    still goes on is IDLE, everything else as before."""
    skip = window_labels(SEGS, 80, StreamWindowConfig())
    idle = window_labels(SEGS, 80, StreamWindowConfig(during="idle"))
    assert idle[10:28] == [IDLE] * 18 and idle[45:63] == [IDLE] * 18
    assert [b if a is None else a for a, b in zip(skip, idle, strict=True)] == idle
    assert [a for a in idle if a not in (IDLE, None)] == [a for a in skip if a not in (IDLE, None)]
    with pytest.raises(ValueError, match="during must be one of skip, idle, got 'never'"):
        StreamWindowConfig(during="never")


def test_a_window_must_hold_most_of_the_sign():
    long_sign = [{"gloss": "CUP", "start": 0, "end": 59}]  # 60 frames: a 32-window never holds 70 %
    assert set(window_labels(long_sign, 70, StreamWindowConfig())) <= {None, IDLE}
    assert "CUP" in window_labels(long_sign, 70, StreamWindowConfig(min_cover=0.5))


def test_windows_and_strides():
    vocab = get_vocabulary("commands+idle")
    feats = np.random.default_rng(0).random((80, 544)).astype(np.float32)
    wins, ys = stream_windows(feats, SEGS, vocab, StreamWindowConfig(idle_stride=1))
    labels = window_labels(SEGS, 80)
    kept = [e for e, lab in enumerate(labels) if lab is not None and e >= 7]
    assert len(wins) == len(kept) and [vocab.glosses[y] for y in ys] == [labels[e] for e in kept]
    e = kept[-1]
    np.testing.assert_array_equal(wins[-1], feats[e - 31: e + 1])  # the last 32 frames up to e
    assert all(len(w) <= 32 for w in wins)
    fewer, _ = stream_windows(feats, SEGS, vocab, StreamWindowConfig(idle_stride=3))
    assert len(fewer) < len(wins)


def test_config_validation():
    with pytest.raises(ValueError, match="min_cover"):
        StreamWindowConfig(min_cover=0)
    with pytest.raises(ValueError, match="idle_stride"):
        StreamWindowConfig(idle_stride=0)


def test_mediapipe_stream_files_become_labelled_windows(tmp_path):
    from signvla.errors import InputError
    from signvla.landmarks import LandmarkSequence
    from signvla.recognition.streamdata import mediapipe_stream_clipset

    vocab = get_vocabulary("commands+idle")
    rng = np.random.default_rng(1)
    seq = LandmarkSequence(rng.random((80, 2, 21, 3)), np.ones((80, 2), bool),
                           meta={"segments": SEGS, "signer": 7})
    seq.save(tmp_path / "s" / "stream_000.npz")
    # a write killed half-way leaves a hidden temporary beside it: never read as a stream
    (tmp_path / "s" / ".stream_001.k3j9x2ab.npz").write_bytes(b"PK\x03\x04 cut off")
    cs = mediapipe_stream_clipset(vocab, [tmp_path / "s"], config=StreamWindowConfig(idle_stride=1))
    assert set(cs.glosses) == {"CUP", "BOX", IDLE} and cs.glosses.count("CUP") == 10
    assert {s.participant for s in cs.samples} == {"mp-7"}
    LandmarkSequence(seq.landmarks, seq.present).save(tmp_path / "bad" / "x.npz")
    with pytest.raises(InputError, match="segments"):
        mediapipe_stream_clipset(vocab, [tmp_path / "bad"])
    with pytest.raises(InputError, match="no stream landmark files"):
        mediapipe_stream_clipset(vocab, [tmp_path / "empty"])


@pytest.mark.slow
@pytest.mark.mediapipe
def test_a_rendered_stream_read_by_mediapipe_round_trips_into_labelled_windows(tmp_path):
    """read_rendered_stream (what signvla recipe signs and tools/eval_rendered_streams.py
    write) keeps the ground-truth timings, and mediapipe_stream_clipset reads them back."""
    pytest.importorskip("mediapipe", reason="needs the real MediaPipe (extra 'vision')")
    pytest.importorskip("mujoco", reason="rendering the synthetic signer needs mujoco")
    from signvla.landmarks import LandmarkSequence
    from signvla.landmarks.extractors import make_extractor
    from signvla.recognition.streamdata import mediapipe_stream_clipset, read_rendered_stream

    ex = make_extractor("hands")
    try:
        seq = read_rendered_stream("CUP BOX", 3, 0, 0, ex, "synthetic:0")
        coded = read_rendered_stream("CUP BOX", 3, 0, 0, ex, "synthetic:0", via_mp4=True)
    finally:
        ex.close()
    # through the MP4 codec: the same frames, read with the codec's artefacts
    assert len(coded) == len(seq) and coded.meta["via_mp4"] and not seq.meta["via_mp4"]
    assert seq.meta["optics"] is True  # the default look, recorded as what it was
    assert coded.meta["segments"] == seq.meta["segments"]
    both = seq.present & coded.present
    assert both.sum() > 0.5 * seq.present.sum()
    assert np.median(np.abs(coded.landmarks[both][..., :2] - seq.landmarks[both][..., :2])) < 0.02
    signs = [s for s in seq.meta["segments"] if s["gloss"] != IDLE]
    assert [s["gloss"] for s in signs] == ["CUP", "BOX"] == seq.meta["glosses"]
    assert signs[-1]["end"] <= len(seq) and seq.meta["synthetic"] and seq.meta["signer"] == 3
    assert seq.present.any()  # MediaPipe found the rendered hands somewhere
    seq.save(tmp_path / "s" / "stream_000.npz")
    assert LandmarkSequence.load(tmp_path / "s" / "stream_000.npz").meta["segments"] == \
        seq.meta["segments"]
    cs = mediapipe_stream_clipset(get_vocabulary("commands+idle"), [tmp_path / "s"])
    assert {"CUP", "BOX", IDLE} <= set(cs.glosses)


def test_isolated_clips_become_windows_that_end_with_the_sign():
    from signvla.data.dataset import Sample
    from signvla.recognition.data import ClipSet
    from signvla.recognition.sequence import to_window
    from signvla.recognition.streamdata import isolated_clip_windows

    rng = np.random.default_rng(0)
    vocab = get_vocabulary("signs+idle")
    lengths = [20, 31, 32, 45]
    clips = ClipSet([rng.normal(size=(n, 544)).astype(np.float32) + 1 for n in lengths],
                    np.array([vocab.index(g) for g in ("YES", "A", "NO", IDLE)], np.int64),
                    [Sample(f"p{i}", "", g) for i, g in enumerate(("YES", "A", "NO", IDLE))])
    once = isolated_clip_windows(clips, StreamWindowConfig())  # the shipped recipe's
    assert [len(f) for f in once.features] == lengths and list(once.labels) == list(clips.labels)
    out = isolated_clip_windows(clips, StreamWindowConfig(), full_window=True)
    # two views of each clip shorter than the window, one of the others
    assert [len(f) for f in out.features] == [20, 32, 31, 32, 32, 45]
    assert list(out.labels) == [clips.labels[i] for i in (0, 0, 1, 1, 2, 3)]
    assert [s.participant for s in out.samples] == ["p0", "p0", "p1", "p1", "p2", "p3"]
    full = out.features[1]
    assert not full[:12].any() and np.array_equal(full[12:], clips.features[0])
    window, mask = to_window(full)
    assert mask.all() and np.array_equal(window[-20:], clips.features[0])  # ends with the sign
    assert np.array_equal(out.features[0], clips.features[0])  # as evaluate sees it


def test_rendered_stream_folders_refuse_other_settings_and_lexicons(tmp_path, monkeypatch, capsys):
    """A resumed render must add streams of the same kind: other settings or a lexicon edit
    since the first streams would mix two signers' signing under one folder name."""
    import json

    from signvla.data.synth import lexicon
    from signvla.errors import InputError
    from signvla.recognition.streamdata import RENDER_MANIFEST, render_mp_streams

    vocab = get_vocabulary("commands+idle")
    out = tmp_path / "lensA"
    assert render_mp_streams(out, vocab, 0, 0, 4, seed=11) == []  # no stream: no MediaPipe
    manifest = json.loads((out / RENDER_MANIFEST).read_text())
    assert manifest["lexicon"] == lexicon.lexicon_digest() and manifest["settings"]["seed"] == 11
    render_mp_streams(out, vocab, 0, 0, 4, seed=11)  # the same: resumes
    with pytest.raises(InputError, match=r"other settings \{'seed': 11\}"):
        render_mp_streams(out, vocab, 0, 0, 4, seed=12)
    with pytest.raises(InputError, match="other settings"):
        render_mp_streams(out, get_vocabulary("alphabet+idle"), 0, 0, 4, seed=11)
    monkeypatch.setattr(lexicon, "lexicon_digest", lambda: "sha256:edited")
    with pytest.raises(InputError, match=r"lensA was made from another sign lexicon .*remove"):
        render_mp_streams(out, vocab, 0, 0, 4, seed=11)
    monkeypatch.undo()
    # streams rendered before folders had a manifest: used, with a warning, and left unblessed
    old = tmp_path / "old"
    old.mkdir()
    (old / "stream_000.npz").write_bytes(b"")
    capsys.readouterr()
    render_mp_streams(old, vocab, 0, 0, 4, seed=11)
    assert "records no lexicon fingerprint" in capsys.readouterr().err
    assert not (old / RENDER_MANIFEST).exists()
