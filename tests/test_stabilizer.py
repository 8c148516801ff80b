"""The stability buffer on hand-written probability streams, and streaming == replay."""

from __future__ import annotations

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.stream.stabilizer import (
    PRESETS,
    BufferStabilizer,
    CommitEvent,
    ProbabilityStream,
    RecordingStabilizer,
    StabilizerConfig,
    get_preset,
    make_stabilizer,
    replay,
    run_stream,
)
from signvla.vocab import IDLE, get_vocabulary

CLASSES = ("A", "B", "C", IDLE)


def frames(spec: str, p: float = 0.9) -> np.ndarray:
    """One probability row per character: A/B/C = that class at ``p``, '.' = IDLE at ``p``,
    '?' = uniform (below any sensible threshold), 'a' = class A at 0.45 (a weak vote)."""
    rows = []
    for ch in spec.replace(" ", ""):
        if ch == "?":
            rows.append(np.full(len(CLASSES), 1 / len(CLASSES)))
            continue
        top, q = {"a": ("A", 0.45)}.get(ch, (IDLE if ch == "." else ch, p))
        row = np.full(len(CLASSES), (1 - q) / (len(CLASSES) - 1))
        row[CLASSES.index(top)] = q
        rows.append(row)
    return np.asarray(rows, dtype=np.float32)


def commits(spec: str, cfg: StabilizerConfig | None = None, **kw) -> list[tuple[str, int]]:
    cfg = cfg or StabilizerConfig(**kw)
    stab = BufferStabilizer(CLASSES, cfg)
    return [(e.gloss, e.frame) for e in run_stream(stab, frames(spec)) if e is not None]


def test_paper_preset_is_the_papers_buffer():
    cfg = get_preset("paper")
    assert (cfg.window, cfg.consecutive, cfg.cooldown) == (6, 3, 8)
    assert cfg.idle_gloss == IDLE


def test_commit_on_third_consecutive_frame_exactly_once_while_held():
    assert commits("AAAAAAAAAAAAAAAAAAAA") == [("A", 2)]
    assert commits("..AAA") == [("A", 4)]
    assert commits("AA") == []


def test_event_fields_time_and_confidence():
    stab = BufferStabilizer(CLASSES)
    probs = frames("AAA")
    probs[0, 0], probs[1, 0], probs[2, 0] = 0.6, 0.7, 0.95
    out = run_stream(stab, probs, t=[10.0, 10.5, 11.0])
    assert out[:2] == [None, None]
    e = out[2]
    assert isinstance(e, CommitEvent) and e.gloss == "A" and e.frame == 2 and e.t == 11.0
    assert e.confidence == pytest.approx((0.6 + 0.7 + 0.95) / 3, abs=1e-6)
    assert e.to_dict() == {"gloss": "A", "t": 11.0, "frame": 2, "confidence": e.confidence}
    # Without timestamps t is frame / default_fps.
    e2 = [x for x in run_stream(BufferStabilizer(CLASSES), frames("..AAA")) if x][0]
    assert e2.t == pytest.approx(4 / 30)


def test_cooldown_blocks_eight_frames_and_runs_count_through_it():
    # A commits at 2; B is stable from frame 3, but frames 3..10 are the cooldown: B at 11.
    assert commits("AAA" + "B" * 12) == [("A", 2), ("B", 11)]
    # A B-run that ends inside the cooldown never commits.
    assert commits("AAA" + "BBBB" + "." * 10) == [("A", 2)]
    # A run that starts after the cooldown commits on its own third frame.
    assert commits("AAA" + "." * 10 + "CCC") == [("A", 2), ("C", 15)]
    # cooldown is configurable; 0 means only the run length matters.
    assert commits("AAABBB", cooldown=0) == [("A", 2), ("B", 5)]


def test_flicker_is_suppressed():
    assert commits("ABABABABABABAB") == []
    assert commits("AABAABAAB") == []
    assert commits("AAB" * 5 + "CCC") == [("C", 17)]


def test_idle_and_uncertain_frames_commit_nothing_and_break_runs():
    assert commits("." * 40) == []
    assert commits("?" * 40) == []
    assert commits("AA.AA?AA.") == []


def test_threshold():
    assert commits("aaaaaa") == []  # 0.45 < 0.5
    assert commits("aaaaaa", threshold=0.4) == [("A", 2)]
    assert commits("AAAA", threshold=0.95) == []


def test_vocabulary_without_idle_class_votes_on_every_confident_frame():
    stab = BufferStabilizer(("A", "B"), StabilizerConfig(idle_gloss=""))
    p = np.array([[0.9, 0.1]] * 3, np.float32)
    assert [e.gloss for e in run_stream(stab, p) if e] == ["A"]


@pytest.mark.parametrize("rule,spec,expected", [
    # after_break: any interruption re-arms the same gloss.
    ("after_break", "AAA.AAA", [("A", 2), ("A", 6)]),
    ("after_break", "AAABAAA", [("A", 2), ("A", 6)]),
    ("after_break", "AAAAAAAAA", [("A", 2)]),
    # after_idle: only a no-vote frame re-arms; a one-frame flicker to B does not.
    ("after_idle", "AAA.AAA", [("A", 2), ("A", 6)]),
    ("after_idle", "AAABAAA", [("A", 2)]),
    ("after_idle", "AAABBBAAA", [("A", 2), ("B", 5), ("A", 8)]),
    # always: a held sign repeats once the cooldown (2 here) has passed.
    ("always", "AAAAAAAAA", [("A", 2), ("A", 5), ("A", 8)]),
])
def test_repeat_rules(rule, spec, expected):
    cooldown = 2 if rule == "always" else 0
    assert commits(spec, repeat=rule, cooldown=cooldown) == expected


def test_default_rule_one_commit_per_held_sign_despite_flicker_and_repeats_after_idle():
    held = "AAAAAAAAAABAAAAAAAAAA"  # a held sign with a one-frame flicker in the middle
    assert commits(held) == [("A", 2)]
    assert commits(held, repeat="after_break") == [("A", 2), ("A", 13)]
    # The same sign twice with the hands resting in between: two commits.
    assert commits("AAAAA" + "." * 6 + "AAAAA") == [("A", 2), ("A", 13)]


def test_a_confidence_dip_of_the_held_sign_does_not_re_arm_it():
    # A held A whose confidence falls below the threshold for two frames and comes back (seen
    # on rendered video) is still one sign; a real pause (IDLE frames) makes it two.
    assert commits("AAAAaaAAAA", cooldown=0) == [("A", 2)]
    assert commits("AAAAaaAAAA", cooldown=0, repeat="after_break") == [("A", 2), ("A", 8)]
    assert commits("AAAA..AAAA", cooldown=0) == [("A", 2), ("A", 8)]


def test_mean_smoothing_rides_over_a_one_frame_spike():
    assert commits("AABAAA", cooldown=0) == [("A", 5)]
    assert commits("AABAAA", cooldown=0, smoothing="mean") == [("A", 2)]


def test_reset_forgets_history():
    stab = BufferStabilizer(CLASSES)
    run_stream(stab, frames("AA"))
    stab.reset()
    assert [e for e in run_stream(stab, frames("A")) if e] == []
    assert stab.frames_seen == 1


def test_bad_input_is_named():
    stab = BufferStabilizer(CLASSES)
    with pytest.raises(InputError, match=r"shape \(3,\).*expected \(4,\)"):
        stab.push(np.ones(3))
    with pytest.raises(InputError, match="NaN"):
        stab.push(np.array([np.nan, 0, 0, 1]))
    stab.push(frames("A")[0], t=5.0)
    with pytest.raises(InputError, match="earlier"):
        stab.push(frames("A")[0], t=4.0)
    with pytest.raises(InputError, match="repeat"):
        BufferStabilizer(("A", "A"))


@pytest.mark.parametrize("kw,msg", [
    ({"window": 0}, "window"), ({"consecutive": 7}, "must not exceed"), ({"cooldown": -1}, "cooldown"),
    ({"threshold": 1.5}, "threshold"), ({"repeat": "twice"}, "after_break"),
    ({"smoothing": "median"}, "mean"), ({"default_fps": 0}, "default_fps"),
    ({"unexpected_weight": 1.5}, "unexpected_weight"), ({"unexpected_weight": -0.1}, "unexpected_weight"),
])
def test_config_validation_names_the_field(kw, msg):
    with pytest.raises(ValueError, match=msg):
        StabilizerConfig(**kw)


def test_registries_list_choices():
    with pytest.raises(KeyError, match="paper"):
        get_preset("fast")
    with pytest.raises(KeyError, match="buffer"):
        make_stabilizer("hmm", CLASSES)
    assert get_preset("paper", threshold=0.7).threshold == 0.7
    assert isinstance(make_stabilizer("buffer", get_vocabulary("commands+idle")), BufferStabilizer)


def _synthetic_stream(seed: int, n_classes: int = 34, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Synthetic recognizer output: signs held for random spans with idle gaps, noisy
    probabilities and single-frame flickers."""
    rng = np.random.default_rng(seed)
    rows, labels, strength = [], [], []
    while len(labels) < n:
        gap, span = int(rng.integers(1, 12)), int(rng.integers(1, 20))
        labels += [n_classes - 1] * gap + [int(rng.integers(0, n_classes - 1))] * span
        strength += [rng.uniform(2.0, 9.0)] * gap + [rng.uniform(2.0, 9.0)] * span
    for lab, s in zip(labels[:n], strength[:n], strict=True):
        logits = rng.normal(0, 1, n_classes)
        logits[lab] += s + rng.normal(0, 1)
        if rng.random() < 0.1:
            logits[int(rng.integers(0, n_classes))] += 6  # flicker
        p = np.exp(logits - logits.max())
        rows.append(p / p.sum())
    t = np.cumsum(rng.uniform(0.02, 0.05, n))
    return np.asarray(rows, np.float32), t


@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_streaming_equals_replay_of_the_saved_stream(tmp_path, preset, seed):
    vocab = get_vocabulary("commands+idle")
    probs, t = _synthetic_stream(seed)
    rec = RecordingStabilizer(BufferStabilizer(vocab, get_preset(preset)), source="synthetic")
    online = [e for e in run_stream(rec, probs, t) if e is not None]
    assert online, "the synthetic stream should commit something"
    path = rec.stream().save(tmp_path / "s.npz")
    loaded = ProbabilityStream.load(path)
    assert loaded.glosses == vocab.glosses and len(loaded) == len(probs)
    assert loaded.source == "synthetic"
    assert replay(path, get_preset(preset)) == online
    assert replay(loaded, get_preset(preset)) == online
    # The same stream under another rule set gives other commits: replay really re-runs it.
    other = "strict" if preset != "strict" else "responsive"
    assert replay(loaded, get_preset(other)) != online


def test_stream_file_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        ProbabilityStream.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot read"):
        ProbabilityStream.load(bad)
    lacks = tmp_path / "lacks.npz"
    np.savez(lacks, probs=np.zeros((2, 2)))
    with pytest.raises(InputError, match="lacks"):
        ProbabilityStream.load(lacks)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, probs=np.zeros((1, 2)), t=np.zeros(1),
             glosses=np.array([{"x": 1}, 2], dtype=object))
    with pytest.raises(InputError, match="cannot read"):
        ProbabilityStream.load(pickled)
    with pytest.raises(InputError, match="backwards at frame 2"):
        ProbabilityStream(np.zeros((3, 2)), np.array([0.0, 1.0, 0.5]), ("A", "B"))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        ProbabilityStream(np.zeros((3, 2)), np.zeros(3), ("A", "B", "C"))


try:
    from hypothesis import given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is in the dev extra
    given = None

if given is not None:

    @settings(max_examples=150, deadline=None)
    @given(labels=st.lists(st.sampled_from("ABC.?a"), min_size=1, max_size=80),
           consecutive=st.integers(1, 4), cooldown=st.integers(0, 10),
           repeat=st.sampled_from(["after_idle", "after_break", "always"]))
    def test_buffer_invariants_on_arbitrary_streams(labels, consecutive, cooldown, repeat):
        """Every commit is backed by a full run of confident votes, commits are more than
        `cooldown` frames apart, a held gloss never repeats unless repeat='always', and
        replaying the frames gives the same commits."""
        spec = "".join(labels)
        cfg = StabilizerConfig(window=6, consecutive=consecutive, cooldown=cooldown,
                               repeat=repeat)
        probs = frames(spec)
        out = run_stream(BufferStabilizer(CLASSES, cfg), probs)
        events = [e for e in out if e is not None]
        prev = None
        for e in events:
            run = spec[e.frame - consecutive + 1: e.frame + 1]
            assert e.frame >= consecutive - 1 and run == e.gloss * consecutive
            if prev is not None:
                assert e.frame - prev.frame > cooldown
                if e.gloss == prev.gloss and repeat != "always":
                    between = spec[prev.frame + 1: e.frame + 1]
                    assert any(c != e.gloss for c in between)
                    if repeat == "after_idle":
                        assert any(c in ".?a" for c in between)
            prev = e
        again = ProbabilityStream(probs, np.arange(len(probs)) / 30.0, CLASSES)
        assert [(e.gloss, e.frame) for e in replay(again, cfg)] == [
            (e.gloss, e.frame) for e in events]


def test_repeat_gap_blocks_the_same_gloss_but_not_others():
    """``repeat_gap`` (the live preset): a confidence dip inside one long sign must not commit it
    twice; another gloss may still commit right after the cooldown."""
    import numpy as np

    from signvla.stream.stabilizer import BufferStabilizer, StabilizerConfig, get_preset

    glosses = ("CUP", "BOX", "IDLE")

    def frames(seq):
        out = []
        for g in seq:
            p = np.full(3, 0.05)
            p[glosses.index(g)] = 0.9
            out.append(p / p.sum())
        return out

    # CUP x12, one IDLE frame (re-arms under after_idle), CUP x12, then BOX x6
    stream = frames(["CUP"] * 12 + ["IDLE"] + ["CUP"] * 12 + ["BOX"] * 6)
    base = BufferStabilizer(glosses, StabilizerConfig())
    got = [(e.gloss, e.frame) for e in (base.push(p) for p in stream) if e]
    assert got == [("CUP", 2), ("CUP", 15), ("BOX", 27)]
    live = BufferStabilizer(glosses, get_preset("live"))
    assert get_preset("live").repeat_gap == 40
    got = [(e.gloss, e.frame) for e in (live.push(p) for p in stream) if e]
    assert got == [("CUP", 2), ("BOX", 27)]
    with pytest.raises(ValueError, match="repeat_gap"):
        StabilizerConfig(repeat_gap=-1)


@pytest.mark.parametrize("gap", [0, 1, 8, 24, 40])
def test_repeat_gap_boundary_is_exact(gap):
    """The same gloss, re-armed by an IDLE frame, commits again on the first frame more than
    ``repeat_gap`` steps after its last commit, and not one frame earlier; a run that is still
    going when the gap ends commits right then (runs count through the gap, as through the
    cooldown)."""
    import numpy as np

    from signvla.stream.stabilizer import BufferStabilizer, StabilizerConfig

    glosses = ("CUP", "IDLE")
    cup, idle = np.array([0.9, 0.1]), np.array([0.1, 0.9])
    cfg = StabilizerConfig(repeat_gap=gap)
    for back in range(4, gap + 12):  # CUP x3 (commits at 2), IDLE, CUP again from frame `back`
        stream = [cup] * 3 + [idle] * (back - 3) + [cup] * 3
        st = BufferStabilizer(glosses, cfg)
        got = [e.frame for e in (st.push(p) for p in stream) if e]
        second = back + 2  # the run of 3 ends here
        earliest = 2 + max(gap, cfg.cooldown) + 1
        assert got == ([2, second] if second >= earliest else [2]), (back, got)


# ------------------------------------------------------------------ the grammar prior (expected=)

# A at 0.55, B at 0.30, C at 0.10, IDLE at 0.05: A votes; with A unexpected B may.
PRIOR_ROW = np.array([0.55, 0.30, 0.10, 0.05])
ONLY_B = np.array([False, True, False, False])


@pytest.mark.parametrize("weight,expected,vote", [
    (1.0, ONLY_B, "A"),           # weight 1: the mask changes nothing
    (0.5, None, "A"),             # no mask: no prior
    (0.5, ONLY_B, None),          # B 0.30 / (0.30 + 0.05 + 0.5 * 0.65) = 0.44 < 0.5
    (0.1, ONLY_B, "B"),           # 0.30 / 0.415 = 0.72
    (0.0, ONLY_B, "B"),           # 0.30 / 0.35 = 0.86
    (0.0, np.array([False, False, True, False]), "C"),   # 0.10 / 0.15 = 0.67
    (0.0, np.zeros(4, bool), None),                     # only IDLE expected: IDLE wins
])
def test_unexpected_classes_are_down_weighted_and_renormalised(weight, expected, vote):
    stab = BufferStabilizer(CLASSES, StabilizerConfig(unexpected_weight=weight))
    got = [stab.push(PRIOR_ROW, expected=expected) for _ in range(3)]
    assert [e.gloss if e else None for e in got] == [None, None, vote]
    if vote == "B" and weight == 0.0:
        assert got[-1].confidence == pytest.approx(0.30 / 0.35)


def test_the_prior_never_takes_idle_away_and_leaves_an_all_unexpected_frame_alone():
    stab = BufferStabilizer(CLASSES, StabilizerConfig(unexpected_weight=0.0))
    row = np.array([0.2, 0.1, 0.1, 0.6])  # IDLE on top; IDLE is expected even when masked out
    assert stab._reweight(row, np.zeros(4, bool)).tolist() == [0, 0, 0, 1]
    no_idle = BufferStabilizer(("A", "B"), StabilizerConfig(unexpected_weight=0.0, idle_gloss=""))
    assert no_idle._reweight(np.array([0.7, 0.3]), np.zeros(2, bool)).tolist() == [0.7, 0.3]
    with pytest.raises(InputError, match="mask has shape"):
        stab.push(row, expected=np.ones(3, bool))


def test_a_mask_of_all_expected_classes_is_the_plain_buffer():
    probs, t = _synthetic_stream(3, n_classes=6)
    glosses = tuple(f"G{i}" for i in range(5)) + (IDLE,)
    plain = BufferStabilizer(glosses, get_preset("live"))
    prior = BufferStabilizer(glosses, get_preset("live", unexpected_weight=0.0))
    everything = np.ones(len(glosses), bool)
    a = [plain.push(p, tt) for p, tt in zip(probs, t, strict=True)]
    b = [prior.push(p, tt, everything) for p, tt in zip(probs, t, strict=True)]
    assert a == b and any(a)
