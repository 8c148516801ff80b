"""The embedded checkpoints (`signvla recipe commands|alphabet`) load by name and recognise
SYNTHETIC signs of signers they were not trained on."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch", reason="recognition needs torch (signvla[torch])")

from signvla.errors import InputError  # noqa: E402
from signvla.features import FEATURES_V1  # noqa: E402
from signvla.recognition.predict import (  # noqa: E402
    EMBEDDED,
    embedded_dir,
    load_recognizer,
    resolve_checkpoint,
)
from signvla.recognition.sequence import to_window  # noqa: E402


def _need(name: str) -> None:
    if not (embedded_dir() / EMBEDDED[name]).is_file():
        pytest.skip(f"embedded checkpoint {EMBEDDED[name]} not built yet (signvla recipe {name})")


@pytest.mark.parametrize("name,vocab,n", [("commands", "commands+idle", 34),
                                          ("alphabet", "alphabet+idle", 27)])
def test_embedded_checkpoint_loads_by_name(name, vocab, n):
    _need(name)
    rec = load_recognizer(name, threads=1)
    assert rec.vocab.name == vocab and len(rec.vocab) == n and rec.window == 32
    assert rec.vocab.idle_index == n - 1
    assert rec.meta["metrics"]["finished"]
    assert (embedded_dir() / EMBEDDED[name]).stat().st_size < 4_000_000  # small enough for git
    w, m = to_window(np.zeros((10, 544), np.float32))
    p = rec.predict_proba(w, m)
    assert p.shape == (n,) and abs(float(p.sum()) - 1.0) < 1e-5


@pytest.mark.parametrize("name,glosses", [
    ("commands", ("BOOK", "CUP", "LEFT", "RIGHT", "PICK", "YES", "IDLE")),
    ("alphabet", ("A", "B", "J", "Z", "IDLE")),
])
def test_embedded_checkpoint_recognises_unseen_synthetic_signers(name, glosses):
    _need(name)
    synth = pytest.importorskip("signvla.data.synth", reason="synthetic signer not available")
    rec = load_recognizer(name, threads=1)
    test_signers = [s for s in rec.meta.get("data", {}).get("signers", {}).get("test") or []
                    if s.startswith("synth-")]  # the synthetic ones (real data sets have others)
    if not test_signers:
        pytest.skip("checkpoint records no test signers")
    right = total = 0
    for signer in test_signers[:2]:
        for g in glosses:
            seq = synth.generate_landmark_sample(g, signer=signer, seed=0, rep=0)
            probs = rec.predict_features(FEATURES_V1.compute(seq))
            right += int(rec.vocab.glosses[int(np.argmax(probs))] == g)
            total += 1
    assert right / total >= 0.8, f"{right}/{total} correct"


def test_unknown_embedded_name_is_a_path_error():
    with pytest.raises(InputError, match="or use an embedded name: commands"):
        resolve_checkpoint("commandz")
