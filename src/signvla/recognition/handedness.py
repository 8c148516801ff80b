"""Reading a left-handed signer with a recognizer trained on right-handed signing.

Why: the synthetic signer signs with the right hand and so do most real training recordings;
the live ``signs`` model reads Detectron's author's left-handed fingerspelling at 41 % against
75 % right-handed (docs/training.md). To the model a left-handed signer is a mirrored
right-handed one (:meth:`signvla.features.FeatureSpec.mirror`: the hands swap slots, x turns
over), except for signs whose meaning is a side of the signer's space: the mirror image of a
left-hander's LEFT is a right-hander's RIGHT. So :class:`LeftHandedRecognizer` mirrors every
window before the model and swaps the probabilities of each lateral pair after it; everything
else (vocabulary, window, features, the out-of-distribution statistics) is the wrapped
recognizer's. A wrapper, not a retrained model: mirroring in training fixed left-handed
letters but made the live model insert signs in continuous signing (docs/training.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from signvla.recognition.reading import WindowReader

#: the ``--left-handed`` flag's help, one text for every command that takes it
LEFT_HANDED_HELP = ("the signer's dominant hand is the left: the model reads mirrored windows, "
                    "LEFT and RIGHT swapped back")
#: glosses whose meaning is a side of the signing space: mirroring swaps each pair
LATERAL_PAIRS: tuple[tuple[str, str], ...] = (("LEFT", "RIGHT"),)


def lateral_permutation(glosses: list[str] | tuple[str, ...]) -> np.ndarray:
    """Class index order that swaps each lateral pair present in ``glosses``."""
    perm = np.arange(len(glosses))
    index = {g: i for i, g in enumerate(glosses)}
    for a, b in LATERAL_PAIRS:
        if a in index and b in index:
            perm[index[a]], perm[index[b]] = index[b], index[a]
    return perm


class LeftHandedRecognizer(WindowReader):
    """A :class:`signvla.recognition.predict.Recognizer` for a left-handed signer: the wrapped
    recognizer on mirrored windows, its lateral pairs swapped back."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.vocab = inner.vocab
        self.window = int(inner.window)
        self.spec = inner.spec
        self.path = getattr(inner, "path", None)
        self.meta = {**getattr(inner, "meta", {}), "left_handed": True}
        self._perm = lateral_permutation(list(self.vocab.glosses))

    @property
    def model(self) -> Any:
        """The wrapped model (its training statistics are the out-of-distribution guard's,
        which checks :meth:`view_features`: what the model sees)."""
        return self.inner.model

    @property
    def kind(self) -> str:
        return f"left-handed({self.inner.kind})"

    def view_features(self, features: np.ndarray) -> np.ndarray:
        """The features as the wrapped model sees them (mirrored)."""
        return self.spec.mirror(features)

    def predict_proba_batch(self, windows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        p = self.inner.predict_proba_batch(self.spec.mirror(windows), masks)
        return np.asarray(p)[:, self._perm]

    def attention(self, window: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        return self.inner.attention(self.spec.mirror(window), mask)


__all__ = ["LATERAL_PAIRS", "LEFT_HANDED_HELP", "LeftHandedRecognizer", "lateral_permutation"]
