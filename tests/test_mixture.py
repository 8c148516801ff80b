"""Two recognizers read as one (signvla.recognition.mixture): the combination rules' invariants,
the JSON manifest that names the two checkpoints, and its errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.recognition.mixture import RULES, MixtureRecognizer, combine
from signvla.vocab import get_vocabulary

torch = pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")

GATE = get_vocabulary("signs+idle")
EXPERT = get_vocabulary("commands+idle")


def _indices():
    from signvla.recognition.mixture import _group_indices

    return _group_indices(GATE, EXPERT)


def _random(n: int, c: int, rng) -> np.ndarray:
    z = rng.normal(size=(n, c)) * 2
    p = np.exp(z)
    return p / p.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("rule", [r for r in RULES if r != "mean"])
def test_every_rule_gives_distributions_and_keeps_the_letters(rule):
    rng = np.random.default_rng(0)
    p, q = _random(64, len(GATE), rng), _random(64, len(EXPERT), rng)
    gi, ei, g_idle, e_idle = _indices()
    out = combine(p, q, gi, ei, g_idle, e_idle, rule)
    assert out.shape == p.shape and np.all(out >= 0)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-5)
    letters = [i for i, g in enumerate(GATE.glosses) if len(g) == 1]
    assert len(letters) == 26
    np.testing.assert_allclose(out[:, letters], p[:, letters], atol=1e-6)
    if rule in ("mass", "poe", "rank"):  # the gate's command mass and IDLE are kept
        np.testing.assert_allclose(out[:, gi].sum(axis=1), p[:, gi].sum(axis=1), atol=1e-5)
        np.testing.assert_allclose(out[:, g_idle], p[:, g_idle], atol=1e-6)
    if rule == "mass_idle":  # command mass + IDLE kept; the expert's IDLE share moved to IDLE
        np.testing.assert_allclose(out[:, gi].sum(axis=1) + out[:, g_idle],
                                   p[:, gi].sum(axis=1) + p[:, g_idle], atol=1e-5)
        assert np.all(out[:, g_idle] >= p[:, g_idle] - 1e-6)


def test_mass_ranks_the_commands_as_the_expert_does_and_poe_with_a_flat_expert_is_the_gate():
    rng = np.random.default_rng(1)
    p, q = _random(32, len(GATE), rng), _random(32, len(EXPERT), rng)
    gi, ei, g_idle, e_idle = _indices()
    out = combine(p, q, gi, ei, g_idle, e_idle, "mass")
    np.testing.assert_array_equal(out[:, gi].argmax(axis=1), q[:, ei].argmax(axis=1))
    flat = np.full_like(q, 1.0 / q.shape[1])
    np.testing.assert_allclose(combine(p, flat, gi, ei, g_idle, e_idle, "poe"), p, atol=1e-6)
    # "top" only touches windows whose gate argmax is a command
    top = combine(p, q, gi, ei, g_idle, e_idle, "top")
    cmd = np.isin(p.argmax(axis=1), gi)
    np.testing.assert_allclose(top[~cmd], p[~cmd], atol=1e-6)
    np.testing.assert_allclose(top[cmd], out[cmd], atol=1e-6)


def test_rank_keeps_the_gates_values_and_orders_them_as_poe_does():
    """``rank`` moves the gate's own command probabilities between glosses: each window's
    sorted values, so its top probability and whether a command, a letter or IDLE wins, are the
    gate's; the winning command is ``poe``'s (ties: the stable order)."""
    rng = np.random.default_rng(4)
    p, q = _random(64, len(GATE), rng), _random(64, len(EXPERT), rng)
    gi, ei, g_idle, e_idle = _indices()
    out = combine(p, q, gi, ei, g_idle, e_idle, "rank")
    np.testing.assert_allclose(np.sort(out, axis=1), np.sort(p, axis=1), atol=1e-6)
    np.testing.assert_allclose(out.max(axis=1), p.max(axis=1), atol=1e-6)
    kind = lambda a: np.isin(a.argmax(axis=1), gi)  # noqa: E731
    np.testing.assert_array_equal(kind(out), kind(p))
    poe = combine(p, q, gi, ei, g_idle, e_idle, "poe")
    np.testing.assert_array_equal(np.argsort(-out[:, gi], axis=1, kind="stable"),
                                  np.argsort(-poe[:, gi], axis=1, kind="stable"))
    # a flat expert leaves the gate as it is; an expert that agrees with the gate too
    flat = np.full_like(q, 1.0 / q.shape[1])
    np.testing.assert_allclose(combine(p, flat, gi, ei, g_idle, e_idle, "rank"), p, atol=1e-6)
    same = np.zeros_like(q)
    same[:, ei] = p[:, gi]
    np.testing.assert_allclose(combine(p, same, gi, ei, g_idle, e_idle, "rank"), p, atol=1e-6)


def test_mean_is_the_classwise_average_of_two_models_of_one_vocabulary():
    """``mean`` averages two live models (an ensemble): the expert's classes may be in another
    order, its IDLE goes to IDLE; an expert without every gloss of the gate is refused."""
    from signvla.recognition.mixture import _group_indices
    from signvla.vocab import Vocabulary

    rng = np.random.default_rng(5)
    shuffled = Vocabulary("shuffled", tuple(rng.permutation(GATE.glosses)))
    p, q = _random(16, len(GATE), rng), _random(16, len(GATE), rng)
    gi, ei, g_idle, e_idle = _group_indices(GATE, shuffled)
    out = combine(p, q, gi, ei, g_idle, e_idle, "mean")
    order = [shuffled.glosses.index(g) for g in GATE.glosses]
    np.testing.assert_allclose(out, 0.5 * (p + q[:, order]), atol=1e-6)
    np.testing.assert_allclose(combine(p, p[:, np.argsort(order)], gi, ei, g_idle, e_idle, "mean"),
                               p, atol=1e-6)
    with pytest.raises(InputError, match="rule 'mean' needs an expert with every gloss"):
        combine(p, _random(16, len(EXPERT), rng), *_indices(), "mean")


def _checkpoint(path, vocab, seed: int):
    from signvla.recognition.checkpoint import save_checkpoint
    from signvla.recognition.models import ModelConfig, build_model

    torch.manual_seed(seed)
    model = build_model(ModelConfig(num_classes=len(vocab), hidden=8, attn_dim=4)).eval()
    return save_checkpoint(path, model, vocab, 32)


def _manifest(path, **fields):
    m = {"format": "signvla-recognizer-mix", "format_version": 1, "gate": "gate.pt",
         "expert": "expert.pt", "rule": "mass", **fields}
    path.write_text(json.dumps(m))
    return path


@pytest.fixture()
def mixdir(tmp_path):
    _checkpoint(tmp_path / "gate.pt", GATE, 0)
    _checkpoint(tmp_path / "expert.pt", EXPERT, 1)
    return tmp_path


def test_a_model_mixed_with_itself_is_the_model(mixdir):
    from signvla.recognition.predict import load_recognizer

    gate = load_recognizer(mixdir / "gate.pt")
    mix = MixtureRecognizer(gate, load_recognizer(mixdir / "gate.pt"), "mass")
    x = np.random.default_rng(2).normal(size=(5, 32, 544)).astype(np.float32)
    m = np.ones((5, 32), bool)
    np.testing.assert_allclose(mix.predict_proba_batch(x, m), gate.predict_proba_batch(x, m),
                               atol=1e-5)


def test_manifest_loads_with_paths_relative_to_it_and_temperature_sharpens(mixdir):
    from signvla.recognition.predict import checkpoint_vocab, load_recognizer

    rec = load_recognizer(_manifest(mixdir / "mix.json"))
    assert isinstance(rec, MixtureRecognizer) and rec.vocab == GATE and rec.window == 32
    assert checkpoint_vocab(mixdir / "mix.json") == GATE
    x = np.random.default_rng(3).normal(size=(4, 32, 544)).astype(np.float32)
    m = np.ones((4, 32), bool)
    p = rec.predict_proba_batch(x, m)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(rec.predict_proba(x[0], m[0]), p[0], atol=1e-6)
    sharp = load_recognizer(_manifest(mixdir / "sharp.json", expert_temperature=0.25))
    gi = [GATE.glosses.index(g) for g in EXPERT.glosses if g != "IDLE"]
    ps = sharp.predict_proba_batch(x, m)
    # the same command mass, split more unevenly: the top command gains
    np.testing.assert_allclose(ps[:, gi].sum(axis=1), p[:, gi].sum(axis=1), atol=1e-5)
    assert np.all(ps[:, gi].max(axis=1) >= p[:, gi].max(axis=1) - 1e-6)
    assert rec.model is rec.gate.model  # the out-of-distribution guard reads the gate's stats


def test_expert_glosses_keep_the_expert_to_some_of_its_signs(mixdir):
    """A live model as the expert of the command signs only: the letters and IDLE stay the
    gate's, the command mass is the gate's, and it is split as the expert reads the commands."""
    from signvla.recognition.predict import load_recognizer

    _checkpoint(mixdir / "live2.pt", GATE, 9)
    rec = load_recognizer(_manifest(mixdir / "cmd.json", expert="live2.pt", rule="poe",
                                    expert_glosses="commands"))
    gate, expert = load_recognizer(mixdir / "gate.pt"), load_recognizer(mixdir / "live2.pt")
    assert rec.expert_glosses == tuple(get_vocabulary("commands").glosses)
    x = np.random.default_rng(8).normal(size=(6, 32, 544)).astype(np.float32)
    m = np.ones((6, 32), bool)
    out, p, q = (r.predict_proba_batch(x, m) for r in (rec, gate, expert))
    cmd = [GATE.glosses.index(g) for g in get_vocabulary("commands").glosses]
    rest = [i for i in range(len(GATE)) if i not in cmd]
    np.testing.assert_allclose(out[:, rest], p[:, rest], atol=1e-6)
    np.testing.assert_allclose(out[:, cmd].sum(axis=1), p[:, cmd].sum(axis=1), atol=1e-5)
    want = p[:, cmd] * q[:, cmd]
    want = p[:, cmd].sum(axis=1, keepdims=True) * want / want.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(out[:, cmd], want, atol=1e-5)
    # a list works as a vocabulary name does; without it every expert sign takes part
    two = load_recognizer(_manifest(mixdir / "two.json", expert="live2.pt", rule="poe",
                                    expert_glosses=["BOOK", "APPLE"]))
    keep = [GATE.glosses.index(g) for g in ("APPLE", "BOOK")]
    other = [i for i in range(len(GATE)) if i not in keep]
    o2 = two.predict_proba_batch(x, m)
    np.testing.assert_allclose(o2[:, other], p[:, other], atol=1e-6)
    full = load_recognizer(_manifest(mixdir / "full.json", expert="live2.pt", rule="poe"))
    assert not np.allclose(full.predict_proba_batch(x, m)[:, rest], p[:, rest], atol=1e-4)
    with pytest.raises(InputError, match="rule 'mean' averages every class; it takes no"):
        load_recognizer(_manifest(mixdir / "m.json", expert="live2.pt", rule="mean",
                                  expert_glosses="commands"))


def test_mean_manifest_reads_two_live_models_as_their_average(mixdir):
    from signvla.recognition.predict import load_recognizer

    _checkpoint(mixdir / "gate2.pt", GATE, 7)
    rec = load_recognizer(_manifest(mixdir / "mean.json", expert="gate2.pt", rule="mean"))
    a, b = load_recognizer(mixdir / "gate.pt"), load_recognizer(mixdir / "gate2.pt")
    x = np.random.default_rng(6).normal(size=(3, 32, 544)).astype(np.float32)
    m = np.ones((3, 32), bool)
    np.testing.assert_allclose(rec.predict_proba_batch(x, m),
                               0.5 * (a.predict_proba_batch(x, m) + b.predict_proba_batch(x, m)),
                               atol=1e-5)


@pytest.mark.parametrize("fields,message", [
    ({"format": "other"}, "is not a SignVLA recognizer mixture"),
    ({"rule": "mean"}, "rule 'mean' averages two models of one vocabulary; the gate's "
                       "'signs+idle' (60 glosses) and the expert's 'commands+idle' (34) differ"),
    ({"format_version": 7}, "mixture format version 7"),
    ({"rule": "vote"}, "unknown rule 'vote'; choose one of: poe, mass, mass_idle, top, rank"),
    ({"gate": ""}, "'gate' must name a checkpoint"),
    ({"expert": "nowhere.pt"}, "checkpoint not found"),
    ({"gate": "expert.pt", "expert": "gate.pt"}, "are not in the gate's vocabulary"),
    ({"expert": "other.json"}, "'expert' names the mixture 'other.json'; it must be one model"),
    ({"expert_temperature": 0}, "expert_temperature must be a number > 0, got 0"),
    ({"expert_temperature": "hot"}, "expert_temperature must be a number > 0, got 'hot'"),
    ({"expert_glosses": "nouns"}, "expert_glosses: unknown vocabulary 'nouns'; choose one of: "),
    ({"expert_glosses": ["BOOK", "A"]}, "expert_glosses names A, not signs of the expert's "
                                        "vocabulary 'commands+idle'"),
    ({"expert_glosses": []}, "expert_glosses must be a vocabulary name or a non-empty list"),
    ({"expert_glosses": 3}, "expert_glosses must be a vocabulary name or a non-empty list of "
                            "glosses, got 3"),
])
def test_bad_manifests_are_refused_with_the_bad_value(mixdir, fields, message):
    from signvla.recognition.predict import load_recognizer

    with pytest.raises(InputError, match=re.escape(message)):
        load_recognizer(_manifest(mixdir / "bad.json", **fields))


def test_unreadable_manifest(tmp_path):
    from signvla.recognition.predict import load_recognizer

    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(InputError, match="cannot read recognizer mixture"):
        load_recognizer(tmp_path / "m.json")


def test_recognize_cli_reads_a_clip_with_a_mixture(mixdir, tmp_path):
    from signvla.data.synth import generate_stream

    clip = tmp_path / "yes.npz"
    generate_stream("YES", signer=100, seed=0, noise="none").truth.save(clip)
    out = subprocess.run([sys.executable, "-m", "signvla.cli", "recognize", str(clip),
                          "--checkpoint", str(_manifest(mixdir / "mix.json")), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["ok"] and len(r["top"]) >= 1 and r["top"][0]["gloss"] in GATE.glosses, r
