"""Two recognizers read as one: a gate decides what kind of sign a window holds, an expert
decides which sign of its kind.

Why (issue 18): the live model (command signs + A-Z + IDLE, trained on windows cut from
continuous signing) is the one that knows where a sign starts and ends in a stream and that
reads real fingerspelling, but its real letter data pulls real command signs toward the few
classes real clips exist for (docs/training.md, "What keeps the live model from real command
signs"). The isolated ``commands`` model reads real command signs far better and knows nothing
of letters. Mixing them keeps each where it is good: the gate's probability mass on the
command signs is handed out among them in the expert's proportions; letters and IDLE keep the
gate's probabilities. A wrapper, not a third model: both checkpoints stay as trained and each
is still loadable on its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.recognition.reading import WindowReader

#: how the gate's command mass is split (see :func:`combine`)
RULES = ("poe", "mass", "mass_idle", "top", "rank", "mean")
DEFAULT_RULE = "mass"  # a manifest without "rule" means this


def expert_gloss_list(expert_glosses: Any) -> tuple[str, ...] | None:
    """The glosses a manifest's ``expert_glosses`` names: a vocabulary name of
    :mod:`signvla.vocab` (``"commands"``) or a list of glosses; None means all of the expert's."""
    if expert_glosses is None:
        return None
    if isinstance(expert_glosses, str):
        from signvla.vocab import get_vocabulary

        try:
            return tuple(get_vocabulary(expert_glosses).glosses)
        except (KeyError, ValueError) as exc:
            raise InputError(f"expert_glosses: {exc.args[0]}") from None
    if (not isinstance(expert_glosses, (list, tuple)) or not expert_glosses
            or not all(isinstance(g, str) and g for g in expert_glosses)):
        raise InputError(f"expert_glosses must be a vocabulary name or a non-empty list of "
                         f"glosses, got {expert_glosses!r}")
    return tuple(expert_glosses)


def _group_indices(gate_vocab, expert_vocab, only: Any = None
                   ) -> tuple[np.ndarray, np.ndarray, int | None, int | None]:
    """(indices of the expert's glosses in the gate's vocabulary, the same in the expert's, the
    gate's IDLE index, the expert's IDLE index). ``only`` (:func:`expert_gloss_list`) keeps the
    expert to some of its glosses; the gate alone reads the rest."""
    g_idle, e_idle = gate_vocab.idle_index, expert_vocab.idle_index
    shared = [g for i, g in enumerate(expert_vocab.glosses) if i != e_idle]
    keep = expert_gloss_list(only)
    if keep is not None:
        idle = expert_vocab.glosses[e_idle] if e_idle is not None else None
        unknown = [g for g in keep if g not in shared and g != idle]
        if unknown:
            raise InputError(f"expert_glosses names {', '.join(unknown[:8])}, not signs of the "
                             f"expert's vocabulary {expert_vocab.name!r}")
        wanted = set(keep)
        shared = [g for g in shared if g in wanted]
    missing = [g for g in shared if g not in gate_vocab.glosses]
    if missing:
        raise InputError(f"the expert's glosses {', '.join(missing[:8])} are not in the gate's "
                         f"vocabulary {gate_vocab.name!r}")
    if not shared:
        raise InputError(f"the expert's vocabulary {expert_vocab.name!r} has no sign besides IDLE")
    gi = np.array([gate_vocab.glosses.index(g) for g in shared], np.int64)
    ei = np.array([expert_vocab.glosses.index(g) for g in shared], np.int64)
    return gi, ei, g_idle, e_idle


def combine(p: np.ndarray, q: np.ndarray, gi: np.ndarray, ei: np.ndarray,
            g_idle: int | None, e_idle: int | None, rule: str = DEFAULT_RULE) -> np.ndarray:
    """(B, C_gate) probabilities from the gate's ``p`` (B, C_gate) and the expert's ``q``.

    * ``poe``: the gate's mass on the expert's glosses, split among them in proportion to the
      product of both models' probabilities (a product of experts: where the gate is sure the
      split barely moves, where it hesitates the expert decides);
    * ``mass``: the gate's mass on the expert's glosses, split in the expert's proportions
      among them (the expert's IDLE ignored);
    * ``mass_idle``: the same, but the expert's IDLE share of that mass goes to IDLE (the
      expert can veto a window it does not read as a sign);
    * ``top``: ``mass``, only on windows whose gate argmax is one of the expert's glosses;
      other windows keep the gate's probabilities;
    * ``rank``: the gate's own probabilities on the expert's glosses, handed out again in the
      order of ``poe``'s (the best-ranked gloss gets the gate's largest value, and so on): every
      window keeps the gate's sorted probabilities, so *when* a command sign wins (against IDLE
      or a letter, and for how many frames) is the gate's alone, and only *which* command is
      the mixture's;
    * ``mean``: the two models' probabilities averaged, class by class (an ensemble of two
      models of one vocabulary, e.g. two live models: the expert must hold every gloss of the
      gate, checked when the mixture is built). Two independently trained models err on
      different windows, so their mean reads both domains better than the worse one, and
      unlike the other rules it changes *when* a sign wins as well as which.
    Rows still sum to 1."""
    if rule not in RULES:
        raise InputError(f"unknown mixture rule {rule!r}; choose one of: {', '.join(RULES)}")
    p = np.asarray(p, np.float64)
    q = np.asarray(q, np.float64)
    out = p.copy()
    if rule == "mean":
        if len(gi) + (g_idle is not None) != p.shape[1] or (g_idle is None) != (e_idle is None):
            raise InputError("rule 'mean' needs an expert with every gloss of the gate")
        out[:, gi] = 0.5 * (p[:, gi] + q[:, ei])
        if g_idle is not None:
            out[:, g_idle] = 0.5 * (p[:, g_idle] + q[:, e_idle])
        return out.astype(np.float32)
    mass = p[:, gi].sum(axis=1, keepdims=True)
    qe = q[:, ei]
    if rule == "mass_idle" and e_idle is not None and g_idle is not None:
        out[:, gi] = mass * qe
        out[:, g_idle] += mass[:, 0] * q[:, e_idle]
        out /= out.sum(axis=1, keepdims=True)
        return out.astype(np.float32)
    if rule in ("poe", "rank"):
        qe = qe * p[:, gi]
    if rule == "rank":
        sub = np.empty_like(qe)
        np.put_along_axis(sub, np.argsort(-qe, axis=1, kind="stable"),
                          -np.sort(-p[:, gi], axis=1), axis=1)
        out[:, gi] = sub
        return out.astype(np.float32)
    share = mass * qe / np.maximum(qe.sum(axis=1, keepdims=True), 1e-12)
    if rule == "top":
        rows = np.flatnonzero(np.isin(p.argmax(axis=1), gi))
        out[np.ix_(rows, gi)] = share[rows]
    else:
        out[:, gi] = share
    return out.astype(np.float32)


#: the temperatures :func:`fit_temperature` tries
TEMPERATURES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2)


def fit_temperature(recognizer: Any, clips: Any, batch: int = 256) -> tuple[float, dict[float, float]]:
    """The temperature of ``recognizer``'s logits with the least negative log-likelihood on
    ``clips`` (its validation set), and the NLL of each tried (:data:`TEMPERATURES`).

    Why: a model trained with label smoothing and class weights is under-confident (the shipped
    ``commands`` model: 96 % right on the 253 validation clips of its real sources, with a mean
    top probability of 0.44), and in a mixture its probabilities are compared with the gate's;
    temperature scaling on held-out validation data (Guo et al., 2017) makes them mean what
    they say, and never uses an evaluation signer."""
    from signvla.recognition.sequence import to_windows

    if len(clips) == 0:
        raise InputError("no validation clips to fit the temperature on")
    x, m = to_windows(clips.features, recognizer.window)
    z = np.concatenate([recognizer.logits_batch(x[i:i + batch], m[i:i + batch])
                        for i in range(0, len(x), batch)]).astype(np.float64)
    y = np.asarray(clips.labels, np.int64)
    nll: dict[float, float] = {}
    for t in TEMPERATURES:
        a = z / t
        a -= a.max(axis=1, keepdims=True)
        lp = a - np.log(np.exp(a).sum(axis=1, keepdims=True))
        nll[t] = float(-lp[np.arange(len(y)), y].mean())
    best = min(nll, key=lambda t: (nll[t], -t))
    return best, nll


class MixtureRecognizer(WindowReader):
    """A :class:`signvla.recognition.predict.Recognizer` over the gate's vocabulary from a gate
    and an expert recognizer (same window length and features)."""

    def __init__(self, gate: Any, expert: Any, rule: str = DEFAULT_RULE, path: Any = None,
                 meta: dict | None = None, expert_temperature: float = 1.0,
                 expert_glosses: Any = None) -> None:
        if rule not in RULES:
            raise InputError(f"unknown mixture rule {rule!r}; choose one of: {', '.join(RULES)}")
        t = expert_temperature
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or t <= 0:
            raise InputError(f"expert_temperature must be a number > 0, got {t!r}")
        self.expert_temperature = float(t)
        if int(gate.window) != int(expert.window):
            raise InputError(f"gate and expert windows differ: {gate.window} vs {expert.window}")
        if gate.spec.to_dict() != expert.spec.to_dict():
            raise InputError("gate and expert were trained on different feature specs")
        self.gate, self.expert, self.rule = gate, expert, rule
        self.vocab = gate.vocab
        self.window = int(gate.window)
        self.spec = gate.spec
        self.path = path
        self.meta = dict(meta or {})
        self.expert_glosses = expert_gloss_list(expert_glosses)
        self._idx = _group_indices(gate.vocab, expert.vocab, self.expert_glosses)
        if rule == "mean" and expert_glosses is not None:
            raise InputError("rule 'mean' averages every class; it takes no expert_glosses")
        if rule == "mean" and sorted(gate.vocab.glosses) != sorted(expert.vocab.glosses):
            raise InputError(f"rule 'mean' averages two models of one vocabulary; the gate's "
                             f"{gate.vocab.name!r} ({len(gate.vocab)} glosses) and the expert's "
                             f"{expert.vocab.name!r} ({len(expert.vocab)}) differ")

    @property
    def model(self) -> Any:
        """The gate's model: its normalisation statistics are the out-of-distribution guard's
        (the live input must look like the gate's training data first)."""
        return self.gate.model

    @property
    def kind(self) -> str:
        return f"mixture({self.gate.kind}+{self.expert.kind})"

    def predict_proba_batch(self, windows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        p = self.gate.predict_proba_batch(windows, masks)
        if self.expert_temperature == 1.0:
            q = self.expert.predict_proba_batch(windows, masks)
        else:  # temperature scaling (the expert's logits / T, softmax)
            z = self.expert.logits_batch(windows, masks).astype(np.float64) / self.expert_temperature
            z -= z.max(axis=1, keepdims=True)
            q = np.exp(z)
            q /= q.sum(axis=1, keepdims=True)
        return combine(p, q, *self._idx, rule=self.rule)

    def attention(self, window: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        return self.gate.attention(window, mask)


__all__ = ["RULES", "TEMPERATURES", "MixtureRecognizer", "combine", "expert_gloss_list",
           "fit_temperature"]
