"""Recognition: windowing, masking, attention, normalisation, checkpoints, metrics, training."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="recognition needs torch (signvla[torch])")

from signvla.cli import main  # noqa: E402
from signvla.errors import InputError  # noqa: E402
from signvla.features import FEATURES_V1  # noqa: E402
from signvla.recognition.augment import (  # noqa: E402
    NO_AUGMENT,
    AugmentConfig,
    augment_clip,
    crop_range,
)
from signvla.recognition.checkpoint import (  # noqa: E402
    FORMAT,
    load_checkpoint,
    read_header,
    save_checkpoint,
)
from signvla.recognition.data import (  # noqa: E402
    ClipSet,
    load_clips,
    merge_clips,
    open_dataset,
    resolve_vocab,
    sign_core,
    with_domain,
)
from signvla.recognition.evaluate import (  # noqa: E402
    confusion_matrix,
    per_class,
    score_metrics,
    table2,
    write_report,
)
from signvla.recognition.models import ModelConfig, build_model, fit_normalization  # noqa: E402
from signvla.recognition.predict import (  # noqa: E402
    Recognizer,
    TorchRecognizer,
    load_recognizer,
)
from signvla.recognition.sequence import check_mask, resample_indices, to_window  # noqa: E402
from signvla.recognition.toydata import toy_clip, write_toy_dataset  # noqa: E402
from signvla.recognition.train import (  # noqa: E402
    TrainConfig,
    build_domain_critic,
    critic_targets,
    domain_classes,
    domain_offsets,
    fit,
    get_preset,
    masked_cross_entropy,
    resume_path,
    run_fingerprint,
)
from signvla.vocab import COMMAND_SIGNS, Vocabulary, get_vocabulary  # noqa: E402

GLOSSES4 = ("BALL", "CUP", "LEFT", "RIGHT")


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory) -> Path:
    """A tiny SYNTHETIC toy data set: 4 classes x 6 signers x 2 reps, signer-disjoint splits."""
    return write_toy_dataset(tmp_path_factory.mktemp("toy"), GLOSSES4, signers=6, reps=2, seed=3)


@pytest.fixture(scope="module")
def toy_sets(toy_root):
    ds = open_dataset(toy_root)
    vocab = resolve_vocab(ds, "auto")
    return vocab, {sp: load_clips(ds, sp, vocab, mirror=sp == "train")
                   for sp in ("train", "val", "test")}


def _clip_features(n: int, seed: int = 0) -> np.ndarray:
    return FEATURES_V1.compute(toy_clip(1, np.random.default_rng(seed), length=n))


def _model(kind: str = "attn-lstm", bidirectional: bool = True, layers: int = 1, classes: int = 5,
           seed: int = 0):
    torch.manual_seed(seed)
    m = build_model(ModelConfig(kind=kind, num_classes=classes, hidden=12, attn_dim=6,
                                layers=layers, bidirectional=bidirectional, dropout=0.5))
    x, mask = to_window(_clip_features(50, seed + 9))
    mean, std = fit_normalization(x[None], mask[None])
    m.set_normalization(mean, std)
    return m.eval()


def _rec(model, classes: int = 5) -> TorchRecognizer:
    vocab = Vocabulary("test", tuple(COMMAND_SIGNS[:classes]))
    return TorchRecognizer(model, vocab, 32)


# ---- windowing -----------------------------------------------------------------------------
def test_to_window_resamples_long_clips_and_pads_short_ones():
    long = _clip_features(75)
    w, m = to_window(long)
    assert w.shape == (32, 544) and w.dtype == np.float32 and m.all()
    idx = resample_indices(75)
    assert idx[0] == 0 and idx[-1] == 74 and np.all(np.diff(idx) > 0)
    np.testing.assert_array_equal(w, long[idx])
    short = _clip_features(20)
    w, m = to_window(short)
    assert m.sum() == 20 and m[:20].all() and not m[20:].any()
    np.testing.assert_array_equal(w[:20], short)
    assert not w[20:].any()
    exact = _clip_features(32)
    w, m = to_window(exact)
    np.testing.assert_array_equal(w, exact)
    assert m.all()


def test_to_window_and_mask_reject_bad_input():
    with pytest.raises(InputError, match="shape"):
        to_window(np.zeros((5, 2, 272)))
    with pytest.raises(InputError, match="NaN"):
        to_window(np.full((5, 544), np.nan))
    with pytest.raises(InputError, match="at least 1 frame"):
        to_window(np.zeros((0, 544)))
    with pytest.raises(InputError, match="not a prefix"):
        check_mask(np.array([[True, False, True]]))
    with pytest.raises(InputError, match="no valid frame"):
        check_mask(np.zeros((1, 4), bool))
    with pytest.raises(InputError, match="window is 32"):
        check_mask(np.ones((1, 16), bool), 32)


# ---- masking, attention, normalisation -----------------------------------------------------
@pytest.mark.parametrize("kind,bidi,layers", [("attn-lstm", True, 1), ("attn-lstm", False, 2),
                                              ("lstm", True, 2), ("lstm", False, 1)])
def test_padding_never_changes_the_prediction(kind, bidi, layers):
    rec = _rec(_model(kind, bidi, layers))
    clips = [_clip_features(n, seed=n) for n in (7, 19, 32, 50)]
    wins = [to_window(c) for c in clips]
    alone = np.stack([rec.predict_proba(w, m) for w, m in wins])
    # garbage in the padded frames must be ignored exactly
    rng = np.random.default_rng(0)
    for (w, m), p in zip(wins, alone, strict=True):
        g = w.copy()
        g[~m] = rng.normal(0, 50, size=g[~m].shape)
        np.testing.assert_allclose(rec.predict_proba(g, m), p, atol=1e-5)
    # a batch of mixed lengths (packed sequences) gives the same as each window alone
    batch = rec.predict_proba_batch(np.stack([w for w, _ in wins]), np.stack([m for _, m in wins]))
    np.testing.assert_allclose(batch, alone, atol=1e-5)
    # and the same clip padded inside a longer buffer is the same clip
    short = clips[0]
    w7, m7 = to_window(short)
    assert np.allclose(rec.predict_features(short), rec.predict_proba(w7, m7))
    assert np.allclose(alone.sum(axis=1), 1.0, atol=1e-5)


def test_attention_weights_sum_to_one_and_are_zero_on_padding():
    rec = _rec(_model("attn-lstm"))
    for n in (1, 9, 32, 60):
        w, m = to_window(_clip_features(n, seed=n))
        a = rec.attention(w, m)
        assert a.shape == (32,)
        assert a.sum() == pytest.approx(1.0, abs=1e-6)
        assert (a[~m] == 0).all() and (a[m] > 0).all()
    assert _rec(_model("lstm")).attention(w, m) is None


def test_normalization_is_fitted_on_present_hands_and_keeps_absent_hands_zero():
    x = np.zeros((2, 4, 544), np.float32)
    x[0, :, 272:] = np.arange(272, dtype=np.float32) + 1.0  # right hand only
    x[1, :2, 272:] = np.arange(272, dtype=np.float32) + 3.0
    mask = np.array([[1, 1, 1, 1], [1, 1, 0, 0]], bool)
    mean, std = fit_normalization(x, mask)
    assert (mean[:272] == 0).all() and (std[:272] == 1).all()  # left hand never seen
    expect = np.concatenate([np.arange(272) + 1.0] * 4 + [np.arange(272) + 3.0] * 2).reshape(6, 272)
    np.testing.assert_allclose(mean[272:], expect.mean(0), rtol=1e-6)
    m = build_model(ModelConfig(num_classes=3, hidden=4, attn_dim=2))
    m.set_normalization(mean, std)
    z = m.normalize(torch.from_numpy(x)).numpy()
    assert not z[:, :, :272].any()  # absent left hand stays zeros (not -mean/std)
    assert not z[1, 2:].any()


def test_model_config_validation_names_the_bad_value():
    with pytest.raises(KeyError, match="choose one of: attn-lstm, lstm"):
        ModelConfig(kind="transformer")
    with pytest.raises(ValueError, match="hidden"):
        ModelConfig(hidden=0)
    with pytest.raises(ValueError, match="dropout"):
        ModelConfig(dropout=1.5)
    with pytest.raises(KeyError, match="unknown preset 'huge'"):
        get_preset("huge")
    with pytest.raises(ValueError, match="label_smoothing"):
        TrainConfig(label_smoothing=1.0)
    with pytest.raises(ValueError, match="mirror_p"):
        AugmentConfig(mirror_p=2.0)


def test_augmentation_keeps_masks_and_never_mirrors_lateral_signs():
    rng = np.random.default_rng(0)
    seq = toy_clip(2, rng, length=40)
    f, fm = FEATURES_V1.compute(seq), FEATURES_V1.compute(seq.mirrored())
    std = np.ones(544, np.float32)
    always_mirror = AugmentConfig(mirror_p=1.0, noise_std=0, temporal_mask_p=0, crop_p=0,
                                  warp_p=0, scale_max=0, shift_max=0)
    w, m = augment_clip(f, fm, "LEFT", always_mirror, rng, 32, std)
    np.testing.assert_array_equal(w, to_window(f)[0])
    w, m = augment_clip(f, fm, "CUP", always_mirror, rng, 32, std)
    np.testing.assert_array_equal(w, to_window(fm)[0])
    # without mirrored landmarks (a window cut from a stream) the features are mirrored
    w, m = augment_clip(f, None, "CUP", always_mirror, rng, 32, std)
    np.testing.assert_allclose(w, to_window(fm)[0], atol=2e-5)
    w, m = augment_clip(f, None, "RIGHT", always_mirror, rng, 32, std)
    np.testing.assert_array_equal(w, to_window(f)[0])
    for _ in range(30):
        w, m = augment_clip(f, fm, "CUP", AugmentConfig(), rng, 32, std)
        check_mask(m[None], 32)
        assert w.shape == (32, 544) and not w[~m].any() and np.isfinite(w).all()
    w, m = augment_clip(f, None, "CUP", NO_AUGMENT, rng, 32, std)
    np.testing.assert_array_equal(w, to_window(f)[0])
    swap = AugmentConfig(**{**NO_AUGMENT.to_dict(), "swap_p": 1.0})
    w, m = augment_clip(f, None, "CUP", swap, rng, 32, std)
    base = to_window(f)[0]
    np.testing.assert_array_equal(w[:, :272], base[:, 272:])
    np.testing.assert_array_equal(w[:, 272:], base[:, :272])
    drop = AugmentConfig(**{**NO_AUGMENT.to_dict(), "hand_drop_p": 1.0, "hand_drop_frac": 0.5})
    w, m = augment_clip(f, None, "CUP", drop, rng, 32, std)
    lost = (np.abs(base).reshape(32, 2, 272).max(-1) > 0) & ~(np.abs(w).reshape(32, 2, 272).max(-1) > 0)
    assert lost.any() and not (lost[:, 0] & lost[:, 1]).any()  # one hand, some frames


def test_camera_distance_scales_xy_about_the_centre_and_z_about_the_wrist():
    """z is wrist-relative (the wrist at 0, at MediaPipe's image scale): a nearer camera scales
    it about 0. It was scaled about 0.5 like x and y, which put every training wrist off z = 0."""
    from signvla.features import ABS, PER_HAND

    rng = np.random.default_rng(4)
    seq = toy_clip(2, rng, length=20)
    seq.landmarks[..., 2] -= seq.landmarks[:, :, :1, 2]  # MediaPipe's convention: wrist z = 0
    f = FEATURES_V1.compute(seq)
    base = to_window(f)[0]
    cfg = AugmentConfig(**{**NO_AUGMENT.to_dict(), "scale_max": 0.4})
    for _ in range(20):
        w, m = augment_clip(f, None, "CUP", cfg, rng, 32, np.ones(544, np.float32))
        for h in range(2):
            o = h * PER_HAND
            present = np.abs(base[:, o:o + PER_HAND]).max(axis=1) > 0
            a0 = base[present, o + ABS.start:o + ABS.stop].reshape(-1, 21, 3)
            a1 = w[present, o + ABS.start:o + ABS.stop].reshape(-1, 21, 3)
            if not len(a0):
                continue
            s = (a1[..., 0] - 0.5) / np.where(np.abs(a0[..., 0] - 0.5) > 1e-3, a0[..., 0] - 0.5, np.nan)
            k = float(np.nanmedian(s))
            assert 0.6 - 1e-4 <= k <= 1.4 + 1e-4
            np.testing.assert_allclose(a1[..., :2], 0.5 + k * (a0[..., :2] - 0.5), atol=1e-5)
            np.testing.assert_allclose(a1[..., 2], k * a0[..., 2], atol=1e-6)
            assert np.abs(a1[:, 0, 2]).max() < 1e-6  # the wrist stays at z = 0
            assert not w[~present, o:o + PER_HAND].any()  # an absent hand stays zeros


def test_crops_keep_the_core_of_the_sign():
    cfg = AugmentConfig(crop_min=0.3, crop_keep=0.7)
    rng = np.random.default_rng(1)
    for n, core in ((54, (17, 42)), (40, (0, 10)), (40, (30, 40)), (12, (3, 9)), (60, None)):
        for _ in range(200):
            a, b = crop_range(n, cfg, rng, core)
            assert 0 <= a < b <= n and b - a >= int(np.ceil(0.3 * n))
            if core is not None:
                overlap = min(b, core[1]) - max(a, core[0])
                assert overlap >= np.ceil(0.7 * (core[1] - core[0])), (n, core, a, b)
    seq = toy_clip(0, rng, length=30)
    seq.meta["segments"] = [{"gloss": "IDLE", "start": 0, "end": 5},
                            {"gloss": "CUP", "start": 5, "end": 25}]
    assert sign_core(seq, "cup") == (5, 25) and sign_core(seq, "BALL") is None
    seq.meta["segments"] = [{"gloss": "CUP", "start": 5, "end": 99}]  # out of range: ignored
    assert sign_core(seq, "CUP") is None


# ---- metrics -------------------------------------------------------------------------------
def test_metrics_equal_a_hand_computation():
    glosses = ("A", "B", "C", "D", "E", "F")
    y = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 3])
    # predictions by hand: top-1 = argmax; top-5 misses only where the true class is ranked 6th
    s = np.full((10, 6), 0.0)
    top1 = [0, 0, 1, 1, 2, 2, 2, 2, 0, 5]
    for i, p in enumerate(top1):
        s[i, p] = 1.0
    s[9] = [0.1, 0.2, 0.3, 0.0, 0.4, 0.9]  # true D ranked last -> also wrong at top-5
    s[2, 0] = 0.5  # true A is 2nd -> right at top-5
    r = score_metrics(y, s, glosses)
    # top-1 correct: rows 0,1,3,5,6,7 -> 6/10; top-5: all but row 9 -> 9/10
    assert r["top1"] == 60.0 and r["top5"] == 90.0 and r["samples"] == 10
    cm = np.array(r["confusion"])
    assert cm[0].tolist() == [2, 1, 0, 0, 0, 0]
    assert cm[1].tolist() == [0, 1, 1, 0, 0, 0]
    assert cm[2].tolist() == [1, 0, 3, 0, 0, 0]
    assert cm[3].tolist() == [0, 0, 0, 0, 0, 1]
    rows = {q["gloss"]: q for q in r["per_class"]}
    assert (rows["A"]["correct"], rows["A"]["total"], rows["A"]["accuracy"]) == (2, 3, 66.67)
    assert (rows["B"]["correct"], rows["B"]["total"], rows["B"]["accuracy"]) == (1, 2, 50.0)
    assert (rows["C"]["correct"], rows["C"]["total"], rows["C"]["accuracy"]) == (3, 4, 75.0)
    assert (rows["D"]["correct"], rows["D"]["total"], rows["D"]["accuracy"]) == (0, 1, 0.0)
    assert rows["E"]["total"] == 0 and rows["E"]["accuracy"] is None
    assert r["mean_class_accuracy"] == pytest.approx((200 / 3 + 50 + 75 + 0) / 4, abs=0.01)
    assert r["top_confusions"][0] == {"true": "A", "pred": "B", "count": 1}
    assert confusion_matrix([0, 1], [1, 1], 2).tolist() == [[0, 1], [0, 1]]
    assert per_class(np.array([[3, 1], [0, 0]]), ["X", "Y"])[0]["accuracy"] == 75.0
    text = table2(r["per_class"])
    assert "A" in text and "2/3" in text and "66.7" in text and "E " not in text
    with pytest.raises(InputError, match="labels outside"):
        confusion_matrix([0, 7], [0, 1], 3)
    with pytest.raises(InputError, match="scores must have shape"):
        score_metrics(y, s[:, :3], glosses)


def test_evaluation_and_training_results_are_typed_and_dict_as_before(toy_sets, tmp_path):
    """Typed, frozen results; ``to_dict()`` keeps the report's keys in their order (the
    ``--json`` output and report.json do not change)."""
    import dataclasses

    from signvla.recognition.evaluate import EvalResult, evaluate_clips
    from signvla.recognition.train import TrainResult

    r = score_metrics(np.array([0, 1, 1]), np.eye(3)[[0, 1, 0]], ("A", "B", "C"))
    assert isinstance(r, EvalResult) and (r.top1, r.top5, r.samples) == (r["top1"], 100.0, 3)
    assert list(r.to_dict()) == ["samples", "top1", "top5", "per_class", "perfect_classes",
                                 "mean_class_accuracy", "confusion", "top_confusions"]
    assert json.loads(json.dumps(r.to_dict()))["confusion"] == [[1, 0, 0], [1, 1, 0], [0, 0, 0]]
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.samples = 4  # type: ignore[misc]
    with pytest.raises(KeyError, match="choose one of: samples, top1"):
        r["top10"]
    vocab, sets = toy_sets
    res = fit(sets["train"], sets["train"], vocab,
              get_preset("tiny").with_overrides(epochs=1, threads=1), tmp_path / "t.pt")
    assert isinstance(res, TrainResult)
    assert list(res.to_dict()) == ["checkpoint", "metrics", "resumed_from_epoch", "skipped"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.skipped = True  # type: ignore[misc]
    ev = evaluate_clips(load_recognizer(tmp_path / "t.pt"), sets["train"])
    assert list(ev.to_dict())[-2:] == ["signers", "per_signer"] and ev.signers == ev["signers"]


def test_report_files(tmp_path):
    y = np.array([0, 1, 1])
    s = np.eye(3)[[0, 1, 0]]
    r = score_metrics(y, s, ("A", "B", "C"))
    files = write_report(tmp_path / "rep", r, ("A", "B", "C"), "t")
    rep = json.loads(Path(files["report"]).read_text())
    assert rep["top1"] == pytest.approx(200 / 3, abs=0.01)
    assert Path(files["confusion"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Path(files["per_class"]).read_text().splitlines()[2] == "B,1,2,50.0"


# ---- checkpoints ---------------------------------------------------------------------------
def test_checkpoint_round_trip_is_exact_and_pickle_free(tmp_path):
    model = _model("attn-lstm", classes=5)
    vocab = Vocabulary("test", tuple(COMMAND_SIGNS[:5]))
    p = save_checkpoint(tmp_path / "m.pt", model, vocab, 32, metrics={"val_top1": 0.5})
    ck = load_checkpoint(p)
    assert ck.vocab == vocab and ck.window == 32 and ck.config == model.cfg
    assert ck.metrics == {"val_top1": 0.5} and ck.spec["id"] == FEATURES_V1.id
    for k, v in model.state_dict().items():
        assert torch.equal(v, ck.model.state_dict()[k]), k
    w, m = to_window(_clip_features(25))
    rec = load_recognizer(p)
    assert isinstance(rec, Recognizer)
    np.testing.assert_array_equal(rec.predict_proba(w, m), _rec(model).predict_proba(w, m))
    raw = torch.load(p, weights_only=True)  # plain tensors + strings only
    assert raw["format"] == FORMAT and isinstance(raw["meta"], str)
    # something that needs pickle is refused, with the file named
    evil = tmp_path / "evil.pt"
    torch.save({"format": FORMAT, "x": Path("/etc")}, evil)
    with pytest.raises(InputError, match="evil.pt"):
        load_checkpoint(evil)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="junk.pt"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(InputError, match="not found"):
        load_recognizer(tmp_path / "missing.pt")


def _rewrite(src: Path, dst: Path, fn) -> Path:
    raw = torch.load(src, weights_only=True)
    meta = json.loads(raw["meta"])
    fn(raw, meta)
    raw["meta"] = json.dumps(meta)
    torch.save(raw, dst)
    return dst


def test_checkpoint_mismatches_are_named(tmp_path):
    model = _model("lstm", classes=5)
    vocab = Vocabulary("test", tuple(COMMAND_SIGNS[:5]))
    p = save_checkpoint(tmp_path / "m.pt", model, vocab, 32)

    def spec_v2(raw, meta):
        meta["spec"]["version"] = 2
        meta["spec"]["dim"] = 600

    bad = _rewrite(p, tmp_path / "spec.pt", spec_v2)
    with pytest.raises(InputError, match=r"expected signvla-hands-v1 \(544 dims\), got "
                                         r"signvla-hands-v2 \(600 dims\)"):
        load_checkpoint(bad)
    with pytest.raises(InputError, match="vocabulary mismatch: expected 'commands'.*'test'"):
        load_checkpoint(p, vocab=get_vocabulary("commands"))
    with pytest.raises(InputError, match="window mismatch: expected T=16.*T=32"):
        load_checkpoint(p, window=16)

    def shrink(raw, meta):
        raw["state"]["head.weight"] = raw["state"]["head.weight"][:, :3]

    with pytest.raises(InputError, match="shape mismatch.*head.weight"):
        load_checkpoint(_rewrite(p, tmp_path / "w.pt", shrink))

    def drop(raw, meta):
        del raw["state"]["head.bias"]

    with pytest.raises(InputError, match=r"missing \['head.bias'\]"):
        load_checkpoint(_rewrite(p, tmp_path / "d.pt", drop))

    def version(raw, meta):
        raw["format_version"] = 99

    with pytest.raises(InputError, match="format version 99"):
        load_checkpoint(_rewrite(p, tmp_path / "v.pt", version))


# ---- training ------------------------------------------------------------------------------
def test_tiny_model_overfits_a_tiny_data_set(toy_sets, tmp_path):
    vocab, sets = toy_sets
    cfg = get_preset("tiny").with_overrides(epochs=25, threads=1)
    res = fit(sets["train"], sets["train"], vocab, cfg, tmp_path / "o.pt")
    assert res.metrics["finished"] and res.metrics["val_top1"] == 1.0
    rec = load_recognizer(tmp_path / "o.pt")
    from signvla.recognition.evaluate import evaluate_clips

    assert evaluate_clips(rec, sets["train"])["top1"] == 100.0
    # untrained, the same model is at chance: the test can fail
    untrained = _rec(build_model(cfg.model_config(len(vocab))).eval(), len(vocab))
    untrained.vocab = vocab
    ev = evaluate_clips(untrained, sets["train"])
    assert ev["top1"] < 75.0
    # per signer: every clip once, the counts add up to the whole and each top-1 is its own
    rows = ev["per_signer"]
    assert [r["signer"] for r in rows] == ev["signers"] == sorted(
        {s.participant for s in sets["train"].samples})
    assert sum(r["total"] for r in rows) == ev["samples"]
    assert abs(100.0 * sum(r["correct"] for r in rows) / ev["samples"] - ev["top1"]) < 0.01
    assert all(r["top1"] == round(100.0 * r["correct"] / r["total"], 2) for r in rows)


def _state(path: Path) -> dict:
    return torch.load(path, weights_only=True)["state"]


def test_resume_after_interruption_equals_an_uninterrupted_run(toy_sets, tmp_path):
    vocab, sets = toy_sets
    cfg = TrainConfig(hidden=8, attn_dim=4, epochs=4, batch_size=6, patience=50, dropout=0.3,
                      threads=1, seed=5)  # default augmentation: every RNG path is exercised
    fit(sets["train"], sets["val"], vocab, cfg, tmp_path / "full.pt")
    assert not resume_path(tmp_path / "full.pt").exists()

    class Kill(Exception):
        pass

    def kill_after_epoch_1(epoch, rec):
        if epoch == 1:
            raise Kill

    with pytest.raises(Kill):
        fit(sets["train"], sets["val"], vocab, cfg, tmp_path / "cut.pt",
            on_epoch_end=kill_after_epoch_1)
    assert resume_path(tmp_path / "cut.pt").exists()
    res = fit(sets["train"], sets["val"], vocab, cfg, tmp_path / "cut.pt")
    assert res.resumed_from_epoch == 2
    a, b = _state(tmp_path / "full.pt"), _state(tmp_path / "cut.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    ha = read_header(tmp_path / "full.pt")["history"]
    hb = read_header(tmp_path / "cut.pt")["history"]
    assert [h["loss"] for h in ha] == [h["loss"] for h in hb]
    # a finished run is not retrained; a changed config refuses a foreign resume file
    again = fit(sets["train"], sets["val"], vocab, cfg, tmp_path / "cut.pt")
    assert again.skipped
    with pytest.raises(Kill):
        fit(sets["train"], sets["val"], vocab, cfg, tmp_path / "x.pt",
            on_epoch_end=kill_after_epoch_1)
    with pytest.raises(InputError, match="different run"):
        fit(sets["train"], sets["val"], vocab, cfg.with_overrides(seed=6), tmp_path / "x.pt")
    # ... and a finished checkpoint of another run is not replaced by a resume either
    before = (tmp_path / "cut.pt").read_bytes()
    with pytest.raises(InputError, match="finished checkpoint of another run.*--restart"):
        fit(sets["train"], sets["val"], vocab, cfg.with_overrides(seed=6), tmp_path / "cut.pt")
    assert (tmp_path / "cut.pt").read_bytes() == before


def test_fine_tuning_starts_from_the_given_checkpoint(toy_sets, tmp_path):
    vocab, sets = toy_sets
    cfg = get_preset("tiny").with_overrides(epochs=25, threads=1)
    fit(sets["train"], sets["train"], vocab, cfg, tmp_path / "base.pt")
    base = _state(tmp_path / "base.pt")
    # zero epochs of fine-tuning would be the base itself; one epoch at a tiny rate stays close
    # to it (and far from a fresh model), and keeps the base's input normalisation
    ft = cfg.with_overrides(epochs=1, lr=1e-6, warmup_epochs=0)
    res = fit(sets["train"], sets["train"], vocab, ft, tmp_path / "ft.pt", init=tmp_path / "base.pt")
    assert res.metrics["val_top1"] == 1.0
    tuned = _state(tmp_path / "ft.pt")
    assert torch.equal(tuned["feat_mean"], base["feat_mean"])
    fresh = fit(sets["train"], sets["train"], vocab, ft, tmp_path / "fresh.pt")
    assert fresh.metrics["val_top1"] < 1.0
    # the init path is part of the run: another init is another run
    assert read_header(tmp_path / "ft.pt")["data_id"].endswith(f"init={(tmp_path / 'base.pt').resolve()}")
    with pytest.raises(InputError, match="architecture"):
        fit(sets["train"], sets["train"], vocab, ft.with_overrides(hidden=ft.hidden + 8),
            tmp_path / "bad.pt",
            init=tmp_path / "base.pt")


def test_domain_offsets_equal_a_hand_computation():
    labels = np.array([0, 0, 1, 2, 0, 0, 0, 1])
    domains = ["syn"] * 4 + ["real"] * 4
    offs, index, names = domain_offsets(labels, domains, 4, tau=0.5)
    assert names == ["real", "syn"] and index.tolist() == [1, 1, 1, 1, 0, 0, 0, 0]
    whole = np.log(np.array([5 + 1, 2 + 1, 1 + 1, 0 + 1]) / 12)
    real = np.log(np.array([3 + 1, 1 + 1, 0 + 1, 0 + 1]) / 8)
    syn = np.log(np.array([2 + 1, 1 + 1, 1 + 1, 0 + 1]) / 8)
    np.testing.assert_allclose(offs, 0.5 * np.stack([real - whole, syn - whole]), rtol=1e-6)
    # a domain whose class mix is the whole set's gets no offset, whatever tau
    same, _, _ = domain_offsets(np.array([0, 1, 0, 1]), ["a", "a", "b", "b"], 2, tau=3.0)
    np.testing.assert_allclose(same, 0.0, atol=1e-7)


@pytest.mark.parametrize("smoothing", [0.0, 0.1])
@pytest.mark.parametrize("weighted", [False, True])
def test_masked_cross_entropy_is_torchs_on_the_held_classes(smoothing, weighted):
    """With every class held it is torch's weighted, smoothed cross-entropy; with some held,
    each row's loss is that of its held classes' logits alone, and the others get no gradient."""
    import torch

    g = torch.Generator().manual_seed(0)
    logits = torch.randn(6, 5, generator=g, requires_grad=True)
    y = torch.tensor([0, 1, 2, 3, 4, 0])
    w = torch.rand(5, generator=g) + 0.1 if weighted else None
    full = torch.ones(6, 5, dtype=torch.bool)
    torch.testing.assert_close(masked_cross_entropy(logits, y, full, w, smoothing),
                               torch.nn.functional.cross_entropy(logits, y, weight=w,
                                                                 label_smoothing=smoothing))
    held = torch.from_numpy(domain_classes(np.array([0, 1, 2]), np.array([0, 0, 1]), 2, 5))
    assert held.tolist() == [[True, True, False, False, False], [False, False, True, False, False]]
    rows = torch.tensor([[True, True, False, True, False]] * 3 + [[False, True, True, True, True]] * 3)
    y2 = torch.tensor([0, 1, 3, 1, 2, 4])
    loss = masked_cross_entropy(logits, y2, rows, w, smoothing)
    num = den = 0.0
    for i in range(6):  # by hand: the same loss over each row's held logits only
        keep = rows[i].nonzero()[:, 0]
        t = int((keep == y2[i]).nonzero()[0, 0])
        wi = None if w is None else w[keep]
        li = torch.nn.functional.cross_entropy(logits[i, keep][None], torch.tensor([t]),
                                               weight=wi, label_smoothing=smoothing,
                                               reduction="sum")
        wt = 1.0 if w is None else w[y2[i]]
        num, den = num + li, den + wt
    torch.testing.assert_close(loss, num / den)
    loss.backward()
    assert torch.all(logits.grad[~rows] == 0) and torch.all(logits.grad[rows] != 0)


def test_domain_prior_off_keeps_every_config_and_fingerprint_as_before():
    vocab = get_vocabulary("commands")
    assert "domain_prior" not in TrainConfig().to_dict()  # the shipped runs' fingerprints
    on = TrainConfig(domain_prior=0.5)
    assert on.to_dict()["domain_prior"] == 0.5
    assert run_fingerprint(on, vocab, "d") != run_fingerprint(TrainConfig(), vocab, "d")
    assert TrainConfig(**{k: v for k, v in on.to_dict().items()}) == on
    with pytest.raises(ValueError, match="domain_prior must be >= 0, got -1"):
        TrainConfig(domain_prior=-1)
    assert "domain_mask" not in TrainConfig().to_dict()
    masked = TrainConfig(domain_mask=True)
    assert masked.to_dict()["domain_mask"] is True
    assert run_fingerprint(masked, vocab, "d") != run_fingerprint(TrainConfig(), vocab, "d")


def test_domain_prior_removes_a_shortcut_from_a_domain_with_only_some_classes(toy_sets, tmp_path):
    """The live model's problem in miniature: one domain (think real recordings) holds only
    some classes and looks different (here every feature is shifted by 2 std). Trained plainly,
    the look itself becomes evidence for those classes and the other classes, seen in that
    look, are misread; with the per-domain logit adjustment they are read by their signs."""
    vocab, sets = toy_sets
    tr, te = sets["train"], sets["test"]
    sd = np.concatenate(tr.features).std(0) + 1e-6

    def looked(cs, keep):
        i = [j for j, lab in enumerate(cs.labels) if lab in keep]
        return ClipSet([cs.features[j] + 2.0 * sd for j in i], cs.labels[i],
                       [cs.samples[j] for j in i])

    other = with_domain(looked(tr, (0, 1)), "other")
    train = merge_clips([with_domain(tr, "main")] * 5 + [other] * 5)
    probe = looked(te, (2, 3))  # classes the other domain never has, in its look
    from signvla.recognition.evaluate import evaluate_clips

    got = {}
    for name, kw in (("plain", {}), ("prior", {"domain_prior": 1.0}), ("mask", {"domain_mask": True})):
        cfg = get_preset("tiny").with_overrides(epochs=25, threads=1, **kw)
        fit(train, tr, vocab, cfg, tmp_path / f"m{name}.pt")
        rec = load_recognizer(tmp_path / f"m{name}.pt")
        assert evaluate_clips(rec, te)["top1"] == 100.0
        got[name] = evaluate_clips(rec, probe)["top1"]
    # the mask removes the push against the classes the domain lacks, not the pull toward
    # those it holds, so it removes less of the shortcut than the prior (50 % here)
    assert got["plain"] < 50.0 and got["prior"] >= 87.5 and got["mask"] >= got["plain"] + 25, got
    assert read_header(tmp_path / "mmask.pt")["train_config"]["domain_mask"] is True
    head = read_header(tmp_path / "mprior.pt")
    assert head["train_config"]["domain_prior"] == 1.0
    assert head["data_id"].endswith("domains=main 80, other 40")
    with pytest.raises(InputError, match="at least two domains"):
        fit(tr, tr, vocab, get_preset("tiny").with_overrides(domain_prior=1.0), tmp_path / "x.pt")
    with pytest.raises(InputError, match="domain_mask needs the training clips"):
        fit(tr, tr, vocab, get_preset("tiny").with_overrides(domain_mask=True), tmp_path / "x.pt")


def test_domain_critic_targets_and_reversed_gradient():
    """The critic sees only the classes two or more domains hold, with each domain counted
    alike there; its gradient reaches the model reversed and scaled by lam."""
    labels = np.array([0, 0, 1, 1, 2, 0, 0, 0, 0, 3])
    dom = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    held = domain_classes(labels, dom, 2, 5)
    shared, w = critic_targets(labels, dom, held)
    assert shared.tolist() == [True, False, False, False, False]
    # class 0: 2 clips of domain 0, 4 of domain 1 -> weights 1.5 and 0.75 (mean 1 per clip)
    np.testing.assert_allclose(w, [1.5, 0.75])
    with pytest.raises(InputError, match="needs a class that two or more domains hold"):
        critic_targets(np.array([0, 1]), np.array([0, 1]),
                       domain_classes(np.array([0, 1]), np.array([0, 1]), 2, 2))
    critic = build_domain_critic(4, 3, 2)
    x = torch.randn(5, 4, requires_grad=True)
    y, d = torch.tensor([0, 1, 2, 0, 1]), torch.tensor([0, 1, 0, 1, 0])
    grads = []
    for lam in (1.0, -0.5):  # 1: reversed; -0.5: not reversed, half as large
        torch.nn.functional.cross_entropy(critic(x, y, lam), d).backward()
        grads.append(x.grad.clone())
        x.grad = None
    torch.testing.assert_close(grads[0], -2.0 * grads[1])
    assert grads[0].abs().sum() > 0


def test_domain_adversarial_trains_resumes_and_stays_out_of_the_checkpoint(toy_sets, tmp_path):
    vocab, sets = toy_sets
    tr = sets["train"]
    sd = np.concatenate(tr.features).std(0) + 1e-6
    keep = [j for j, lab in enumerate(tr.labels) if lab in (0, 1)]
    other = with_domain(ClipSet([tr.features[j] + sd for j in keep], tr.labels[keep],
                                [tr.samples[j] for j in keep]), "other")
    train = merge_clips([with_domain(tr, "main"), other])
    cfg = get_preset("tiny").with_overrides(epochs=3, threads=1, domain_adversarial=0.5)
    assert "domain_adversarial" not in TrainConfig().to_dict()  # off: fingerprints as before
    assert cfg.to_dict()["domain_adversarial"] == 0.5
    with pytest.raises(ValueError, match="domain_adversarial must be >= 0, got -1"):
        TrainConfig(domain_adversarial=-1)
    fit(train, sets["val"], vocab, cfg, tmp_path / "full.pt")
    head = read_header(tmp_path / "full.pt")
    assert head["train_config"]["domain_adversarial"] == 0.5
    assert all(0.0 <= h["critic_acc"] <= 1.0 for h in head["history"])
    assert not any("critic" in k for k in _state(tmp_path / "full.pt"))  # training-only

    class Kill(Exception):
        pass

    def kill(epoch, rec):
        if epoch == 0:
            raise Kill

    with pytest.raises(Kill):
        fit(train, sets["val"], vocab, cfg, tmp_path / "cut.pt", on_epoch_end=kill)
    assert fit(train, sets["val"], vocab, cfg, tmp_path / "cut.pt").resumed_from_epoch == 1
    a, b = _state(tmp_path / "full.pt"), _state(tmp_path / "cut.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)  # the critic resumed too
    with pytest.raises(InputError, match="domain_adversarial 0.5 needs the training clips"):
        fit(tr, sets["val"], vocab, cfg, tmp_path / "x.pt")


def test_training_rejects_empty_splits(toy_sets, tmp_path):
    vocab, sets = toy_sets
    empty = type(sets["val"])([], np.zeros(0, np.int64), [])
    with pytest.raises(InputError, match="validation split is empty"):
        fit(sets["train"], empty, vocab, get_preset("tiny"), tmp_path / "e.pt")


def test_dataset_problems_are_named(toy_root, tmp_path):
    import shutil

    root = tmp_path / "broken"
    shutil.copytree(toy_root, root)
    victim = next((root / "landmarks").rglob("*.npz"))
    victim.write_bytes(b"garbage")
    ds = open_dataset(root)
    vocab = resolve_vocab(ds, "auto")
    with pytest.raises(InputError, match=victim.name):
        for sp in ("train", "val", "test"):
            load_clips(ds, sp, vocab)
    with pytest.raises(KeyError, match="unknown vocabulary 'klingon'"):
        resolve_vocab(ds, "klingon")
    assert resolve_vocab(ds, "commands").name == "commands"


# ---- CLI -----------------------------------------------------------------------------------
def test_cli_train_evaluate_ablate_recognize(toy_root, tmp_path, capsys):
    ck = tmp_path / "m.pt"
    assert main(["train", "--data", str(toy_root), "--out", str(ck), "--preset", "tiny",
                 "--epochs", "12", "--threads", "1", "--json", "-q"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["metrics"]["finished"] and out["vocab"] == "custom-4"
    rep = tmp_path / "rep"
    assert main(["evaluate", "--data", str(toy_root), "--checkpoint", str(ck), "--report",
                 str(rep), "--json", "-q"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["samples"] == 16 and 0 <= ev["top1"] <= ev["top5"] <= 100
    assert ev["synthetic"] is True  # toy clips say so in their meta
    assert {"report.json", "table2.md", "per_class.csv", "confusion.png"} <= {
        p.name for p in rep.iterdir()}
    clip = next((toy_root / "landmarks").rglob("CUP_0.npz"))
    assert main(["recognize", str(clip), "--checkpoint", str(ck), "--top", "3", "--json"]) == 0
    rc = json.loads(capsys.readouterr().out)
    assert len(rc["top"]) == 3 and rc["gloss"] in GLOSSES4
    assert sum(t["prob"] for t in rc["top"]) <= 1.0 + 1e-6
    abl = tmp_path / "abl"
    assert main(["ablate", "--data", str(toy_root), "--out", str(abl), "--preset", "tiny",
                 "--epochs", "3", "--threads", "1", "--json", "-q"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["model"] for r in rows] == ["lstm", "attn-lstm"]
    assert "Attn-LSTM (custom-4, 4, SYNTHETIC)" in (abl / "table1.md").read_text()
    assert rows[0]["synthetic"] is True
    # errors name the bad file and exit 1 without a traceback
    assert main(["evaluate", "--data", str(tmp_path / "nope"), "--checkpoint", str(ck)]) == 1
    assert "nope" in capsys.readouterr().err
    assert main(["recognize", str(tmp_path / "x.npz"), "--checkpoint", str(ck)]) == 1
    assert "x.npz" in capsys.readouterr().err


@pytest.mark.slow
def test_killed_training_process_resumes_to_the_same_model(toy_root, tmp_path):
    """A real SIGKILL of `signvla train`, then the same command again."""
    exe = [sys.executable, "-m", "signvla.cli", "train", "--data", str(toy_root), "--preset",
           "tiny", "--epochs", "25", "--threads", "1", "-q"]
    env = {**os.environ, "SIGNVLA_NO_PROGRESS": "1"}
    ref = tmp_path / "ref.pt"
    subprocess.run(exe + ["--out", str(ref)], check=True, env=env, timeout=300)
    cut = tmp_path / "cut.pt"
    proc = subprocess.Popen(exe + ["--out", str(cut)], env=env)
    rpath = resume_path(cut)
    deadline = time.monotonic() + 120
    while not rpath.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if not rpath.exists():
        pytest.fail("training finished before it could be killed; make the run longer")
    subprocess.run(exe + ["--out", str(cut)], check=True, env=env, timeout=300)
    assert not rpath.exists()
    a, b = _state(ref), _state(cut)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_synthetic_sets_that_list_the_same_samples_have_different_fingerprints(tmp_path):
    """Two synth sets of other noise presets have identical splits.csv files; a finished training
    run on one must not be taken for a run on the other (the header records what made each)."""
    from signvla.data.dataset import SignDataset
    from signvla.data.synth.dataset import SynthConfig, generate_dataset
    from signvla.data.synth.lexicon import lexicon_digest
    from signvla.recognition.cli import _data_meta
    from signvla.recognition.data import dataset_fingerprint

    cfg = SynthConfig(vocab="commands", signers=3, seed=2)
    for name, noise in (("a", "mediapipe"), ("b", "mediapipe-flatz"), ("c", "mediapipe")):
        generate_dataset(tmp_path / name, SynthConfig(**{**cfg.__dict__, "noise": noise}))
    a, b, c = (SignDataset.open(tmp_path / n) for n in "abc")
    assert (tmp_path / "a" / "splits.csv").read_bytes() == (tmp_path / "b" / "splits.csv").read_bytes()
    assert dataset_fingerprint(a) != dataset_fingerprint(b)
    assert dataset_fingerprint(a) == dataset_fingerprint(c)  # same recipe, same identity
    made = _data_meta([b], {})["data"]["generated"][0]
    assert made["config"]["noise"] == "mediapipe-flatz" and made["lexicon"] == lexicon_digest()
