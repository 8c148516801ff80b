"""Fingerspelled words -> the scene's object words, with a tolerance for recognition errors.

A run of consecutive letter glosses (``K E T C H U P``) is one spelled word. It is compared with
the scene's *lexicon*: every word of every object name and alias, and every multi-word name or
alias written without spaces (``ALPHABETSOUP``, ``BBQSAUCE``). The cost of spelled ``s`` against
lexicon word ``w``:

* 0 when ``s == w``, or ``s`` equals ``w`` with doubled letters written once (``BQ`` for
  ``bbq``, ``DRESING`` for ``dressing``: a held handshape commits once, see docs/streaming.md);
* the number of edits (a wrong, missing or extra letter; a swap of two letters is two edits)
  from ``w`` or from its collapsed form, when that is within ``w``'s tolerance: one edit for
  words of :data:`MIN_TOLERANT_LEN` letters or more, two for words of :data:`LONG_WORD_LEN`
  or more (``ALPHABTSOUP`` for alphabet soup: a live recogniser drops letters of long words
  signed fast, and one error in twelve letters is not the same evidence as one in four);
* otherwise no match.

The word with the lowest cost wins; a tie between different words at that cost is ambiguous
and nothing is chosen. Short words (``oj``, ``box``) must be spelled exactly, because one edit
on two or three letters reaches too many words.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from signvla.language.scenes import Scene

MIN_TOLERANT_LEN = 4  # shorter words must be spelled exactly
LONG_WORD_LEN = 10  # words this long tolerate two edits


def tolerance(word: str) -> int:
    """How many edits a spelled ``word`` may be off (see the module docstring)."""
    n = len(word)
    return 0 if n < MIN_TOLERANT_LEN else (1 if n < LONG_WORD_LEN else 2)


def collapse_doubles(word: str) -> str:
    """``"dressing" -> "dresing"``: runs of one letter written once."""
    out = []
    for ch in word:
        if not out or out[-1] != ch:
            out.append(ch)
    return "".join(out)


def edit_distance(a: str, b: str, limit: int = 3) -> int:
    """Levenshtein distance, cut off at ``limit`` (enough for a tolerance of two)."""
    if abs(len(a) - len(b)) >= limit:
        return limit
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i] + [0] * len(b)
        for j, cb in enumerate(b, 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb))
        if min(cur) >= limit:
            return limit
        prev = cur
    return min(prev[-1], limit)


def spelling_cost(spelled: str, word: str) -> int | None:
    """0 exact (doubles may be single), the edits when within tolerance, None no match."""
    s, w = spelled.lower(), word.lower()
    cw = collapse_doubles(w)
    if s in (w, cw):
        return 0
    tol = tolerance(w)
    if tol == 0:
        return None
    d = min(edit_distance(s, w), edit_distance(s, cw))
    return d if d <= tol else None


@lru_cache(maxsize=64)
def _lexicon(scene: Scene) -> tuple[tuple[str, tuple[str, ...]], ...]:
    lex: dict[str, tuple[str, ...]] = {}
    for o in scene.objects:
        for phrase in (o.name, *o.aliases):
            words = tuple(phrase.split())
            for w in words:
                lex.setdefault(w, (w,))
            if len(words) > 1:
                lex.setdefault("".join(words), words)
    return tuple(lex.items())


def lexicon(scene: Scene) -> dict[str, tuple[str, ...]]:
    """Spellable word -> the words it stands for (``"bbqsauce" -> ("bbq", "sauce")``)."""
    return dict(_lexicon(scene))


@dataclass(frozen=True)
class SpellingMatch:
    """How one spelled word was read."""

    spelled: str  # the letters as committed, lower case
    words: tuple[str, ...] | None  # the lexicon words it stands for, or None
    cost: int | None  # 0 exact, 1-2 corrected (edits), None no match / ambiguous
    candidates: tuple[str, ...] = ()  # the tied lexicon words, when ambiguous

    @property
    def ambiguous(self) -> bool:
        return self.words is None and len(self.candidates) > 1


def match_spelling(spelled: str, scene: Scene) -> SpellingMatch:
    """Read a spelled word against the scene's lexicon (never picks between tied words)."""
    return _match_spelling(spelled.lower(), scene)


@lru_cache(maxsize=4096)
def _match_spelling(s: str, scene: Scene) -> SpellingMatch:
    best: int | None = None
    hits: list[str] = []
    for w in lexicon(scene):
        c = spelling_cost(s, w)
        if c is None:
            continue
        if best is None or c < best:
            best, hits = c, [w]
        elif c == best:
            hits.append(w)
    if best is None:
        return SpellingMatch(s, None, None)
    lex = lexicon(scene)
    readings = {lex[w] for w in hits}
    if len(readings) > 1:
        return SpellingMatch(s, None, None, tuple(sorted(hits)))
    return SpellingMatch(s, lex[hits[0]], best, tuple(hits))
