"""The gloss grammar: committed glosses -> a validated command of the scene, or a reason.

Grammar (``NP`` is an object phrase: one or more object signs and/or fingerspelled words)::

    command   := PICKV [UP] NP [PLACEV] [REL] NP     -> pick_place   PICK BUTTER PUT IN BASKET
               | PICKV [UP] NP REL NP PLACEV [REL] NP -> pick_place  PICK BOWL ON S T O V E
                                                                    PUT ON PLATE
               | PLACEV NP [REL] NP                  -> put          PUT BOWL ON PLATE
               | MOVE NP DIR                         -> move         MOVE CUP LEFT
               | MOVE NP [REL] NP                    -> put          MOVE BOWL ON PLATE
               | TURN ON NP | TURN NP ON             -> turn_on      TURN ON S T O V E
               | OPEN NP                             -> open         OPEN M I D D L E
    PICKV     := PICK | TAKE
    PLACEV    := PUT | PLACE | GIVE
    REL       := IN | ON
    DIR       := LEFT | RIGHT | UP | DOWN

In the second pick rule the object phrase carries where the object is (``BOWL ON STOVE``: "the
black bowl on the stove" of LIBERO-Spatial); the place verb is then required, so the locative
can never be read as the destination. Such phrases resolve like any other, against the scene's
object names and aliases with the relation word inside.

Two adjacent NPs without a sign between them (``PICK CREAM CHEESE BASKET``) are split at every
point; only splits where both halves name scene objects survive, and more than one surviving
reading is ambiguous. IDLE glosses are ignored; YES/NO/STOP are control signs, handled by the
session (:mod:`signvla.language.session`), and rejected inside a command.

Object phrases resolve, in order: exact name or alias (``CREAM CHEESE``, ``B B Q SAUCE``,
``O J``); a single word that is the head noun of exactly one object (``CHEESE`` -> cream cheese;
``SAUCE`` with two sauces is ambiguous); fingerspelled words are first read against the scene
lexicon with the tolerance of :mod:`signvla.language.spelling`. The resolved command must match
one of the scene's tasks (a missing IN/ON is filled in when only one task fits), and the result
carries that task's own instruction string.

``final=False`` is for live sessions: the sequence may still grow, so a trailing fingerspelled
word or a trailing object phrase that is the start of a longer name gives :class:`Incomplete`
rather than a command or a rejection.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from signvla.errors import InputError
from signvla.language.command import (
    Command,
    Incomplete,
    Rejection,
    Result,
    Translation,
)
from signvla.language.scenes import Scene, get_scene
from signvla.language.spelling import match_spelling
from signvla.language.templates import render
from signvla.vocab import GLOSS_KIND, GlossKind

PICK_VERBS = frozenset({"PICK", "TAKE"})
PLACE_VERBS = frozenset({"PUT", "PLACE", "GIVE"})
ACTION_SIGNS = ("PICK", "TAKE", "PUT", "PLACE", "GIVE", "MOVE", "TURN", "OPEN")


@dataclass(frozen=True)
class Token:
    """One lexical unit: a sign, or a run of fingerspelled letters."""

    kind: str  # "verb", "rel", "dir" or "noun"
    value: str  # verb gloss, relation/direction word, or noun word (letters for spelled words)
    start: int  # index of its first gloss in the input
    glosses: tuple[str, ...]  # the glosses it came from
    spelled: bool = False  # True for a fingerspelled word

    @property
    def text(self) -> str:
        return " ".join(self.glosses)


def lex(glosses: Sequence[str]) -> tuple[list[Token], Rejection | None]:
    """Glosses -> tokens; unknown and control glosses give a rejection.

    A word sign repeated right after itself counts once (``PICK MILK MILK`` = ``PICK MILK``):
    many ASL nouns are made with a repeated movement (MILK squeezes twice), so a streaming
    recogniser may commit them twice, and no command in the catalog repeats a word. Repeated
    letters are kept: ``B B Q`` spells BBQ."""
    g = tuple(str(x).strip().upper() for x in glosses)
    tokens: list[Token] = []
    letters: list[str] = []
    letters_at = 0

    def flush() -> None:
        if letters:
            tokens.append(Token("noun", "".join(letters).lower(), letters_at, tuple(letters),
                                spelled=True))
            letters.clear()

    for i, gloss in enumerate(g):
        kind = GLOSS_KIND.get(gloss)
        if kind is None:
            spell = (f"; to name it, fingerspell it: {' '.join(gloss)}"
                     if gloss.isalpha() and len(gloss) > 1 else "")
            return tokens, Rejection(g, f"{gloss!r} (gloss {i + 1}) is not one of the 33 command "
                                        f"signs, a letter A-Z or IDLE{spell}", "unknown_gloss")
        if kind == GlossKind.IDLE:
            continue
        if kind == GlossKind.CONTROL:
            return tokens, Rejection(g, f"{gloss} (gloss {i + 1}) is a control sign: YES confirms, "
                                        f"NO discards and STOP halts a command; it is not part of "
                                        f"one", "control")
        if kind == GlossKind.LETTER:
            if not letters:
                letters_at = i
            letters.append(gloss)
            continue
        if i > 0 and gloss == g[i - 1]:
            continue  # a reduplicated word sign (see the docstring)
        flush()
        if kind == GlossKind.ACTION:
            tokens.append(Token("verb", gloss, i, (gloss,)))
        elif kind == GlossKind.RELATION:
            tokens.append(Token("rel", gloss.lower(), i, (gloss,)))
        elif kind == GlossKind.DIRECTION:
            tokens.append(Token("dir", gloss.lower(), i, (gloss,)))
        else:
            tokens.append(Token("noun", gloss.lower(), i, (gloss,)))
    flush()
    return tokens, None


# Pattern elements: (op, arg). op: verb / opt_verb / opt_dir / rel / opt_rel / lit_rel / dir / np
# / np_loc (an object phrase with a locative inside: NOUNS REL NOUNS)
_RULES: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = (
    ("pick_place", (("verb", PICK_VERBS), ("opt_dir", frozenset({"up"})), ("np", "object"),
                    ("opt_verb", PLACE_VERBS), ("opt_rel", None), ("np", "target"))),
    ("pick_place", (("verb", PICK_VERBS), ("opt_dir", frozenset({"up"})), ("np_loc", "object"),
                    ("verb", PLACE_VERBS), ("opt_rel", None), ("np", "target"))),
    ("put", (("verb", PLACE_VERBS), ("np", "object"), ("opt_rel", None), ("np", "target"))),
    ("move", (("verb", frozenset({"MOVE"})), ("np", "object"),
              ("dir", frozenset({"left", "right", "up", "down"})))),
    ("put", (("verb", frozenset({"MOVE"})), ("np", "object"), ("opt_rel", None),
             ("np", "target"))),
    ("turn_on", (("verb", frozenset({"TURN"})), ("lit_rel", "on"), ("np", "object"))),
    ("turn_on", (("verb", frozenset({"TURN"})), ("np", "object"), ("lit_rel", "on"))),
    ("open", (("verb", frozenset({"OPEN"})), ("np", "object"))),
)


def _describe(op: str, arg: object) -> str:
    if op in ("verb", "opt_verb"):
        return "/".join(sorted(arg))  # type: ignore[arg-type]
    if op == "opt_dir":
        return "UP"
    if op in ("rel", "opt_rel"):
        return "IN/ON"
    if op == "lit_rel":
        return str(arg).upper()
    if op == "dir":
        return "a direction (LEFT/RIGHT/UP/DOWN)"
    if op == "np_loc":
        return "the object and where it is (e.g. BOWL ON PLATE)"
    return "the target object" if arg == "target" else "the object"


@dataclass
class _Match:
    action: str
    binds: dict  # role -> list[Token] | str
    full: bool
    expecting: list[str]  # for prefixes: what may come next
    open_np: str | None  # role of an NP that reaches the end of the input (could grow)


def _noun_run(tokens: list[Token], i: int) -> int:
    """How many object-word tokens start at ``i`` (an object phrase's longest extent)."""
    n = 0
    while i + n < len(tokens) and tokens[i + n].kind == "noun":
        n += 1
    return n


def _match(rule_action: str, pat, tokens: list[Token], fail: list) -> Iterator[_Match]:
    n = len(tokens)

    def go(pi: int, ti: int, binds: dict, open_np: str | None) -> Iterator[_Match]:
        if ti == n:
            rest = pat[pi:]
            req = [i for i, (op, _) in enumerate(rest) if not op.startswith("opt_")]
            if not req:
                yield _Match(rule_action, dict(binds), True, [], open_np)
            else:
                upto = rest[: req[0] + 1]
                yield _Match(rule_action, dict(binds), False,
                             [_describe(op, a) for op, a in upto], open_np)
            return
        if pi == len(pat):
            fail.append((ti, "the end of the command"))
            return
        op, arg = pat[pi]
        tok = tokens[ti]
        if op in ("verb", "opt_verb"):
            if tok.kind == "verb" and tok.value in arg:  # type: ignore[operator]
                yield from go(pi + 1, ti + 1, {**binds, f"verb{pi}": tok.value}, None)
            else:
                fail.append((ti, _describe(op, arg)))
            if op == "opt_verb":
                yield from go(pi + 1, ti, binds, open_np)
        elif op in ("opt_dir", "dir"):
            if tok.kind == "dir" and tok.value in arg:  # type: ignore[operator]
                yield from go(pi + 1, ti + 1, {**binds, "direction": tok.value}, None)
            else:
                fail.append((ti, _describe(op, arg)))
            if op == "opt_dir":
                yield from go(pi + 1, ti, binds, open_np)
        elif op in ("rel", "opt_rel", "lit_rel"):
            if tok.kind == "rel" and (op != "lit_rel" or tok.value == arg):
                b = binds if op == "lit_rel" else {**binds, "relation": tok.value}
                yield from go(pi + 1, ti + 1, b, None)
            else:
                fail.append((ti, _describe(op, arg)))
            if op == "opt_rel":
                yield from go(pi + 1, ti, binds, open_np)
        elif op == "np":
            run = _noun_run(tokens, ti)
            if run == 0:
                fail.append((ti, _describe(op, arg)))
                return
            for k in range(1, run + 1):
                yield from go(pi + 1, ti + k, {**binds, arg: tokens[ti:ti + k]},
                              arg if ti + k == n else None)
        elif op == "np_loc":
            run = _noun_run(tokens, ti)
            if run == 0:
                fail.append((ti, _describe(op, arg)))
                return
            j = ti + run  # the relation must follow the whole first noun run
            if j == n:
                return  # no locative signed yet: the plain pick rule reads this prefix
            if tokens[j].kind != "rel":
                fail.append((j, "IN/ON"))
                return
            run2 = _noun_run(tokens, j + 1)
            if run2 == 0:
                if j + 1 == n:  # "PICK BOWL ON": the place of the object may follow
                    yield _Match(rule_action, dict(binds), False, ["where the object is"], None)
                else:
                    fail.append((j + 1, _describe(op, arg)))
                return
            for k in range(1, run2 + 1):
                end = j + 1 + k
                yield from go(pi + 1, end, {**binds, arg: tokens[ti:end]},
                              arg if end == n else None)

    yield from go(0, 0, {}, None)


@dataclass(frozen=True)
class _NP:
    name: str | None  # resolved object name
    error: Rejection | None  # why it does not resolve
    viable: bool  # could still become an object as more glosses arrive
    extendable: bool  # resolved, but also the start of a longer object phrase
    notes: tuple[str, ...] = ()


def _phrases(scene: Scene) -> list[tuple[tuple[str, ...], str]]:
    return [(tuple(p.split()), o.name) for o in scene.objects for p in (o.name, *o.aliases)]


def resolve_phrase(tokens: Sequence[Token], scene: Scene, glosses: tuple[str, ...],
                   trailing: bool = False, final: bool = True) -> _NP:
    """An object phrase's tokens -> the scene object it names (see the module docstring)."""
    words: list[str] = []
    notes: list[str] = []
    text = " ".join(t.text for t in tokens)
    for i, tok in enumerate(tokens):
        if not tok.spelled:
            words.append(tok.value)
            continue
        m = match_spelling(tok.value, scene)
        last = trailing and i == len(tokens) - 1
        if m.words is None:
            if last and not final:
                return _NP(None, None, True, False)
            if m.ambiguous:
                return _NP(None, Rejection(
                    glosses, f"fingerspelled {tok.value.upper()!r} is equally close to "
                             f"{' and '.join(repr(c) for c in m.candidates)}; spell it again",
                    "ambiguous", scene.name, m.candidates), False, False)
            return _NP(None, Rejection(
                glosses, f"fingerspelled {tok.value.upper()!r} matches no object word of scene "
                         f"{scene.name!r} (one wrong, missing or extra letter is tolerated in "
                         f"words of 4+ letters); objects: {', '.join(scene.object_names)}",
                "unknown_object", scene.name), False, False)
        joined = "".join(m.words)
        if m.cost or tok.value != joined:
            notes.append(f"fingerspelled {tok.value.upper()} read as {' '.join(m.words)!r}")
        words.extend(m.words)
    phrase = tuple(words)
    table = _phrases(scene)
    longer = any(len(p) > len(phrase) and p[: len(phrase)] == phrase for p, _ in table)
    can_grow = trailing and not final
    exact = {name for p, name in table if p == phrase}
    if len(exact) == 1:
        return _NP(exact.pop(), None, True, can_grow and longer, tuple(notes))
    if len(phrase) == 1:
        heads = sorted({o.name for o in scene.objects if o.head == phrase[0]})
        if len(heads) == 1:
            notes.append(f"{text} read as {heads[0]!r} (the scene's only {phrase[0]})")
            return _NP(heads[0], None, True, can_grow and longer, tuple(notes))
        if len(heads) > 1:
            err = Rejection(glosses, f"{text} is ambiguous in scene {scene.name!r}: it could be "
                                     f"{' or '.join(repr(h) for h in heads)}; sign the full name",
                            "ambiguous", scene.name, tuple(heads))
            return _NP(None, err, can_grow and longer, False)
    hint = ""
    starts = sorted({name for p, name in table if len(p) > len(phrase)
                     and p[: len(phrase)] == phrase})
    if starts:
        hint = (f"; {text} is only the start of "
                f"{' / '.join(repr(s) + ' (' + ' '.join(scene.glosses_for(s)) + ')' for s in starts)}")
    err = Rejection(glosses, f"scene {scene.name!r} has no object called {' '.join(phrase)!r} "
                             f"(objects: {', '.join(scene.object_names)}){hint}",
                    "unknown_object", scene.name)
    return _NP(None, err, can_grow and longer, False)


def _task_reason(cmd: Command, scene: Scene) -> str:
    if cmd.family == "place":
        what = f"puts the {cmd.object} {cmd.relation or 'in/on'} the {cmd.target}"
    elif cmd.action == "move":
        what = f"moves the {cmd.object} {cmd.direction}"
    else:
        what = f"{cmd.action.replace('_', ' ')}s the {cmd.object}"
    related = [t.instruction for t in scene.signable_tasks
               if cmd.object in (t.command.object, t.command.target)]
    tail = (f"; its tasks with the {cmd.object}: {'; '.join(related)}" if related
            else f"; nothing in it involves the {cmd.object}")
    return f"scene {scene.name!r} has no task that {what}{tail}"


def validate(cmd: Command, scene: Scene, glosses: tuple[str, ...] = (),
             notes: tuple[str, ...] = (), source: str = "grammar") -> Translation | Rejection:
    """A command -> the scene task it means (its own instruction string), or why not."""
    for part in (cmd.object, cmd.target):
        if part is not None and part not in scene.object_names:
            return Rejection(glosses, f"scene {scene.name!r} has no object {part!r} (objects: "
                                      f"{', '.join(scene.object_names)})", "unknown_object",
                             scene.name)
    if cmd.target is not None and cmd.target == cmd.object:
        return Rejection(glosses, f"the {cmd.object} cannot be put {cmd.relation or 'in'} itself",
                         "no_task", scene.name)
    if scene.open_world:
        if cmd.family == "place" and cmd.relation is None:
            return Rejection(glosses, f"sign IN or ON: put the {cmd.object} in or on the "
                                      f"{cmd.target}?", "ambiguous", scene.name, ("in", "on"))
        return Translation(cmd, render(cmd), scene.name, None, glosses, source, notes)
    tasks = scene.matching_tasks(cmd)
    if not tasks:
        return Rejection(glosses, _task_reason(cmd, scene), "no_task", scene.name)
    if len(tasks) > 1:
        return Rejection(glosses, "ambiguous: sign IN or ON to choose between "
                                  + " / ".join(repr(t.instruction) for t in tasks),
                         "ambiguous", scene.name, tuple(t.instruction for t in tasks))
    t = tasks[0]
    return Translation(t.command, t.instruction, scene.name, t.task_id, glosses, source, notes)


def _build(action: str, binds: dict, names: dict) -> Command:
    return Command(action=action, object=names["object"], target=names.get("target"),
                   relation=binds.get("relation") if action in ("pick_place", "put") else None,
                   direction=binds.get("direction") if action == "move" else None)


def translate(glosses: Sequence[str], scene: Scene | str, final: bool = True) -> Result:
    """Translate a gloss sequence in ``scene`` (see the module docstring for the rules)."""
    if isinstance(scene, str):
        scene = get_scene(scene)
    g = tuple(str(x).strip().upper() for x in glosses)
    tokens, bad = lex(g)
    if bad is not None:
        return Rejection(bad.glosses, bad.reason, bad.code, scene.name)
    if not tokens:
        if final:
            return Rejection(g, "no glosses to translate (IDLE glosses are ignored)", "empty",
                             scene.name)
        return Incomplete(g, "an action sign (" + ", ".join(ACTION_SIGNS) + ")", scene.name)
    if tokens[0].kind != "verb":
        return Rejection(g, f"a command starts with an action sign ({', '.join(ACTION_SIGNS)}); "
                            f"it starts with {tokens[0].text}", "syntax", scene.name)

    fail: list[tuple[int, str]] = []
    translations: dict[tuple, Translation] = {}
    errors: list[tuple[int, int, Rejection]] = []  # (resolved NPs, order, rejection)
    expecting: list[str] = []
    grow = False  # a complete reading whose last object phrase could still grow
    last_spelled = tokens[-1].spelled
    for action, pat in _RULES:
        for m in _match(action, pat, tokens, fail):
            names: dict[str, str] = {}
            notes: list[str] = []
            ok = True
            viable = True
            growing = False  # the trailing object phrase may still become another name
            for role in ("object", "target"):
                if role not in m.binds:
                    continue
                np_ = resolve_phrase(m.binds[role], scene, g, trailing=(m.open_np == role),
                                     final=final)
                if np_.name is None:
                    ok = False
                    viable = viable and np_.viable
                    if np_.error is not None:
                        errors.append((len(names), len(errors), np_.error))
                    if not np_.viable:
                        break
                else:
                    names[role] = np_.name
                    notes.extend(np_.notes)
                    grow = grow or np_.extendable
                    if m.open_np == role and not final:
                        growing = np_.extendable or m.binds[role][-1].spelled
            if not m.full:
                if viable:
                    if not ok and "more of the object's name" not in expecting:
                        expecting.append("more of the object's name")
                    expecting.extend(x for x in m.expecting if x not in expecting)
                continue
            if not ok:
                if viable and m.open_np and "more of the object's name" not in expecting:
                    expecting.append("more of the object's name")
                continue
            cmd = _build(action, m.binds, names)
            res = validate(cmd, scene, g, tuple(notes))
            if isinstance(res, Translation):
                translations.setdefault((res.task_id, res.instruction), res)
            elif growing:
                if "more of the object's name" not in expecting:
                    expecting.append("more of the object's name")
            else:
                errors.append((len(names) + 1, len(errors), res))

    if translations and not final and (last_spelled or grow):
        return Incomplete(g, "the end of the object's name (the next sign, a pause or YES "
                             "ends it)", scene.name)
    if len(translations) == 1:
        return next(iter(translations.values()))
    if len(translations) > 1:
        cands = tuple(t.instruction for t in translations.values())
        return Rejection(g, "ambiguous: the signs can mean " + " or ".join(map(repr, cands)),
                         "ambiguous", scene.name, cands)
    if expecting:
        return Incomplete(g, " or ".join(expecting), scene.name)
    if errors:
        errors.sort(key=lambda e: (-e[0], e[1]))
        r = errors[0][2]
        return Rejection(g, r.reason, r.code, scene.name, r.candidates)
    at = max(t for t, _ in fail) if fail else 0
    want = []
    for t, w in fail:
        if t == at and w not in want:
            want.append(w)
    before = " ".join(x for tok in tokens[:at] for x in tok.glosses)
    got = tokens[at].text if at < len(tokens) else "the end"
    return Rejection(g, f"after {before!r} the grammar expects {' or '.join(want)}, not {got}",
                     "syntax", scene.name)


def task_glosses(scene_name: str, task_id: int) -> tuple[str, ...]:
    """A canonical sign sequence for a task: ``PICK <object> PUT IN <target>`` for pick-and-
    place, ``PUT <object> ON|IN <target>`` for put, ``MOVE <object> LEFT|RIGHT`` for moves;
    objects with no sign are fingerspelled (their letters as glosses). Checked against the
    grammar, so the sequence is guaranteed to mean that task (the demo, the end-to-end
    evaluation and ``translate --list-scenes`` show these)."""
    scene = get_scene(scene_name)
    task = scene.task(task_id)
    cmd = task.command
    if cmd is None:
        raise InputError(f"task {task_id} of {scene_name!r} cannot be signed: {task.unsignable}")
    obj = scene.glosses_for(cmd.object)
    if cmd.action == "move":
        seq = ("MOVE", *obj, cmd.direction.upper())
    elif cmd.target is not None:
        tgt = scene.glosses_for(cmd.target)
        rel = (cmd.relation or "in").upper()
        seq = (("PICK", *obj, "PUT", rel, *tgt) if cmd.action == "pick_place"
               else ("PUT", *obj, rel, *tgt))
    elif cmd.action == "open":
        seq = ("OPEN", *obj)
    elif cmd.action == "turn_on":
        seq = ("TURN", "ON", *obj)
    else:
        raise InputError(f"no canonical sign sequence for action {cmd.action!r}")
    r = translate(seq, scene)
    if getattr(r, "task_id", None) != task_id:
        raise InputError(f"canonical sequence {' '.join(seq)} does not mean task {task_id} "
                         f"of {scene_name!r}: {getattr(r, 'reason', r)}")
    return seq


@runtime_checkable
class Translator(Protocol):
    """Gloss sequence + scene -> command (the seam between stream and policy)."""

    scene: Scene

    def translate(self, glosses: Sequence[str], final: bool = True) -> Result:
        ...


class GrammarTranslator:
    """The default translator: the rule grammar above. Pure and deterministic."""

    name = "grammar"

    def __init__(self, scene: Scene | str) -> None:
        self.scene = get_scene(scene) if isinstance(scene, str) else scene

    def translate(self, glosses: Sequence[str], final: bool = True) -> Result:
        return translate(glosses, self.scene, final=final)
