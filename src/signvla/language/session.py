"""YES / NO / STOP: the control state machine between committed glosses and the robot.

Fed one committed gloss at a time (with its timestamp), a :class:`ControlSession` keeps a
*pending* gloss sequence and the *current* (confirmed, executing) instruction, and emits events:

* command glosses accumulate in the pending sequence, which the translator reads after every
  gloss: :class:`Partial` while it is a valid beginning, :class:`CommandPending` once it is a
  complete command (with ``confirm="yes"`` it now waits for YES or NO), :class:`Rejected` when no
  continuation can make it valid (the pending sequence is cleared; an *action* sign that cannot
  continue the sequence instead starts a new one, emitting :class:`Discarded` for the old);
* ``YES`` confirms a complete pending command -> :class:`InstructionConfirmed`, which replaces
  the current instruction (the paper: the confirmed instruction is held until a new one is
  confirmed); ``YES`` with nothing complete pending -> :class:`Ignored`;
* ``NO`` discards the pending sequence (:class:`Discarded`); it does not touch the running
  instruction - that is STOP's job;
* glosses outside the command vocabulary (a recognizer trained on more signs) and IDLE are
  :class:`Ignored` and leave the pending sequence as it was;
* ``STOP`` at any time -> :class:`Stop`: the current instruction and the pending sequence are
  dropped at once; the robot must halt;
* while a complete command waits for YES, a stray gloss that would make it invalid is
  :class:`Ignored` (the pending command is kept), and a new action sign replaces it;
* a *false start* is repaired (``repair_false_starts``): when an action sign that just started a
  new command (discarding the pending sequence) is followed at once by another action sign
  that cannot continue it, the first is dropped and the discarded sequence continues with the
  second where that parses (``PICK BUTTER PICK PUT IN BASKET`` -> ``PICK BUTTER PUT IN
  BASKET``; a :class:`Discarded` event names the dropped sign). Signers restart a sign, and a
  recognizer reading the first frames of PUT as PICK inserts one; a lone verb abandoned for
  another carries nothing, and the repaired command still waits for YES;
* with ``confirm="none"`` a complete command is confirmed as soon as it parses;
* timeouts (checked on every gloss and by :meth:`ControlSession.tick`): after
  ``spell_end_s`` without a gloss, a sequence that ends in a fingerspelled word (or in an
  object name that could still grow) is read as finished; after ``reset_after_s`` an
  incomplete sequence is dropped (:class:`Expired`); a complete command waiting for YES expires
  after ``confirm_timeout_s`` (None = never).

Given a deterministic translator (the grammar), the session is a pure function of its inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from copy import deepcopy
from dataclasses import dataclass, field, replace

from signvla.errors import InputError
from signvla.language.command import Incomplete, Rejection, Translation
from signvla.language.grammar import GrammarTranslator, Translator
from signvla.vocab import GLOSS_KIND, IDLE, GlossKind

CONFIRM_RULES = ("yes", "none")


@dataclass(frozen=True)
class ControlConfig:
    """How commands are confirmed and when stale sequences are dropped (seconds)."""

    confirm: str = "yes"  # "yes": complete commands wait for YES/NO; "none": execute at once
    reset_after_s: float | None = 6.0  # an incomplete sequence idle this long is dropped
    confirm_timeout_s: float | None = None  # a command waiting for YES expires (None: waits)
    spell_end_s: float = 1.0  # pause that ends a trailing fingerspelled word / object name
    # an action sign that started a new command and is followed at once by another action
    # that cannot continue it is a false start: it is dropped and the sequence it discarded
    # continues with the new action, where that parses (see the module docstring)
    repair_false_starts: bool = True

    def __post_init__(self) -> None:
        if self.confirm not in CONFIRM_RULES:
            raise ValueError(f"ControlConfig.confirm {self.confirm!r}; choose one of: "
                             f"{', '.join(CONFIRM_RULES)}")
        for name in ("reset_after_s", "confirm_timeout_s"):
            v = getattr(self, name)
            if v is not None and not (float(v) > 0):
                raise ValueError(f"ControlConfig.{name} must be > 0 or None, got {v!r}")
        if not (float(self.spell_end_s) > 0):
            raise ValueError(f"ControlConfig.spell_end_s must be > 0, got {self.spell_end_s!r}")
        if self.reset_after_s is not None and self.spell_end_s >= self.reset_after_s:
            raise ValueError(f"ControlConfig.spell_end_s ({self.spell_end_s}) must be shorter "
                             f"than reset_after_s ({self.reset_after_s})")


CONTROL_PRESETS: dict[str, ControlConfig] = {
    "confirm": ControlConfig(),
    "no-confirm": ControlConfig(confirm="none"),
}


def get_control_preset(name: str, **overrides) -> ControlConfig:
    """A named control preset; a bad name lists the choices."""
    try:
        cfg = CONTROL_PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown control preset {name!r}; choose one of: "
                       f"{', '.join(CONTROL_PRESETS)}") from None
    return replace(cfg, **overrides) if overrides else cfg


# ----------------------------------------------------------------------------------- events


@dataclass(frozen=True)
class Event:
    t: float  # timestamp of the gloss or tick that caused it
    kind = "event"

    def to_dict(self) -> dict:
        d = {"event": self.kind, "t": self.t}
        for k, v in self.__dict__.items():
            if k == "t":
                continue
            d[k] = v.to_dict() if hasattr(v, "to_dict") else (list(v) if isinstance(v, tuple) else v)
        return d


@dataclass(frozen=True)
class Partial(Event):
    glosses: tuple[str, ...] = ()  # the pending sequence
    expecting: str = ""  # what may come next
    kind = "partial"


@dataclass(frozen=True)
class CommandPending(Event):
    translation: Translation | None = None  # the complete command waiting for YES / NO
    kind = "pending"


@dataclass(frozen=True)
class InstructionConfirmed(Event):
    translation: Translation | None = None  # the command now executing
    replaced: str | None = None  # the instruction it replaced, if one was running
    kind = "confirmed"

    @property
    def instruction(self) -> str:
        return self.translation.instruction if self.translation else ""


@dataclass(frozen=True)
class Discarded(Event):
    glosses: tuple[str, ...] = ()  # the dropped pending sequence
    reason: str = ""  # "NO", or what superseded it
    kind = "discarded"


@dataclass(frozen=True)
class Rejected(Event):
    glosses: tuple[str, ...] = ()  # the rejected sequence (now cleared)
    reason: str = ""  # the translator's reason
    code: str = ""  # the rejection code
    kind = "rejected"


@dataclass(frozen=True)
class Expired(Event):
    glosses: tuple[str, ...] = ()  # the dropped pending sequence
    reason: str = ""  # which timeout
    kind = "expired"


@dataclass(frozen=True)
class Stop(Event):
    discarded: tuple[str, ...] = ()  # the pending sequence dropped with it
    stopped: str | None = None  # the instruction that was running, if any
    kind = "stop"


@dataclass(frozen=True)
class Ignored(Event):
    gloss: str = ""  # the gloss that had no effect
    reason: str = ""  # why
    kind = "ignored"


# ---------------------------------------------------------------------------------- session


@dataclass
class _State:
    pending: list[str] = field(default_factory=list)
    waiting: Translation | None = None  # complete pending command (confirm mode)
    current: Translation | None = None  # confirmed, executing
    last_t: float | None = None  # time of the last pending gloss
    now: float | None = None  # latest time seen
    restart: list[str] | None = None  # what the lone pending action sign discarded


class ControlSession:
    """The YES/NO/STOP state machine (see the module docstring for the exact rules)."""

    def __init__(self, translator: Translator | str = "object",
                 config: ControlConfig | None = None) -> None:
        self.translator = (GrammarTranslator(translator) if isinstance(translator, str)
                           else translator)
        self.config = config or CONTROL_PRESETS["confirm"]
        self._s = _State()
        self._acting_key: tuple | None = None  # cache of acting()
        self._acting: tuple[bool, ...] = ()

    # -- read-only views
    @property
    def pending(self) -> tuple[str, ...]:
        return tuple(self._s.pending)

    @property
    def waiting(self) -> Translation | None:
        """The complete command waiting for YES (confirm mode), if any."""
        return self._s.waiting

    @property
    def current(self) -> Translation | None:
        """The confirmed instruction being executed, if any."""
        return self._s.current

    def reset(self) -> None:
        self._s = _State()

    # -- inputs
    def _clock(self, t: float) -> float:
        t = float(t)
        if self._s.now is not None and t < self._s.now:
            raise InputError(f"time went backwards: {t} after {self._s.now}")
        self._s.now = t
        return t

    def tick(self, t: float) -> list:
        """Apply the timeouts at time ``t`` (call it when no gloss arrives, e.g. per frame)."""
        t = self._clock(t)
        s, cfg = self._s, self.config
        if not s.pending or s.last_t is None:
            return []
        idle = t - s.last_t
        if s.waiting is not None:
            if cfg.confirm_timeout_s is not None and idle >= cfg.confirm_timeout_s:
                return [self._clear(Expired(t, tuple(s.pending),
                                            f"not confirmed within {cfg.confirm_timeout_s:g} s"))]
            return []
        if idle >= cfg.spell_end_s:
            r = self.translator.translate(s.pending, final=True)
            if isinstance(r, Translation):
                return [self._complete(r, t)]
        if cfg.reset_after_s is not None and idle >= cfg.reset_after_s:
            return [self._clear(Expired(t, tuple(s.pending),
                                        f"incomplete for {cfg.reset_after_s:g} s"))]
        return []

    def feed(self, gloss: str, t: float) -> list:
        """One committed gloss at time ``t`` -> the events it causes (timeouts first)."""
        events = self.tick(t)
        return self._apply(str(gloss).strip().upper(), t, events)

    def acts_on(self, gloss: str) -> bool:
        """Whether ``gloss``, committed now, would change anything: STOP and action signs
        always; YES when a command is complete; NO when something is pending; any other sign
        when it continues the pending sequence. Ignored glosses and those the grammar would
        reject (clearing the sequence) do not. Nothing changes: the rules are run on a copy of
        the state, so the answer is exactly what :meth:`feed` would do (timeouts aside)."""
        g = str(gloss).strip().upper()
        if g == "STOP" or GLOSS_KIND.get(g) == GlossKind.ACTION:
            return True
        saved, self._s = self._s, deepcopy(self._s)
        try:
            events = self._apply(g, self._s.now if self._s.now is not None else 0.0, [])
        finally:
            self._s = saved
        return any(not isinstance(e, (Ignored, Rejected)) for e in events)

    def state_key(self) -> tuple:
        """What :meth:`acts_on` depends on: equal keys give equal answers."""
        s = self._s
        return (tuple(s.pending), s.waiting is not None, s.current is not None,
                tuple(s.restart) if s.restart is not None else None)

    def acting(self, glosses: Sequence[str]) -> tuple[bool, ...]:
        """:meth:`acts_on` for each of ``glosses`` (a recognizer's classes), cached until the
        state changes: what the buffer's grammar prior asks on every model step."""
        key = (self.state_key(), tuple(glosses))
        if self._acting_key != key:
            self._acting = tuple(self.acts_on(g) for g in glosses)
            self._acting_key = key
        return self._acting

    def _apply(self, g: str, t: float, events: list) -> list:
        s = self._s
        kind = GLOSS_KIND.get(g)
        if g == "STOP":
            ev = Stop(t, tuple(s.pending), s.current.instruction if s.current else None)
            s.pending, s.waiting, s.current, s.last_t, s.restart = [], None, None, None, None
            return [*events, ev]
        if g == "YES":
            return [*events, self._yes(t)]
        if g == "NO":
            if not s.pending:
                return [*events, Ignored(t, g, "nothing pending to discard (STOP halts the robot)")]
            return [*events, self._clear(Discarded(t, tuple(s.pending), "NO"))]
        if g == IDLE:
            return [*events, Ignored(t, g, "IDLE is not a command sign")]
        if kind is None:
            # A recognizer with a larger vocabulary (e.g. 200 signs) may commit glosses the
            # grammar has no role for; they must not destroy a sequence in progress.
            return [*events, Ignored(t, g, f"{g} is not one of the command signs or letters")]
        is_action = kind == GlossKind.ACTION
        restart, s.restart = s.restart, None  # only the very next grammar gloss may use it
        if s.waiting is not None and is_action:
            events.append(Discarded(t, tuple(s.pending), f"replaced by a new command ({g})"))
            s.pending, s.waiting = [], None
        r = self.translator.translate([*s.pending, g], final=False)
        if s.waiting is not None:
            spelling_on = (kind == GlossKind.LETTER and s.pending
                           and GLOSS_KIND.get(s.pending[-1]) == GlossKind.LETTER)
            if not (isinstance(r, Translation) or (isinstance(r, Incomplete) and spelling_on)):
                why = r.reason if isinstance(r, Rejection) else f"expecting {r.expecting}"
                return [*events, Ignored(t, g, f"a complete command is waiting ({why}); sign YES "
                                               f"to run it, NO to discard it, or a new action")]
        if isinstance(r, Rejection):
            if is_action and restart and len(s.pending) == 1 and self.config.repair_false_starts:
                r2 = self.translator.translate([*restart, g], final=False)
                if not isinstance(r2, Rejection):
                    events.append(Discarded(t, tuple(s.pending),
                                            f"false start: {s.pending[0]} followed at once by "
                                            f"{g}; {' '.join(restart)} continues"))
                    s.pending, r = list(restart), r2
            if isinstance(r, Rejection) and is_action and s.pending:
                events.append(Discarded(t, tuple(s.pending), f"a new command started with {g}"))
                old, s.pending = list(s.pending), []
                r = self.translator.translate([g], final=False)
                if not isinstance(r, Rejection):
                    s.restart = old
            if isinstance(r, Rejection):
                seq = (*s.pending, g)
                s.pending, s.waiting, s.last_t = [], None, None
                return [*events, Rejected(t, seq, r.reason, r.code)]
        s.pending.append(g)
        s.last_t = t
        if isinstance(r, Translation):
            return [*events, self._complete(r, t)]
        s.waiting = None
        return [*events, Partial(t, tuple(s.pending), r.expecting)]

    def feed_all(self, items: Sequence[tuple[str, float]]) -> list:
        """Feed ``(gloss, t)`` pairs in order; all events."""
        out: list = []
        for g, t in items:
            out.extend(self.feed(g, t))
        return out

    # -- internals
    def _complete(self, r: Translation, t: float):
        if self.config.confirm == "none":
            return self._confirm(r, t)
        self._s.waiting = r
        return CommandPending(t, r)

    def _confirm(self, r: Translation, t: float) -> InstructionConfirmed:
        s = self._s
        ev = InstructionConfirmed(t, r, s.current.instruction if s.current else None)
        s.current = r
        s.pending, s.waiting, s.last_t = [], None, None
        return ev

    def _yes(self, t: float):
        s = self._s
        if s.waiting is not None:
            return self._confirm(s.waiting, t)
        if not s.pending:
            return Ignored(t, "YES", "nothing pending to confirm")
        r = self.translator.translate(s.pending, final=True)
        if isinstance(r, Translation):
            return self._confirm(r, t)
        if isinstance(r, Incomplete):
            return Ignored(t, "YES", f"the command is not complete yet: expecting {r.expecting}")
        return self._clear(Rejected(t, tuple(s.pending), r.reason, r.code))

    def _clear(self, ev):
        s = self._s
        s.pending, s.waiting, s.last_t, s.restart = [], None, None, None
        return ev
