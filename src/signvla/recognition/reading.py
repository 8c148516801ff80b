"""The readings every recognizer derives from its batch of windows (one window, a whole clip,
a landmark clip, the top classes), in a module of its own so that the recognizers that wrap
others (signvla.recognition.mixture, signvla.recognition.handedness) and the loader that
builds them (signvla.recognition.predict) can all use it."""

from __future__ import annotations

import numpy as np

from signvla.features import FeatureSpec
from signvla.landmarks.sequence import LandmarkSequence
from signvla.recognition.sequence import to_window
from signvla.vocab import Vocabulary


class WindowReader:
    """What every recognizer derives from its ``predict_proba_batch``: one window, a whole
    clip, a landmark clip, the top classes. Shared by the checkpointed model and the
    recognizers that wrap others (a mixture, the left-handed reading), so each of them only
    says how it turns a batch of windows into probabilities."""

    vocab: Vocabulary
    window: int
    spec: FeatureSpec

    def predict_proba_batch(self, windows: np.ndarray, masks: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict_proba(self, window: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return self.predict_proba_batch(np.asarray(window)[None], np.asarray(mask)[None])[0]

    def predict_features(self, features: np.ndarray) -> np.ndarray:
        """(C,) probabilities for a whole clip's features (n, D), windowed by to_window."""
        w, m = to_window(features, self.window)
        return self.predict_proba(w, m)

    def predict_sequence(self, seq: LandmarkSequence) -> np.ndarray:
        """(C,) probabilities for a landmark clip."""
        return self.predict_features(self.spec.compute(seq))

    def top_k(self, probs: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
        k = max(1, min(int(k), len(self.vocab)))
        order = np.argsort(-np.asarray(probs), kind="stable")[:k]
        return [(self.vocab.glosses[i], float(probs[i])) for i in order]


__all__ = ["WindowReader"]
