"""Real public MediaPipe-landmark data (issue 18), where it has been brought in.

Third-party data is never committed. Bring it in with ``git archive`` from a clone (see
docs/datasets.md, "Real public landmark data") into ``$SIGNVLA_REAL_DATA`` (default
``runs/real`` of the checkout):

    asl_tester/   MP_Data of github:Adarsha16/ASL_tester   (per-frame .npy, 170 values)
    gislr/        github:jojangandha-saha/asl_signs_isl    (GISLR parquet + train_new_csv.csv)
    aslai/        github:borisgraudt/asl-ai's data/raw_gestures (63-value frames, A-Z)
    traduttore/   LETTER_Data and MP_Data of github:traduttore/traduttore-model (126 / 258 values)
    fowl/         MP_Data of github:FowlDeadPool/sign-sentence-net (1662 values)
    detectron/    data/ of github:Yashwanth-Karumanchi/Detectron--A-user-friendly-sign-language-translator
    claira/, arystone/  STOP signers held out from every model (1662 values)
    ksukkau_clips/  webcam videos of BOOK, MILK, NO, YES by five people (github:ksukkau/COMP_4989_Project)
    grp_stills_lm/, aditi_stills_lm/, vita_stills_lm/  letter photos read by MediaPipe Hands
    jg_letters/, jg_gislr/  github:jaswanthguptha/signlang-project's webcam letters (63-value
                  frames) and GISLR takes of BOOK and PHONE ((100, 63) arrays, one file each)

``scripts/real_data.sh`` brings all of them in at their pinned commits.

Each test skips, saying which folder is missing, where the data is absent (the default CI
machine has none of it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from signvla.data.adapters import AdapterConfig, convert
from signvla.data.dataset import SignDataset
from signvla.features import FEATURES_V1
from signvla.recognition.ood import check_clip
from signvla.recognition.predict import load_recognizer

REAL = Path(os.environ.get("SIGNVLA_REAL_DATA", Path(__file__).resolve().parents[1] / "runs" / "real"))


def need(name: str) -> Path:
    p = REAL / name
    if not p.is_dir():
        pytest.skip(f"real data {p} not present (bring it in with scripts/real_data.sh; "
                    "docs/datasets.md)")
    return p


def test_asl_tester_real_sequences_only(tmp_path):
    root = need("asl_tester")
    rep = convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="APPLE,BOOK,NO,YES"))
    # 30 sequence folders per gloss, the rest jittered copies made by the repo's own script
    assert rep["layouts"] == {"npy-mediapipe-vectors-holistic-reduced": rep["samples"]}
    assert rep["samples"] == 31 and rep["skipped_implausible"] == 4 * 30 - 31
    ds = SignDataset.open(tmp_path / "ds")
    rec = load_recognizer("commands")
    for s in ds.samples[:8]:
        seq = ds.load(s)
        assert seq.meta["convention"]["steps"] == []  # already MediaPipe's convention
        assert check_clip(rec, FEATURES_V1.compute(seq)).ok


def _evaluate(data: Path, checkpoint: str, capsys) -> dict:
    import json

    from signvla.cli import main

    capsys.readouterr()
    assert main(["evaluate", "--data", str(data), "--checkpoint", checkpoint, "--split", "all",
                 "--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)


def test_shipped_commands_model_meets_the_real_signer_target(tmp_path, capsys):
    """Issue 18's target on real WLASL signers the model never saw: >= 80 % top-1 over APPLE,
    BOOK, NO, YES and each >= 70 % (measured 87.10: 6/7, 4/5, 9/9, 8/10; docs/training.md)."""
    root = need("asl_tester")
    convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="APPLE,BOOK,NO,YES"))
    r = _evaluate(tmp_path / "ds", "commands", capsys)
    per = {c["gloss"]: c["accuracy"] for c in r["per_class"] if c["total"]}
    assert r["samples"] == 31 and r["top1"] >= 80, per
    assert set(per) == {"APPLE", "BOOK", "NO", "YES"} and min(per.values()) >= 70, per


def test_shipped_commands_model_reads_stop_from_held_out_real_signers(tmp_path, capsys):
    """STOP, the sign that matters most at the robot, from the two real STOP signers no model
    trains on (Claira27: 82 of 100, arystone: 18 of 30 when measured; both were read as CREAM
    or BOX before Detectron's real STOP was in training: 19 and 0)."""
    got = {}
    for name, root in (("claira", need("claira") / "data"), ("arystone", need("arystone") / "MP_Data")):
        convert("npy", root, tmp_path / name, AdapterConfig(vocabulary="STOP,YES"))
        r = _evaluate(tmp_path / name, "commands", capsys)
        got[name] = next(c["accuracy"] for c in r["per_class"] if c["gloss"] == "STOP")
    assert got["claira"] >= 75 and got["arystone"] >= 50, got


def test_shipped_alphabet_model_meets_the_real_signer_target(tmp_path, capsys):
    """Issue 18's target: >= 80 % top-1 over A-Z on asl-ai's signer (measured 81.54 on the
    650 16-frame clips of scripts/real_data.sh's conversion)."""
    root = need("aslai") / "data" / "raw_gestures"
    convert("npy", root, tmp_path / "ds",
            AdapterConfig(vocabulary="alphabet", mirrored=True, clip_frames=16))
    r = _evaluate(tmp_path / "ds", "alphabet", capsys)
    assert r["samples"] == 650 and r["top1"] >= 80, r["top_confusions"][:5]


def test_shipped_alphabet_model_on_a_second_real_fingerspelling_signer(tmp_path, capsys):
    """The same target on Detectron's author (MIT; never in any training set of the alphabet
    model): 780 takes, half signed with each hand (measured 80.00 %; docs/training.md)."""
    root = need("detectron") / "data"
    rep = convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="alphabet"))
    assert rep["samples"] == 780 and rep["layouts"] == {"npy-mediapipe-vectors-hands": 780}
    r = _evaluate(tmp_path / "ds", "alphabet", capsys)
    assert r["top1"] >= 80, r["top_confusions"][:5]


@pytest.mark.slow
def test_shipped_commands_model_on_webcam_videos_of_five_more_signers(tmp_path, capsys):
    """Real videos, not landmark files: 24 webcam takes of BOOK, MILK, NO and YES by five people
    at home (no licence: never trained on), through the folder adapter and the real MediaPipe
    (``signvla extract``). Measured 2026-12-25: 83.33 % (BOOK 5/6, MILK 4/6, NO 6/6, YES 5/6);
    the live ``signs`` model 62.50 % (MILK 0/6, which it has no real recording of)."""
    import json

    from signvla.cli import main

    pytest.importorskip("mediapipe", reason="extraction needs MediaPipe (extra 'mediapipe')")
    root = need("ksukkau_clips")
    rep = convert("folder", root, tmp_path / "ds", AdapterConfig(vocabulary="commands"))
    assert rep["samples"] == 24 and rep["signers"] == 5 and rep["signer_disjoint"], rep
    capsys.readouterr()
    assert main(["extract", "--dataset", str(tmp_path / "ds"), "--json", "-q"]) == 0
    ex = json.loads(capsys.readouterr().out)
    assert ex["ok"] and ex.get("failed", 0) == 0, ex
    r = _evaluate(tmp_path / "ds", "commands", capsys)
    per = {c["gloss"]: c["correct"] for c in r["per_class"] if c["total"]}
    assert r["samples"] == 24 and r["top1"] >= 75, (per, r["top_confusions"][:5])
    assert per["BOOK"] >= 4 and per["NO"] >= 5 and per["YES"] >= 4, per
    assert r["ood"]["flagged_clips"] == 0, r["ood"]


@pytest.mark.parametrize("name, photos, floor", [("grp", 587, 70), ("aditi", 806, 55)])
def test_shipped_alphabet_model_on_still_photos_of_two_more_fingerspellers(
        name, photos, floor, tmp_path, capsys):
    """Two more real signers, never trained on (GPL-3.0 photos, each a 16-frame clip of itself;
    scripts/real_data.sh): measured 2026-12-25 at 75.30 % (grp1605, 22 letters) and 60.30 %
    (Aditi-T27, 26 letters), below the 80 % target (docs/training.md). The photos are close-ups,
    and the guard says so: the hand is over twice the training hands' size, not a z to convert."""
    root = need(f"{name}_stills_lm/clips")
    convert("folder", root, tmp_path / "ds", AdapterConfig(vocabulary="alphabet"))
    r = _evaluate(tmp_path / "ds", "alphabet", capsys)
    assert r["samples"] == photos and r["top1"] >= floor, r["top_confusions"][:5]
    z = r["ood"]["groups"]["right ABS-z"]
    assert z["clips"] >= photos // 4 and "larger in the image" in z["cause"], z


def test_shipped_alphabet_model_on_vitas_photos(tmp_path, capsys):
    """A fifth real fingerspeller, never trained on (ViTA, MIT: 779 webcam photos of A-Z, each a
    16-frame clip of itself). Measured 2026-12-25 at 79.85 %: the 24 static letters 86.51 %,
    J and Z 0 (motion letters, photographed as one held pose; docs/training.md)."""
    root = need("vita_stills_lm/clips")
    convert("folder", root, tmp_path / "ds", AdapterConfig(vocabulary="alphabet"))
    r = _evaluate(tmp_path / "ds", "alphabet", capsys)
    assert r["samples"] == 779 and r["top1"] >= 75, r["top_confusions"][:5]
    static = [c for c in r["per_class"] if c["total"] and c["gloss"] not in ("J", "Z")]
    assert len(static) == 24
    right = sum(c["correct"] for c in static) / sum(c["total"] for c in static)
    assert right >= 0.80, r["top_confusions"][:5]


def test_shipped_alphabet_model_on_a_sixth_fingerspellers_webcam_frames(tmp_path, capsys):
    """A sixth real fingerspeller, never trained on (jaswanthguptha's own webcam, no licence):
    100 consecutive frames per letter of a mirrored picture, cut into 153 clips of 16.
    Measured 2026-12-25 at 65.36 %: S, U, G, B, C and P never (as M, R, Q, IDLE, Q, X/Z), the
    photo signers' confusions; read un-mirrored as a left hand 66.01 % (docs/training.md)."""
    root = need("jg_letters") / "data"
    rep = convert("npy", root, tmp_path / "ds",
                  AdapterConfig(vocabulary="alphabet", mirrored=True, clip_frames=16))
    assert rep["samples"] == 153 and rep["layouts"] == {"npy-mediapipe-vectors-one-hand": 153}
    r = _evaluate(tmp_path / "ds", "alphabet", capsys)
    assert r["top1"] >= 60, r["top_confusions"][:5]


def test_gislr_takes_one_file_each(tmp_path):
    """GISLR's BOOK and PHONE as jaswanthguptha's extract_landmarks.py saved them: one (100, 63)
    array per take, the signing hand turned into a right hand. Each file is one clip of 100
    frames, in the right-hand slot, and the hand is a right hand by its shape (the palm's
    normal against the fingers' curl, as the held-out right hands of Detectron read)."""
    root = need("jg_gislr") / "data"
    rep = convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="commands"))
    assert rep["samples"] == 160 and rep["failed"] == 0
    ds = SignDataset.open(tmp_path / "ds")
    assert sorted({s.gloss for s in ds.samples}) == ["BOOK", "PHONE"]
    curl = []
    for smp in ds.samples:
        seq = ds.load(smp)
        assert len(seq) == 100 and seq.present[:, 1].all() and not seq.present[:, 0].any()
        h = seq.landmarks[:, 1].astype(np.float64)
        normal = np.cross(h[:, 9] - h[:, 0], h[:, 5] - h[:, 17])
        tips = (h[:, [8, 12, 16, 20]] - h[:, [5, 9, 13, 17]]).mean(axis=1)
        curl.append(np.sign(np.einsum("ti,ti->t", tips, normal)).mean())
    assert np.mean(np.array(curl) < 0) > 0.8  # a left hand's curl is positive


@pytest.mark.slow
def test_live_pipeline_reads_a_real_fingerspellers_letters_in_a_row(tmp_path):
    """What a real signer gets from the live pipeline (sliding window, live buffer): Detectron's
    author's 780 letter takes (never in any training set) played one at a time and 40 streams of
    3-5 takes in a row (tools/score_real_streams.py). Measured 2026-12-24 with the live preset's
    repeat gap of 40: 384 of 780 committed, gloss error 49.4 % in a row (with the gap of 24 it
    replaced: the same 384 and 54.8 %, a held letter committed twice); docs/streaming.md."""
    import json
    import subprocess
    import sys

    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    root = need("detectron") / "data"
    convert("npy", root, tmp_path / "ds", AdapterConfig(vocabulary="alphabet"))
    out = tmp_path / "streams.json"
    r = subprocess.run([sys.executable, str(Path(__file__).resolve().parents[1] / "tools" /
                                            "score_real_streams.py"),
                        "--data", str(tmp_path / "ds"), "--checkpoint", "signs", "--concat", "40",
                        "--json", str(out)], capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr
    [res] = json.loads(out.read_text())
    per = res["sets"][str(tmp_path / "ds")]
    assert sum(v["clips"] for v in per.values()) == 780
    assert sum(v["committed"] for v in per.values()) >= 360, per
    assert res["concatenated"][str(tmp_path / "ds")]["gloss_error"] <= 0.52, res["concatenated"]


def test_gislr_repo_with_its_csv(tmp_path):
    root = need("gislr")
    rep = convert("gislr", root / "asl_dataset_new" / "kaggle" / "new_asl_signs",
                  tmp_path / "ds", AdapterConfig(vocabulary="all", limit_per_gloss=60,
                                                 csv=str(root / "train_new_csv.csv")))
    assert rep["failed"] == 0 and rep["signer_disjoint"] and rep["glosses"] == 2
    ds = SignDataset.open(tmp_path / "ds")
    for sp in ("train", "val", "test"):
        assert {s.gloss for s in ds.split(sp)} == {"HELLO", "THANKYOU"}
    seq = ds.load(ds.samples[0])
    assert np.isfinite(seq.landmarks).all() and seq.present.any()


def test_aslai_fingerspelling_frames(tmp_path):
    root = need("aslai") / "data" / "raw_gestures"
    rep = convert("npy", root, tmp_path / "ds",
                  AdapterConfig(vocabulary="alphabet", mirrored=True, limit_per_gloss=2))
    assert rep["samples"] == 52 and rep["layouts"] == {"npy-mediapipe-vectors-one-hand": 52}
    ds = SignDataset.open(tmp_path / "ds")
    rec = load_recognizer("alphabet")
    reports = [check_clip(rec, FEATURES_V1.compute(ds.load(s))) for s in ds.samples]
    assert all(r.ok for r in reports)


def test_traduttore_letters_by_named_signer(tmp_path):
    """Its collectors numbered each signer's takes (alex 0-29, danial 30-59, cam 60-89): with
    those ranges the splits are signer-disjoint, every letter is in every split (but Z and
    the neutral class, which only alex and danial recorded), and the right hand (un-mirrored
    Holistic) carries the letters."""
    from signvla.data.adapters.common import parse_signer_ranges

    root = need("traduttore") / "LETTER_Data"
    rep = convert("npy", root, tmp_path / "ds", AdapterConfig(
        vocabulary="alphabet+idle", gloss_map={"-": "IDLE"},
        signer_ranges=parse_signer_ranges("alex:0-29,danial:30-59,cam:60-89")))
    assert rep["signer_disjoint"] and rep["signers"] == 3 and rep["glosses"] == 27
    assert rep["layouts"] == {"npy-mediapipe-vectors-hands": rep["samples"]}
    ds = SignDataset.open(tmp_path / "ds")
    splits = {sp: {s.participant for s in ds.split(sp)} for sp in ("train", "val", "test")}
    assert all(len(v) == 1 for v in splits.values()) and len(set().union(*splits.values())) == 3
    missing = {next(iter(splits[sp])): {"IDLE", "Z"} - {s.gloss for s in ds.split(sp)}
               for sp in splits}
    assert missing == {"alex": set(), "danial": set(), "cam": {"IDLE", "Z"}}  # 60 takes: no cam
    for sp in splits:
        assert len({s.gloss for s in ds.split(sp)}) >= 25
    seq = ds.load(next(s for s in ds.samples if s.gloss == "B"))
    assert seq.present[:, 1].mean() > 0.9  # the right hand
