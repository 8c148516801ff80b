"""Dataset adapters on tiny corpora generated in the exact upstream layouts."""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from signvla.data.adapters import AdapterConfig, convert, normalize_gloss
from signvla.data.adapters.common import load_gloss_map
from signvla.data.dataset import SignDataset
from signvla.errors import InputError

cv2 = pytest.importorskip("cv2", reason="opencv (the 'vision' extra) is not installed")
from signvla.sources import open_source, write_video  # noqa: E402


def tiny_video(path: Path, n: int = 4, value: int = 0) -> Path:
    frames = np.full((n, 24, 32, 3), value, np.uint8)
    for i in range(n):
        frames[i, :, : 2 + 3 * i] = 255  # frame index readable from the picture
    return write_video(path, frames, fps=10)


def test_normalize_gloss():
    assert normalize_gloss("APPLE") == "APPLE"
    assert normalize_gloss("APPLE1") == "APPLE"
    assert normalize_gloss("remember_2") == "REMEMBER"
    assert normalize_gloss("book") == "BOOK"
    assert normalize_gloss(" Ice-Cream ") == "ICECREAM"
    assert normalize_gloss("9OCLOCK") == "9OCLOCK"
    assert normalize_gloss("1") == "1"
    assert normalize_gloss("APPLE1", strip_variants=False) == "APPLE1"


def test_config_validation_lists_choices():
    with pytest.raises(KeyError, match="choose one of: commands"):
        AdapterConfig(vocabulary="comands")
    with pytest.raises(KeyError, match="symlink, copy, none"):
        AdapterConfig(link="hardlink")
    with pytest.raises(ValueError, match="summing to 1"):
        AdapterConfig(fractions=(0.5, 0.5, 0.5))
    assert AdapterConfig(vocabulary="APPLE,book").glosses() == {"APPLE", "BOOK"}
    assert AdapterConfig(vocabulary="all").glosses() is None


# ---- ASL Citizen ----------------------------------------------------------------------------

def asl_citizen(root: Path) -> Path:
    """ASL_Citizen/{splits/{train,val,test}.csv, videos/}; signer-disjoint splits."""
    base = root / "ASL_Citizen"
    rows = {
        "train": [("P1", "111-APPLE.mp4", "APPLE", "A_01_001"),
                  ("P1", "112-APPLE2.mp4", "APPLE2", "A_01_002"),
                  ("P2", "113-BOOK.mp4", "BOOK", "B_02_001"),
                  ("P2", "114-ZEBRA.mp4", "ZEBRA", "Z_01_001"),
                  ("P2", "115-CUP.mp4", "CUP", "C_03_001")],
        "val": [("P3", "211-APPLE.mp4", "APPLE", "A_01_001"),
                ("P3", "gone.mp4", "BOOK", "B_02_001")],  # listed, but the video is missing
        "test": [("P4", "311-BOOK.mp4", "BOOK", "B_02_001"),
                 ("P4", "312-CUP.mp4", "CUP", "C_03_001")],
    }
    (base / "splits").mkdir(parents=True)
    for split, rs in rows.items():
        with open(base / "splits" / f"{split}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["Participant ID", "Video file", "Gloss", "ASL-LEX Code"])
            w.writerows(rs)
        for _, video, _, _ in rs:
            if video != "gone.mp4":
                tiny_video(base / "videos" / video)
    return root


def test_asl_citizen_filters_to_the_vocabulary_and_keeps_splits(tmp_path):
    root = asl_citizen(tmp_path / "corpus")
    rep = convert("asl-citizen", root, tmp_path / "ds")
    ds = SignDataset.open(tmp_path / "ds")
    assert rep["samples"] == len(ds) == 7  # ZEBRA dropped, gone.mp4 reported
    assert rep["dropped_rows_not_in_vocabulary"] == 1 and rep["missing_videos"] == 1
    assert rep["merged_variants"] == {"APPLE": ["APPLE", "APPLE2"]}
    assert ds.glosses() == ["APPLE", "BOOK", "CUP"]
    assert {s.split for s in ds.split("val")} == {"val"} and len(ds.split("test")) == 2
    assert ds.signers("train") == {"P1", "P2"} and ds.signers("test") == {"P4"}
    ds.check_signer_disjoint()
    assert rep["signer_disjoint"] and rep["split_mode"] == "keep"
    s = ds.samples[0]
    assert s.asl_lex == "A_01_001" and s.video == "videos/111-APPLE.mp4"
    link = tmp_path / "ds" / s.video
    assert link.is_symlink() and open_source(link).num_frames == 4
    assert "BASKET" in rep["missing_glosses"]
    # rerun is idempotent; --vocab all keeps ZEBRA; copy mode makes real files
    rep2 = convert("asl-citizen", root / "ASL_Citizen", tmp_path / "ds2",
                   AdapterConfig(vocabulary="all", link="copy", strip_variants=False))
    ds2 = SignDataset.open(tmp_path / "ds2")
    assert "ZEBRA" in ds2.glosses() and "APPLE2" in ds2.glosses() and rep2["samples"] == 8
    assert not (tmp_path / "ds2" / ds2.samples[0].video).is_symlink()


def test_asl_citizen_bad_layouts_are_named(tmp_path):
    with pytest.raises(InputError, match="no splits/ folder"):
        convert("asl-citizen", tmp_path, tmp_path / "out")
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "train.csv").write_text("Participant,Video,Gloss\nP1,a.mp4,APPLE\n")
    with pytest.raises(InputError, match=r"train.csv: missing columns \['Participant ID'"):
        convert("asl-citizen", tmp_path, tmp_path / "out")
    with pytest.raises(KeyError, match="choose one of: asl-citizen, wlasl, gislr, folder"):
        convert("asl", tmp_path, tmp_path / "out")


def test_gloss_map_files(tmp_path):
    (tmp_path / "m.json").write_text(json.dumps({"REMEMBER2": "MEMORY"}))
    assert load_gloss_map(tmp_path / "m.json") == {"REMEMBER2": "MEMORY"}
    (tmp_path / "m.csv").write_text("# upstream,ours\nMUG,CUP\n")
    assert load_gloss_map(tmp_path / "m.csv") == {"MUG": "CUP"}
    (tmp_path / "bad.csv").write_text("MUG\n")
    with pytest.raises(InputError, match="bad.csv line 1"):
        load_gloss_map(tmp_path / "bad.csv")


# ---- WLASL ----------------------------------------------------------------------------------

def wlasl(root: Path) -> Path:
    entries = []
    vid = 100
    for gloss in ("book", "apple", "cup", "zebra"):
        inst = []
        for signer in (1, 2, 3, 4, 5):
            vid += 1
            inst.append({"bbox": [0, 0, 32, 24], "fps": 25, "frame_end": -1, "frame_start": 1,
                         "instance_id": signer, "signer_id": signer, "source": "test",
                         "split": "train" if signer < 4 else "test", "url": "", "variation_id": 0,
                         "video_id": f"{vid:05d}"})
            tiny_video(root / "videos" / f"{vid:05d}.mp4", n=6)
        entries.append({"gloss": gloss, "instances": inst})
    entries[0]["instances"][0].update(frame_start=2, frame_end=4)  # a sign inside a longer video
    (root / "videos" / f"{entries[1]['instances'][4]['video_id']}.mp4").unlink()  # not downloaded
    (root / "WLASL_v0.3.json").write_text(json.dumps(entries))
    return root


def test_wlasl_makes_signer_disjoint_splits_and_trims(tmp_path):
    root = wlasl(tmp_path / "wlasl")
    rep = convert("wlasl", root, tmp_path / "ds")
    ds = SignDataset.open(tmp_path / "ds")
    assert rep["samples"] == 14 and rep["missing_videos"] == 1 and rep["trimmed_instances"] == 1
    assert ds.glosses() == ["APPLE", "BOOK", "CUP"]
    ds.check_signer_disjoint()
    assert rep["signer_disjoint"] and all(ds.split(sp) for sp in ("train", "val", "test"))
    trimmed = [s for s in ds.samples if "_2-4" in s.video]
    assert len(trimmed) == 1 and trimmed[0].gloss == "BOOK"
    frames = list(open_source(tmp_path / "ds" / trimmed[0].video))
    assert len(frames) == 3  # frames 2..4 of 6
    bar = [int((f.image[12, :, 0] > 128).sum()) for f in frames]
    assert bar[0] > 2  # starts at the 2nd frame (bar 5 px), not the 1st (2 px)
    keep = convert("wlasl", root, tmp_path / "keep", AdapterConfig(splits="keep"))
    assert keep["per_split"]["val"] == 0 and keep["per_split"]["test"] > 0


def test_wlasl_bad_json(tmp_path):
    (tmp_path / "WLASL_v0.3.json").write_text("{not json")
    with pytest.raises(InputError, match="WLASL_v0.3.json: not valid JSON"):
        convert("wlasl", tmp_path, tmp_path / "o")
    (tmp_path / "WLASL_v0.3.json").write_text(json.dumps([{"gloss": "book"}]))
    with pytest.raises(InputError, match="entry 0 lacks"):
        convert("wlasl", tmp_path, tmp_path / "o")


# ---- Kaggle GISLR ---------------------------------------------------------------------------

pa = pytest.importorskip("pyarrow", reason="pyarrow (the 'sim' extra) is not installed")
import pyarrow.parquet as pq  # noqa: E402

PARTS = (("face", 468), ("left_hand", 21), ("pose", 33), ("right_hand", 21))


def gislr_clip(path: Path, frames: list[int], left_missing: set[int], seed: int) -> np.ndarray:
    """One parquet file in GISLR's layout; returns the true hands (T, 2, 21, 3)."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {k: [] for k in ("frame", "row_id", "type", "landmark_index",
                                              "x", "y", "z")}
    truth = np.zeros((len(frames), 2, 21, 3))
    for t, fr in enumerate(frames):
        for kind, n in PARTS:
            for i in range(n):
                xyz = rng.random(3)
                if kind.endswith("hand") and i == 0:
                    xyz[2] = 0.0  # MediaPipe hand z is relative to the wrist
                if kind == "left_hand" and fr in left_missing:
                    xyz = np.full(3, np.nan)
                if kind.endswith("hand") and np.isfinite(xyz).all():
                    truth[t, 0 if kind == "left_hand" else 1, i] = xyz
                cols["frame"].append(fr)
                cols["row_id"].append(f"{fr}-{kind}-{i}")
                cols["type"].append(kind)
                cols["landmark_index"].append(i)
                for k, v in zip("xyz", xyz, strict=True):
                    cols[k].append(float(v))
    table = pa.table({"frame": pa.array(cols["frame"], pa.int16()),
                      "row_id": cols["row_id"], "type": cols["type"],
                      "landmark_index": pa.array(cols["landmark_index"], pa.int16()),
                      "x": cols["x"], "y": cols["y"], "z": cols["z"]})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return truth


def gislr(root: Path) -> dict:
    rows, truths = [], {}
    seq = 1000
    for participant in (16069, 18796, 26734, 29302):
        for g, sign in enumerate(("cup", "tv", "up")):
            seq += 1
            rel = f"train_landmark_files/{participant}/{seq}.parquet"
            truths[seq] = gislr_clip(root / rel, [20 + k for k in range(4)],
                                     {21} if g == 0 else set(), seq)
            rows.append({"path": rel, "participant_id": participant, "sequence_id": seq,
                         "sign": sign})
    with open(root / "train.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["path", "participant_id", "sequence_id", "sign"])
        w.writeheader()
        w.writerows(rows)
    return truths


def test_gislr_parquet_becomes_landmark_files(tmp_path):
    truths = gislr(tmp_path / "gislr")
    rep = convert("gislr", tmp_path / "gislr", tmp_path / "ds")
    ds = SignDataset.open(tmp_path / "ds")
    assert rep["samples"] == 8 and ds.glosses() == ["CUP", "UP"]  # "tv" is not a command sign
    assert rep["converted"] == 8 and rep["failed"] == 0
    ds.check_signer_disjoint()
    for s in ds.samples:
        seq = ds.load(s)
        sid = int(Path(s.landmarks).stem)
        assert len(seq) == 4 and seq.extractor == "kaggle-gislr-mediapipe-holistic"
        np.testing.assert_allclose(seq.landmarks, truths[sid], atol=1e-6)
        assert seq.present[:, 1].all()
        assert seq.present[:, 0].tolist() == ([True, False, True, True] if s.gloss == "CUP"
                                              else [True] * 4)
        assert seq.pose is not None and seq.pose[..., 3].all()
        assert seq.meta["gloss"] == s.gloss and s.video == ""
    rep2 = convert("gislr", tmp_path / "gislr", tmp_path / "ds")  # resumable: nothing redone
    assert rep2["converted"] == 0 and rep2["reused"] == 8


def test_gislr_mirrored_swaps_hands_and_bad_files(tmp_path):
    truths = gislr(tmp_path / "g")
    convert("gislr", tmp_path / "g", tmp_path / "m", AdapterConfig(mirrored=True))
    ds = SignDataset.open(tmp_path / "m")
    s = ds.samples[0]
    seq = ds.load(s)
    t = truths[int(Path(s.landmarks).stem)]
    np.testing.assert_allclose(seq.landmarks[:, 0, :, 0], np.where(t[:, 1, :, 0] != 0,
                                                                  1 - t[:, 1, :, 0], 0), atol=1e-6)
    bad = tmp_path / "g" / "train_landmark_files" / "16069" / "1001.parquet"
    bad.write_bytes(b"PAR1 truncated")
    rep = convert("gislr", tmp_path / "g", tmp_path / "fresh")
    assert rep["failed"] == 1 and "1001.parquet" in rep["failures"][0]["input"]
    assert rep["samples"] == 7


# ---- plain folder ---------------------------------------------------------------------------

def test_folder_of_gloss_clips(tmp_path):
    root = tmp_path / "clips"
    for gloss in ("APPLE", "cup", "Zebra"):
        for signer in ("p01", "p02", "p03", "p04"):
            tiny_video(root / gloss / f"{signer}_{gloss.lower()}_1.mp4")
    rep = convert("folder", root, tmp_path / "ds")
    ds = SignDataset.open(tmp_path / "ds")
    assert ds.glosses() == ["APPLE", "CUP"] and rep["samples"] == 8
    assert ds.signers() == {"p01", "p02", "p03", "p04"} and rep["signer_disjoint"]
    ds.check_signer_disjoint()
    assert (tmp_path / "ds" / ds.samples[0].video).is_symlink()
    (root / "cup" / "take2.mp4").write_bytes((root / "cup" / "p01_cup_1.mp4").read_bytes())
    rep = convert("folder", root, tmp_path / "ds2",
                  AdapterConfig(limit_per_gloss=3, link="none"))
    assert rep["samples"] == 6
    ds2 = SignDataset.open(tmp_path / "ds2")
    assert all((tmp_path / "ds2" / s.video).is_file() for s in ds2.samples)
    assert ds2.samples[0].video.startswith("../")
    rep3 = convert("folder", root, tmp_path / "ds3")
    assert rep3["signer_disjoint"] is False  # take2.mp4 names no signer


def test_dataset_cli(tmp_path):
    from signvla.cli import main

    root = asl_citizen(tmp_path / "corpus")
    assert main(["dataset", "asl-citizen", str(root), "--out", str(tmp_path / "ds"),
                 "--vocab", "APPLE,BOOK", "--link", "copy"]) == 0
    assert SignDataset.open(tmp_path / "ds").glosses() == ["APPLE", "BOOK"]
    assert main(["dataset", "nope", str(root), "--out", str(tmp_path / "x")]) == 1
    assert main(["dataset", "asl-citizen", str(root), "--out", str(tmp_path / "x"),
                 "--vocab", "bogus"]) == 1
    assert main(["dataset", "asl-citizen", str(root), "--out", str(tmp_path / "x"),
                 "--vocab", "QUUX,"]) == 1  # nothing left: a clear error, not an empty dataset
    assert not any(s.landmarks for s in SignDataset.open(tmp_path / "ds"))  # until extracted


# ---- issue 18: layouts real users have -----------------------------------------------------

def test_flat_folder_reads_the_gloss_from_file_names(tmp_path):
    root = tmp_path / "flat"
    for gloss in ("apple", "book"):
        for signer in ("p01", "p02", "p03"):
            tiny_video(root / f"{signer}_{gloss}_1.mp4")
    rep = convert("folder", root, tmp_path / "ds", AdapterConfig(vocabulary="all"))
    ds = SignDataset.open(tmp_path / "ds")
    assert ds.glosses() == ["APPLE", "BOOK"] and rep["samples"] == 6 and rep["signer_disjoint"]
    ds.check_signer_disjoint()


def test_wlasl_flat_instance_list_and_flat_video_folder(tmp_path):
    root = tmp_path / "w"
    entries = []
    for k, (gloss, signer) in enumerate([(g, s) for g in ("book", "cup") for s in (1, 2, 3, 4)]):
        vid = f"{k:05d}"
        tiny_video(root / f"{vid}.mp4", n=5)  # no videos/ sub-folder
        entries.append({"gloss": gloss, "video_id": vid, "signer_id": signer, "split": "train",
                        "frame_start": 1, "frame_end": -1})
    (root / "WLASL_v0.3.json").write_text(json.dumps(entries))
    rep = convert("wlasl", root, tmp_path / "ds")
    assert rep["samples"] == 8 and rep["missing_videos"] == 0 and rep["signer_disjoint"]
    ds = SignDataset.open(tmp_path / "ds")
    assert ds.glosses() == ["BOOK", "CUP"]
    for sp in ("train", "val", "test"):  # stratified: both glosses in every split
        assert {s.gloss for s in ds.split(sp)} == {"BOOK", "CUP"}


def test_gislr_with_another_csv_name(tmp_path):
    gislr(tmp_path / "g")
    (tmp_path / "g" / "train.csv").rename(tmp_path / "g" / "train_new_csv.csv")
    with pytest.raises(InputError, match=r"train.csv not found \(csv files there: "
                                         r"\['train_new_csv.csv'\]; pass --csv NAME\)"):
        convert("gislr", tmp_path / "g", tmp_path / "ds")
    rep = convert("gislr", tmp_path / "g", tmp_path / "ds",
                  AdapterConfig(vocabulary="all", csv="train_new_csv.csv"))
    assert rep["samples"] == 12 and rep["signer_disjoint"]


def _write_npy_corpus(root: Path, size: int, augmented: bool = False) -> None:
    rng = np.random.default_rng(0)
    base = np.zeros((21, 3))
    base[:, 0] = np.linspace(0.4, 0.5, 21)
    base[:, 1] = np.linspace(0.6, 0.4, 21)
    for gloss in ("hello", "thanks"):
        for s in range(4):
            for t in range(10):
                v = np.zeros(size)
                hand = base + rng.normal(0, 0.003, (21, 3))
                hand[0, 2] = 0.0
                v[-63:] = hand.reshape(-1)  # the right hand (last block); left absent
                if augmented and s == 3:  # the tutorials' jittered copies: not MediaPipe
                    v = v + rng.normal(0, 0.03, size)
                f = root / gloss / str(s) / f"{t}.npy"
                f.parent.mkdir(parents=True, exist_ok=True)
                np.save(f, v)
            np.save(root / gloss / str(s) / "10.npy", np.zeros(size))  # padding


@pytest.mark.parametrize("size", [1662, 170, 126])
def test_npy_per_frame_layout(tmp_path, size):
    _write_npy_corpus(tmp_path / "MP_Data", size, augmented=True)
    rep = convert("npy", tmp_path / "MP_Data", tmp_path / "ds", AdapterConfig(vocabulary="all"))
    assert rep["samples"] == 6 and rep["skipped_implausible"] == 2
    assert rep["signer_disjoint"] is False  # the layout has no signer ids
    ds = SignDataset.open(tmp_path / "ds")
    seq = ds.load(ds.samples[0])
    assert len(seq) == 10 and seq.present[:, 1].all() and not seq.present[:, 0].any()
    if size != 126:
        assert seq.pose is not None and seq.pose[:, 0, 3].max() == 0  # body points were zeros
    keep = convert("npy", tmp_path / "MP_Data", tmp_path / "ds2",
                   AdapterConfig(vocabulary="all", keep_implausible=True))
    assert keep["samples"] == 8


def test_npy_flat_one_hand_frames_and_mirroring(tmp_path):
    root = tmp_path / "raw"
    for gloss in ("A", "B"):
        for i in range(40):
            hand = np.zeros((21, 3))
            hand[:, 0] = np.linspace(0.2, 0.3, 21) + 0.001 * i
            hand[:, 1] = np.linspace(0.5, 0.4, 21)
            (root / gloss).mkdir(parents=True, exist_ok=True)
            np.save(root / gloss / f"frame_{i}.npy", hand.reshape(-1))
    rep = convert("npy", root, tmp_path / "ds",
                  AdapterConfig(vocabulary="alphabet", clip_frames=16))
    assert rep["samples"] == 4  # 40 frames -> 2 whole clips of 16 per letter
    ds = SignDataset.open(tmp_path / "ds")
    seq = ds.load(ds.samples[0])
    assert len(seq) == 16 and seq.present[:, 1].all()
    np.testing.assert_allclose(seq.landmarks[0, 1, 0, 0], 0.2, atol=1e-6)
    convert("npy", root, tmp_path / "m", AdapterConfig(vocabulary="alphabet", mirrored=True))
    ds = SignDataset.open(tmp_path / "m")
    seq = ds.load(ds.samples[0])
    # a selfie view of the right hand: still the right hand, x flipped back
    assert seq.present[:, 1].all() and not seq.present[:, 0].any()
    np.testing.assert_allclose(seq.landmarks[0, 1, 0, 0], 0.8, atol=1e-6)


def test_npy_take_files_read_as_their_per_frame_folders(tmp_path):
    """GLOSS/TAKE.npy holding a (frames, values) array is the same take as GLOSS/TAKE/N.npy;
    a flat folder may hold takes beside single frames, which are cut into clips."""
    rng = np.random.default_rng(3)
    takes = {f"seq_{i}": np.concatenate(  # a moving right hand, the other hand absent
        [np.zeros((12, 63)), (np.tile(np.linspace(0.3, 0.6, 63), (12, 1))
                              + rng.normal(0, 0.01, (12, 63)) + 0.01 * i)], axis=1)
        for i in range(3)}
    for gloss in ("BOOK", "PHONE"):
        for name, arr in takes.items():
            (tmp_path / "takes" / gloss).mkdir(parents=True, exist_ok=True)
            np.save(tmp_path / "takes" / gloss / f"{name}.npy", arr)
            for t, v in enumerate(arr):
                f = tmp_path / "frames" / gloss / name / f"{t}.npy"
                f.parent.mkdir(parents=True, exist_ok=True)
                np.save(f, v)
    cfg = AdapterConfig(vocabulary="commands")
    a = convert("npy", tmp_path / "takes", tmp_path / "a", cfg)
    b = convert("npy", tmp_path / "frames", tmp_path / "b", cfg)
    assert a["samples"] == b["samples"] == 6 and a["failed"] == 0
    da, db = SignDataset.open(tmp_path / "a"), SignDataset.open(tmp_path / "b")
    for sa, sb in zip(sorted(da.samples, key=lambda s: s.landmarks),
                      sorted(db.samples, key=lambda s: s.landmarks), strict=True):
        assert Path(sa.landmarks).stem == Path(sb.landmarks).stem and sa.gloss == sb.gloss
        qa, qb = da.load(sa), db.load(sb)
        np.testing.assert_array_equal(qa.landmarks, qb.landmarks)
        np.testing.assert_array_equal(qa.present, qb.present)
    # the same folder with 32 single frames beside its takes: 3 takes + 2 clips of 16
    for i in range(32):
        np.save(tmp_path / "takes" / "BOOK" / f"{i}.npy", takes["seq_0"][i % 12])
    c = convert("npy", tmp_path / "takes", tmp_path / "c", cfg)
    counts = Counter(smp.gloss for smp in SignDataset.open(tmp_path / "c").samples)
    assert c["samples"] == 8 and counts == {"BOOK": 5, "PHONE": 3}
    # the same takes saved as (frames, 42, 3) points read the same
    for gloss in ("BOOK", "PHONE"):
        for name, arr in takes.items():
            (tmp_path / "points" / gloss).mkdir(parents=True, exist_ok=True)
            np.save(tmp_path / "points" / gloss / f"{name}.npy", arr.reshape(len(arr), 42, 3))
    e = convert("npy", tmp_path / "points", tmp_path / "e", cfg)
    de = SignDataset.open(tmp_path / "e")
    assert e["samples"] == 6
    for se in de.samples:
        sa = next(x for x in da.samples if x.landmarks == se.landmarks)
        np.testing.assert_array_equal(de.load(se).landmarks, da.load(sa).landmarks)
    # a take's array among a take folder's per-frame files is named, not flattened
    np.save(tmp_path / "frames" / "BOOK" / "seq_0" / "99.npy", takes["seq_0"])
    d = convert("npy", tmp_path / "frames", tmp_path / "d", cfg)
    assert d["failed"] == 1 and "keep takes and single frames apart" in d["failures"][0]["reason"]


def _write_ranged_corpus(root: Path, takes: int) -> None:
    """The tutorial collectors' numbering: each signer's takes of a gloss from a start index."""
    rng = np.random.default_rng(1)
    for gloss in ("hello", "thanks"):
        for s in range(takes):
            for t in range(6):
                v = np.zeros(126)
                hand = np.zeros((21, 3))
                hand[:, 0] = np.linspace(0.4, 0.5, 21)
                hand[:, 1] = np.linspace(0.6, 0.4, 21)
                v[-63:] = (hand + rng.normal(0, 0.003, (21, 3))).reshape(-1)
                f = root / gloss / str(s) / f"{t}.npy"
                f.parent.mkdir(parents=True, exist_ok=True)
                np.save(f, v)


def test_npy_signer_ranges_make_signer_disjoint_splits(tmp_path):
    from signvla.data.adapters.common import parse_signer_ranges

    _write_ranged_corpus(tmp_path / "MP_Data", takes=14)  # 0..11 named, 12..13 unknown
    ranges = parse_signer_ranges("ann:0-3,bo:4-7,cy:8-11")
    rep = convert("npy", tmp_path / "MP_Data", tmp_path / "ds",
                  AdapterConfig(vocabulary="all", signer_ranges=ranges))
    assert rep["samples"] == 24 and rep["outside_signer_ranges"] == 4
    assert rep["signers"] == 3 and rep["signer_disjoint"] is True
    ds = SignDataset.open(tmp_path / "ds")
    by_signer: dict[str, set[str]] = {}
    for smp in ds.samples:
        by_signer.setdefault(smp.participant, set()).add(smp.split)
        number = int(Path(smp.landmarks).stem)
        assert smp.participant == ("ann" if number < 4 else "bo" if number < 8 else "cy")
    assert sorted(by_signer) == ["ann", "bo", "cy"]
    assert all(len(sp) == 1 for sp in by_signer.values())  # each signer in one split only
    assert {sp for sps in by_signer.values() for sp in sps} == {"train", "val", "test"}


@pytest.mark.parametrize("text, match", [
    ("ann:0-3,bo:2-7", "overlap"),
    ("ann:5-3", "FIRST <= LAST"),
    ("ann=0-3", "bad signer range 'ann=0-3'"),
    (",", "no signer ranges"),
])
def test_bad_signer_ranges_are_named(text, match):
    from signvla.data.adapters.common import parse_signer_ranges

    with pytest.raises(InputError, match=match):
        parse_signer_ranges(text)


def test_npy_bad_layout_is_named(tmp_path):
    f = tmp_path / "r" / "hello" / "0" / "0.npy"
    f.parent.mkdir(parents=True)
    np.save(f, np.ones(99))
    with pytest.raises(InputError, match=r"no clip could be read \(1 failed; the first: .*99 values"):
        convert("npy", tmp_path / "r", tmp_path / "ds", AdapterConfig(vocabulary="all"))
    from signvla.data.adapters.npy import read_npy_clip

    with pytest.raises(InputError, match=r"frame vectors of 99 values; expected one of 1662"):
        read_npy_clip([f])


def test_stratified_signer_splits_put_every_gloss_in_every_split():
    from signvla.data.dataset import Sample, assign_signer_splits, stratified_signer_splits

    # 12 signers; each signed only some glosses (as in real folders)
    samples = []
    glosses = ["A", "B", "C", "D", "E", "F"]
    for k in range(12):
        for g in glosses[k % 3::3] + glosses[(k + 1) % 6:(k + 1) % 6 + 1]:
            samples += [Sample(participant=f"s{k}", video="", gloss=g)] * 2
    table = stratified_signer_splits(samples, seed=0)
    for sp in ("train", "val", "test"):
        have = {s.gloss for s in samples if table[s.participant] == sp}
        assert have == set(glosses), (sp, have)
    # plain signer shuffling leaves holes on the same data for some seed
    holes = 0
    for seed in range(10):
        t = assign_signer_splits({s.participant for s in samples}, seed=seed)
        holes += sum(len(set(glosses) - {s.gloss for s in samples if t[s.participant] == sp})
                     for sp in ("train", "val", "test"))
    assert holes > 0


def test_folder_of_pose_files_evaluates_without_extraction(tmp_path, capsys):
    """``.pose`` recordings in GLOSS folders: a dataset whose Landmarks file column points at
    them, evaluated directly (issue 18: evaluate takes .pose)."""
    from signvla.cli import main
    from signvla.data.synth.generate import generate_landmark_sample
    from signvla.landmarks.pose_format import write_pose

    root = tmp_path / "poses"
    for gloss in ("YES", "NO"):
        for k, signer in enumerate(("p01", "p02", "p03")):
            (root / gloss).mkdir(parents=True, exist_ok=True)
            write_pose(generate_landmark_sample(gloss, 100 + k), root / gloss / f"{signer}_{k}.pose")
    rep = convert("folder", root, tmp_path / "ds", AdapterConfig(vocabulary="YES,NO"))
    ds = SignDataset.open(tmp_path / "ds")
    assert rep["samples"] == 6 and all(s.landmarks.endswith(".pose") and not s.video
                                       for s in ds.samples)
    assert main(["evaluate", "--data", str(tmp_path / "ds"), "--checkpoint", "commands",
                 "--split", "all", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["samples"] == 6 and out["top1"] >= 50 and out["ood"]["flagged_clips"] == 0


RAW_LAYOUTS = {  # kind -> files (relative paths) of a tiny corpus in that upstream layout
    "asl-citizen": ["splits/train.csv", "videos/1.mp4"],
    "wlasl": ["WLASL_v0.3.json", "videos/00001.mp4"],
    "gislr": ["train_new_csv.csv", "train_landmark_files/1/2.parquet"],
    "npy": ["MP_Data_yes/0/0.npy", "no/0/0.npy"],
    "folder": ["yes/take1.mp4", "no/take1.mp4"],
}


@pytest.mark.parametrize("kind", sorted(RAW_LAYOUTS))
def test_a_raw_corpus_given_as_a_data_set_names_the_convert_command(tmp_path, kind):
    from signvla.data.adapters import guess_kind

    root = tmp_path / "corpus"
    for rel in RAW_LAYOUTS[kind]:
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("path,participant_id,sequence_id,sign\n" if f.suffix == ".csv" else "x")
    assert guess_kind(root) == kind
    with pytest.raises(InputError) as e:
        SignDataset.open(root)
    assert f"convert it with 'signvla dataset {kind} {root} --out DIR'" in str(e.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert guess_kind(empty) is None and guess_kind(tmp_path / "absent") is None
    with pytest.raises(InputError, match=r"create one with 'signvla synth' or 'signvla dataset'"):
        SignDataset.open(empty)
    take = tmp_path / "take"  # one take's frames: recognize it
    take.mkdir()
    (take / "0.npy").write_text("x")
    with pytest.raises(InputError, match=rf"read it with 'signvla recognize {take}'"):
        SignDataset.open(take)


def test_every_adapter_has_a_layout_name():
    from signvla.data.adapters import ADAPTERS
    from signvla.data.layouts import LAYOUT_NAMES

    assert set(LAYOUT_NAMES) == set(ADAPTERS)


def test_folder_with_too_few_signers_links_nothing(tmp_path):
    """Refused (2 signers cannot make 3 signer-disjoint splits) before any clip is linked into
    --out; it used to leave videos/GLOSS/*.mp4 links behind, even inside an existing set."""
    for i in (1, 2):
        (tmp_path / "corp" / "APPLE").mkdir(parents=True, exist_ok=True)
        (tmp_path / "corp" / "APPLE" / f"p{i}_apple.mp4").write_bytes(b"x")
    with pytest.raises(InputError, match="only 2 signer"):
        convert("folder", tmp_path / "corp", tmp_path / "ds", AdapterConfig(vocabulary="all"))
    assert not (tmp_path / "ds" / "videos").exists()
