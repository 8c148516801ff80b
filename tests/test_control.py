"""YES / NO / STOP: the control session, event by event."""

from __future__ import annotations

import itertools

import pytest

from signvla.errors import InputError
from signvla.language.session import (
    CommandPending,
    ControlConfig,
    ControlSession,
    Discarded,
    Expired,
    Ignored,
    InstructionConfirmed,
    Partial,
    Rejected,
    Stop,
    get_control_preset,
)
from signvla.stream.stabilizer import CommitEvent

BUTTER = "pick up the butter and place it in the basket"
MILK = "pick up the milk and place it in the basket"


def run(session: ControlSession, glosses: str, t0: float = 0.0, dt: float = 0.5):
    """Feed glosses ``dt`` apart; the events, flattened."""
    items = [(x, t0 + i * dt) for i, x in enumerate(glosses.split())]
    return session.feed_all(items)


def kinds(events) -> list[str]:
    return [e.kind for e in events]


def test_command_waits_for_yes_then_executes():
    s = ControlSession("object")
    ev = run(s, "PICK BUTTER PUT IN BASKET")
    assert kinds(ev) == ["partial"] * 4 + ["pending"]
    assert isinstance(ev[-1], CommandPending) and ev[-1].translation.instruction == BUTTER
    assert s.current is None and s.waiting.instruction == BUTTER
    ev = s.feed("YES", 3.0)
    assert len(ev) == 1 and isinstance(ev[0], InstructionConfirmed)
    assert ev[0].instruction == BUTTER and ev[0].replaced is None
    assert s.current.instruction == BUTTER and s.pending == () and s.waiting is None


def test_no_discards_the_pending_command_and_keeps_the_running_one():
    s = ControlSession("object")
    run(s, "PICK BUTTER BASKET YES")
    ev = run(s, "TAKE MILK BASKET NO", t0=5)
    assert isinstance(ev[-1], Discarded) and ev[-1].reason == "NO"
    assert ev[-1].glosses == ("TAKE", "MILK", "BASKET")
    assert s.current.instruction == BUTTER and s.pending == ()
    # NO mid-sequence discards the partial sequence too.
    ev = run(s, "TAKE MILK NO", t0=10)
    assert isinstance(ev[-1], Discarded) and s.pending == ()
    # NO with nothing pending changes nothing.
    ev = s.feed("NO", 20)
    assert isinstance(ev[0], Ignored) and s.current.instruction == BUTTER


def test_new_confirmed_command_replaces_the_current_one():
    s = ControlSession("object")
    run(s, "PICK BUTTER BASKET YES")
    ev = run(s, "TAKE MILK PLACE BASKET YES", t0=5)
    assert isinstance(ev[-1], InstructionConfirmed)
    assert ev[-1].instruction == MILK and ev[-1].replaced == BUTTER
    assert s.current.instruction == MILK


@pytest.mark.parametrize("prefix", ["", "PICK", "PICK BUTTER", "PICK BUTTER BASKET",
                                    "PICK BUTTER BASKET YES", "PICK BUTTER BASKET YES TAKE MILK"])
def test_stop_at_any_time_stops_and_discards_everything(prefix):
    s = ControlSession("object")
    run(s, prefix)
    running = s.current.instruction if s.current else None
    pending = s.pending
    ev = s.feed("STOP", 3.0)
    assert len(ev) == 1 and isinstance(ev[0], Stop)
    assert ev[0].stopped == running and ev[0].discarded == pending
    assert s.current is None and s.pending == () and s.waiting is None
    # After STOP the session takes new commands normally.
    assert isinstance(run(s, "TAKE MILK BASKET YES", t0=4)[-1], InstructionConfirmed)


def test_yes_without_a_complete_command_is_ignored():
    s = ControlSession("object")
    assert isinstance(s.feed("YES", 0)[0], Ignored)
    run(s, "PICK BUTTER", t0=1)
    ev = s.feed("YES", 2.5)
    assert isinstance(ev[0], Ignored) and "target" in ev[0].reason
    assert s.pending == ("PICK", "BUTTER") and s.current is None


def test_no_confirmation_mode_executes_as_soon_as_the_command_parses():
    s = ControlSession("object", get_control_preset("no-confirm"))
    ev = run(s, "PICK BUTTER PUT IN BASKET")
    assert kinds(ev) == ["partial"] * 4 + ["confirmed"]
    assert s.current.instruction == BUTTER
    ev = run(s, "TAKE MILK BASKET", t0=5)
    assert ev[-1].replaced == BUTTER and s.current.instruction == MILK


def test_invalid_sequence_is_rejected_and_cleared():
    s = ControlSession("object")
    ev = run(s, "PICK PHONE")
    assert isinstance(ev[-1], Rejected) and ev[-1].code == "unknown_object"
    assert "phone" in ev[-1].reason and ev[-1].glosses == ("PICK", "PHONE")
    assert s.pending == ()
    ev = run(s, "BUTTER", t0=5)
    assert isinstance(ev[-1], Rejected) and ev[-1].code == "syntax"


def test_an_action_sign_that_cannot_continue_starts_a_new_command():
    s = ControlSession("object")
    ev = run(s, "PICK BUTTER TAKE MILK BASKET")
    assert isinstance(ev[2], Discarded) and ev[2].glosses == ("PICK", "BUTTER")
    assert isinstance(ev[3], Partial) and ev[3].glosses == ("TAKE",)
    assert isinstance(ev[-1], CommandPending) and ev[-1].translation.instruction == MILK


def test_a_false_start_is_dropped_and_the_command_before_it_continues():
    """PICK read from the first frames of PUT (or a signer restarting a sign): a lone action
    sign abandoned at once for another action carries nothing, so the sequence it discarded
    continues with the second, and still waits for YES."""
    s = ControlSession("object")
    ev = run(s, "PICK BUTTER PICK PUT IN BASKET")
    assert [e.glosses for e in ev if isinstance(e, Discarded)] == [("PICK", "BUTTER"), ("PICK",)]
    assert "false start: PICK followed at once by PUT; PICK BUTTER continues" in ev[4].reason
    assert isinstance(ev[-1], CommandPending) and ev[-1].translation.instruction == BUTTER
    assert s.current is None
    assert s.feed("YES", 9.0)[0].instruction == BUTTER
    # off: the old reading (the second PICK starts a new command, PUT another, no instruction)
    off = ControlSession("object", ControlConfig(repair_false_starts=False))
    ev = run(off, "PICK BUTTER PICK PUT IN BASKET YES")
    assert off.current is None and not any(isinstance(e, CommandPending) for e in ev)


@pytest.mark.parametrize("glosses,pending", [
    ("PICK BUTTER PICK MILK PUT IN", ("PICK", "MILK", "PUT", "IN")),  # a real restart: kept
    ("PICK BUTTER TAKE MILK", ("TAKE", "MILK")),  # the new action got its object
    ("PICK BUTTER PICK NO PUT", ("PUT",)),  # NO in between: nothing to continue
    ("PICK BUTTER PICK STOP PUT", ("PUT",)),  # STOP clears everything
    ("PICK BUTTER OPEN PICK", ("PICK",)),  # PICK BUTTER PICK does not parse: no repair
    ("PICK BUTTER PICK PUT PICK", ("PICK",)),  # one repair, then a plain new command
])
def test_false_start_repair_applies_only_to_a_lone_action_abandoned_at_once(glosses, pending):
    s = ControlSession("object")
    run(s, glosses)
    assert s.pending == pending


def test_waiting_command_is_protected_from_stray_glosses_and_replaced_by_a_new_action():
    s = ControlSession("object")
    run(s, "PICK BUTTER BASKET")
    ev = s.feed("LEFT", 2.0)
    assert isinstance(ev[0], Ignored) and "YES" in ev[0].reason
    ev = s.feed("MILK", 2.5)
    assert isinstance(ev[0], Ignored)
    assert s.waiting.instruction == BUTTER
    ev = run(s, "TAKE MILK BASKET", t0=3)
    assert isinstance(ev[0], Discarded) and "replaced" in ev[0].reason
    assert s.waiting.instruction == MILK
    assert isinstance(s.feed("YES", 5)[0], InstructionConfirmed)


def test_stale_partial_sequence_expires():
    s = ControlSession("object", ControlConfig(reset_after_s=4.0))
    run(s, "PICK BUTTER")  # last gloss at t=0.5
    assert s.tick(4.0) == []
    ev = s.tick(4.5)
    assert isinstance(ev[0], Expired) and ev[0].glosses == ("PICK", "BUTTER")
    assert s.pending == ()
    # A gloss after the timeout expires the old sequence first, then starts afresh.
    run(s, "PICK BUTTER", t0=10)
    ev = s.feed("BASKET", 20.0)
    assert isinstance(ev[0], Expired) and isinstance(ev[1], Rejected)


def test_waiting_command_expires_only_with_a_confirm_timeout():
    s = ControlSession("object")
    run(s, "PICK BUTTER BASKET")
    assert s.tick(1000.0) == [] and s.waiting is not None
    s = ControlSession("object", ControlConfig(confirm_timeout_s=5.0))
    run(s, "PICK BUTTER BASKET")
    ev = s.tick(6.0)
    assert isinstance(ev[0], Expired) and s.waiting is None


def test_spelled_word_ends_with_a_pause():
    s = ControlSession("libero_goal", ControlConfig(confirm="none", spell_end_s=1.0))
    ev = run(s, "TURN ON S T O V E")
    assert kinds(ev) == ["partial"] * 7 and s.current is None
    assert s.tick(3.5) == []  # 0.5 s after the last letter
    ev = s.tick(4.0)
    assert isinstance(ev[0], InstructionConfirmed) and ev[0].instruction == "turn on the stove"
    # In confirm mode the pause shows the command; YES runs it; more letters can follow first.
    s = ControlSession("libero_goal")
    run(s, "PUT BOTTLE ON R A C")
    ev = s.tick(10.0)
    assert isinstance(ev[0], CommandPending)
    ev = s.feed("K", 10.5)
    assert isinstance(ev[0], Partial) and s.pending[-1] == "K"
    assert s.feed("YES", 11.0)[0].instruction == "put the wine bottle on the rack"


def test_yes_ends_a_spelled_word():
    s = ControlSession("libero_goal", ControlConfig(confirm="none"))
    run(s, "TURN ON S T O V E")
    ev = s.feed("YES", 3.6)
    assert isinstance(ev[0], InstructionConfirmed)


def test_idle_and_time_checks():
    s = ControlSession("object")
    assert isinstance(s.feed("IDLE", 0)[0], Ignored)
    s.feed("PICK", 0.2)
    ev = s.feed("HELLO", 0.4)  # outside the command vocabulary: ignored, sequence kept
    assert isinstance(ev[0], Ignored) and "HELLO" in ev[0].reason and s.pending == ("PICK",)
    s.reset()
    s.feed("PICK", 1.0)
    with pytest.raises(InputError, match="backwards"):
        s.feed("BUTTER", 0.5)


def test_events_serialise():
    s = ControlSession("object")
    ev = run(s, "PICK BUTTER BASKET YES STOP")
    dicts = [e.to_dict() for e in ev]
    assert [d["event"] for d in dicts] == ["partial", "partial", "pending", "confirmed", "stop"]
    assert dicts[3]["translation"]["instruction"] == BUTTER
    assert dicts[4]["stopped"] == BUTTER


def test_config_validation():
    with pytest.raises(ValueError, match="confirm"):
        ControlConfig(confirm="maybe")
    with pytest.raises(ValueError, match="reset_after_s"):
        ControlConfig(reset_after_s=0)
    with pytest.raises(ValueError, match="shorter"):
        ControlConfig(spell_end_s=7, reset_after_s=6)
    with pytest.raises(KeyError, match="no-confirm"):
        get_control_preset("auto")


def test_fed_from_stabilizer_commits():
    s = ControlSession("goal")
    commits = [CommitEvent(gl, 0.4 * i, 12 * i, 0.9) for i, gl in
               enumerate(["PUT", "BOWL", "ON", "PLATE", "YES"])]
    ev = s.feed_all([(c.gloss, c.t) for c in commits])
    assert ev[-1].instruction == "put the bowl on the plate"


CONTROL_ALPHABET = ["PICK", "PUT", "BUTTER", "BASKET", "MILK", "YES", "NO", "STOP", "LEFT"]


def test_exhaustive_short_sequences_keep_the_invariants():
    """Every sequence of up to 4 glosses over a small alphabet: STOP always halts, YES only
    runs a complete command, the running instruction changes only on a confirmation or STOP."""
    for n in range(1, 5):
        for seq in itertools.product(CONTROL_ALPHABET, repeat=n):
            s = ControlSession("object")
            for i, gloss in enumerate(seq):
                before = s.current
                waiting = s.waiting
                ev = s.feed(gloss, float(i))
                last = ev[-1]
                if gloss == "STOP":
                    assert isinstance(last, Stop) and s.current is None and s.pending == ()
                elif isinstance(last, InstructionConfirmed):
                    assert gloss == "YES" and waiting is not None
                    assert last.translation == waiting and s.current == waiting
                else:
                    assert s.current == before
                if gloss == "NO":
                    assert s.pending == () and s.waiting is None


def test_probability_stream_through_buffer_and_session_gives_the_instruction():
    """Synthetic recognizer output for PICK BUTTER PUT IN BASKET YES with idle gaps and
    flickers -> the paper's buffer -> the session -> the confirmed instruction."""
    import numpy as np

    from signvla.stream.stabilizer import BufferStabilizer, run_stream
    from signvla.vocab import IDLE, get_vocabulary

    vocab = get_vocabulary("commands+idle")
    rng = np.random.default_rng(7)
    signs = ["PICK", "BUTTER", "PUT", "IN", "BASKET", "YES"]
    labels: list[str] = []
    for s in signs:
        labels += [IDLE] * int(rng.integers(4, 9)) + [s] * int(rng.integers(6, 12))
        labels.insert(len(labels) - 3, "BOX")  # a one-frame flicker inside every sign
    labels += [IDLE] * 10
    probs = []
    for lab in labels:
        p = rng.uniform(0, 0.02, len(vocab))
        p[vocab.index(lab)] = rng.uniform(0.7, 0.95)
        probs.append(p / p.sum())
    t = np.arange(len(labels)) / 30.0
    commits = [e for e in run_stream(BufferStabilizer(vocab), probs, t) if e is not None]
    assert [c.gloss for c in commits] == signs
    session = ControlSession("object")
    events = session.feed_all([(c.gloss, c.t) for c in commits])
    assert isinstance(events[-1], InstructionConfirmed)
    assert events[-1].instruction == BUTTER


STATES = ["", "PICK", "PICK B", "PICK BUTTER", "PICK BUTTER PUT IN BASKET",
          "PICK BUTTER PUT IN BASKET YES", "PICK BUTTER PICK", "PICK A L", "OPEN"]


@pytest.mark.parametrize("scene", ["object", "goal"])
@pytest.mark.parametrize("prefix", STATES)
def test_acts_on_is_what_feed_does_and_changes_nothing(scene, prefix):
    """Exhaustive over the live vocabulary: ``acts_on(g)`` is True exactly when feeding ``g``
    now gives an event other than Ignored / Rejected, and asking leaves the session as it was."""
    import copy

    from signvla.vocab import get_vocabulary

    s = ControlSession(scene)
    run(s, prefix)
    t = 10.0
    s.tick(t)
    key, pending, waiting = s.state_key(), s.pending, s.waiting
    for g in get_vocabulary("signs+idle").glosses:
        answer = s.acts_on(g)
        assert (s.state_key(), s.pending, s.waiting) == (key, pending, waiting)
        trial = copy.deepcopy(s)
        events = trial.feed(g, t)
        acted = any(not isinstance(e, (Ignored, Rejected)) for e in events)
        assert answer == acted, (prefix, g, events)
    glosses = get_vocabulary("signs+idle").glosses
    assert s.acting(glosses) == tuple(s.acts_on(g) for g in glosses)
    s.feed("NO", t)  # the state changes: the cached answer must too
    assert s.acting(glosses) == tuple(s.acts_on(g) for g in glosses)
    assert s.acts_on("STOP") and s.acts_on("PICK")
    assert s.acts_on("YES") == (s.waiting is not None)
    assert not s.acts_on("IDLE") and not s.acts_on("HELLO")
