"""``signvla extract`` end to end with the real MediaPipe: resumable, parallel, bad clips named."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mediapipe", reason="mediapipe (the 'vision' extra) is not installed")
pytest.importorskip("cv2", reason="opencv (the 'vision' extra) is not installed")

from signvla.cli import main  # noqa: E402
from signvla.data.dataset import SignDataset  # noqa: E402
from signvla.landmarks.cli import SUMMARY_NAME, plan_inputs  # noqa: E402
from signvla.landmarks.drawn_hand import hand_clip  # noqa: E402
from signvla.landmarks.sequence import LandmarkSequence  # noqa: E402
from signvla.sources import write_video  # noqa: E402

pytestmark = pytest.mark.mediapipe
N = 6  # frames per clip: enough to track, small enough to be quick


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> Path:
    """one.mp4 (a drawn left hand), two.mp4 (both hands), blank.mp4 (no hand), a corrupt, an
    empty and an image-folder clip; all synthetic."""
    d = tmp_path_factory.mktemp("clips")
    small = (640, 480)  # smaller, MPEG-4 blur makes the flat drawn hand's handedness flicker
    write_video(d / "one.mp4", hand_clip(N, size=small), fps=15)
    write_video(d / "two.mp4", hand_clip(N, size=small, two_hands=True), fps=15)
    write_video(d / "blank.mp4", np.zeros((N, 240, 320, 3), np.uint8), fps=15)
    (d / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\xff" * 500)
    (d / "empty.mp4").write_bytes(b"")
    import cv2

    (d / "frames").mkdir()
    for i, f in enumerate(hand_clip(4, size=small)):
        cv2.imwrite(str(d / "frames" / f"{i:03d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return d


def _run(args: list[str], capsys) -> tuple[int, dict]:
    code = main(["extract", "--json", *args])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_extract_reports_bad_clips_and_finishes_the_rest(clips, tmp_path, capsys):
    ins = [str(clips / n) for n in ("one.mp4", "corrupt.mp4", "two.mp4", "empty.mp4",
                                    "missing.mp4", "blank.mp4", "frames")]
    code, res = _run([*ins, "--out", str(tmp_path)], capsys)
    assert code == 1 and res["ok"] is False
    assert (res["clips"], res["extracted"], res["failed"], res["skipped"]) == (7, 4, 3, 0)
    reasons = {Path(f["input"]).name: f["reason"] for f in res["failures"]}
    assert set(reasons) == {"corrupt.mp4", "empty.mp4", "missing.mp4"}
    assert "empty" in reasons["empty.mp4"] and "not found" in reasons["missing.mp4"]
    assert "corrupt.mp4" in reasons["corrupt.mp4"]
    assert res["frames"] == 3 * N + 4
    assert (res["hands0"], res["hands1"], res["hands2"]) == (N, N + 4, N)
    one = LandmarkSequence.load(tmp_path / "one.npz")
    assert one.present[:, 0].all() and not one.present[:, 1].any()
    assert one.fps == 15 and one.image_size == (640, 480) and one.source.endswith("one.mp4")
    two = LandmarkSequence.load(tmp_path / "two.npz")
    assert two.present.all()
    assert LandmarkSequence.load(tmp_path / "frames.npz").present[:, 0].all()
    summary = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert summary["failed"] == 3 and summary["extracted"] == 4
    assert not list(tmp_path.glob(".*.tmp"))  # nothing half-written left behind
    assert not list(tmp_path.glob(".*"))  # temporaries keep the target's suffix (signvla.files)


def test_rerun_skips_finished_clips_and_force_redoes(clips, tmp_path, capsys):
    ins = [str(clips / "one.mp4"), str(clips / "two.mp4")]
    code, first = _run([*ins, "--out", str(tmp_path)], capsys)
    assert code == 0 and first["extracted"] == 2
    stamp = (tmp_path / "one.npz").stat().st_mtime_ns
    code, again = _run([*ins, "--out", str(tmp_path)], capsys)
    assert code == 0 and (again["extracted"], again["skipped"]) == (0, 2)
    assert again["frames"] == 2 * N and again["hands2"] == N  # counts come from the files
    assert (tmp_path / "one.npz").stat().st_mtime_ns == stamp
    # other extractor settings are not "done": the file is redone
    code, other = _run([*ins, "--out", str(tmp_path), "--model-complexity", "0"], capsys)
    assert other["extracted"] == 2
    assert "c0" in LandmarkSequence.load(tmp_path / "one.npz").extractor
    # a damaged file is redone, a stray temp file is ignored
    (tmp_path / "two.npz").write_bytes(b"PK\x03\x04 broken")
    (tmp_path / ".one.npz.123.tmp").write_bytes(b"partial")
    code, fix = _run([*ins, "--out", str(tmp_path), "--model-complexity", "0"], capsys)
    assert (fix["extracted"], fix["skipped"]) == (1, 1)
    code, forced = _run([*ins, "--out", str(tmp_path), "--model-complexity", "0", "--force"],
                        capsys)
    assert forced["extracted"] == 2


@pytest.mark.slow
def test_two_workers_give_the_same_landmarks(clips, tmp_path, capsys):
    ins = [str(clips / n) for n in ("one.mp4", "two.mp4", "blank.mp4", "corrupt.mp4")]
    _, serial = _run([*ins, "--out", str(tmp_path / "w1")], capsys)
    code, par = _run([*ins, "--out", str(tmp_path / "w2"), "--workers", "2"], capsys)
    assert code == 1 and par["workers"] == 2 and par["failed"] == 1
    for k in ("clips", "extracted", "frames", "hands0", "hands1", "hands2"):
        assert par[k] == serial[k], k
    for name in ("one", "two", "blank"):
        a = LandmarkSequence.load(tmp_path / "w1" / f"{name}.npz")
        b = LandmarkSequence.load(tmp_path / "w2" / f"{name}.npz")
        np.testing.assert_array_equal(a.present, b.present)
        np.testing.assert_allclose(a.landmarks, b.landmarks, atol=1e-5)


def test_folder_of_videos_mirrors_its_layout(clips, tmp_path):
    tree = tmp_path / "tree"
    for g in ("APPLE", "CUP"):
        (tree / g).mkdir(parents=True)
        os.symlink(clips / "one.mp4", tree / g / "a.mp4")
    jobs = plan_inputs([str(tree), str(clips / "one.mp4"), str(clips / "one.mp4")], tmp_path / "o")
    outs = [Path(j.output).relative_to(tmp_path / "o").as_posix() for j in jobs]
    # a folder of videos keeps its sub-folders; a repeated name gets its parent folder prefixed
    assert outs == ["APPLE/a.npz", "CUP/a.npz", "one.npz", f"{clips.name}_one.npz"]


def test_webcam_recordings_get_a_new_file_each_run(tmp_path):
    (job,) = plan_inputs(["webcam:0"], tmp_path)
    name = Path(job.output).name
    assert job.input == "webcam:0" and name.startswith("webcam_0_") and name.endswith(".npz")


def test_extract_dataset_fills_the_landmarks_column(clips, tmp_path, capsys):
    ds = tmp_path / "ds"
    (ds / "videos").mkdir(parents=True)
    rows = []
    for i, (signer, name) in enumerate((("P1", "one.mp4"), ("P2", "two.mp4"), ("P3", "corrupt.mp4"))):
        os.symlink(clips / name, ds / "videos" / f"{i}_{name}")
        rows.append({"Participant ID": signer, "Video file": f"videos/{i}_{name}", "Gloss": "CUP",
                     "ASL-LEX Code": "", "split": ("train", "val", "test")[i],
                     "Landmarks file": ""})
    with open(ds / "splits.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    code, res = _run(["--dataset", str(ds)], capsys)
    assert code == 1 and res["failed"] == 1 and res["dataset_rows_updated"] == 2
    d = SignDataset.open(ds)
    assert [s.landmarks for s in d.samples] == ["landmarks/0_one.npz", "landmarks/1_two.npz", ""]
    seq = d.load(d.samples[0])
    assert seq.meta["gloss"] == "CUP" and seq.meta["participant"] == "P1"
    assert (ds / "landmarks" / SUMMARY_NAME).is_file()
    # the data set records what extraction could not read: evaluation leaves it out, saying so
    assert list(d.unreadable_videos()) == ["videos/2_corrupt.mp4"]
    assert main(["evaluate", "--data", str(ds), "--checkpoint", "commands", "--split", "all",
                 "--json", "-q"]) == 0
    cap = capsys.readouterr()
    ev = json.loads(cap.out)
    assert ev["samples"] == 2 and ev["unreadable_videos"] == ["videos/2_corrupt.mp4"]
    [line] = [ln for ln in cap.err.splitlines() if "left out" in ln]
    assert "1 of 3 clips" in line and "2_corrupt.mp4" in line
    # the video replaced by a readable one: extraction resumes, and the record goes
    (ds / "videos" / "2_corrupt.mp4").unlink()
    os.symlink(clips / "blank.mp4", ds / "videos" / "2_corrupt.mp4")
    code, res = _run(["--dataset", str(ds)], capsys)
    assert code == 0 and (res["skipped"], res["extracted"]) == (2, 1)
    assert SignDataset.open(ds).unreadable_videos() == {}
    assert not (ds / "unreadable_videos.json").exists()


def test_extract_dataset_of_a_synthetic_set_keeps_its_ground_truth(clips, tmp_path):
    """A `signvla synth --video` set's landmarks/ is the signer's ground truth: MediaPipe's
    readings go to mediapipe/ and the ground-truth files stay as they were."""
    from signvla.data.extract import plan_dataset

    ds = tmp_path / "syn"
    (ds / "videos").mkdir(parents=True)
    (ds / "landmarks").mkdir()
    os.symlink(clips / "one.mp4", ds / "videos" / "one.mp4")
    (ds / "landmarks" / "one.npz").write_bytes(b"ground truth")
    (ds / "synth.json").write_text("{}")
    with open(ds / "splits.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["Participant ID", "Video file", "Gloss", "ASL-LEX Code",
                                          "split", "Landmarks file"])
        w.writeheader()
        w.writerow({"Participant ID": "synth-s000", "Video file": "videos/one.mp4", "Gloss": "CUP",
                    "ASL-LEX Code": "", "split": "train", "Landmarks file": "landmarks/one.npz"})
    jobs, _, out = plan_dataset(ds, None)
    assert out == ds / "mediapipe" and jobs[0].output == str(ds / "mediapipe" / "one.npz")
    assert (ds / "landmarks" / "one.npz").read_bytes() == b"ground truth"


def test_usage_errors(tmp_path, capsys):
    assert main(["extract", "--json", "x.mp4"]) == 1  # no --out
    assert "--out DIR is required" in capsys.readouterr().err
    assert main(["extract", "x.mp4", "--out", str(tmp_path), "--workers", "0"]) == 1
    assert main(["extract", "x.mp4", "--out", str(tmp_path), "--holistic",
                 "--task-model", "m.task"]) == 1
    assert main(["extract", "x.mp4", "--out", str(tmp_path), "--task-model",
                 str(tmp_path / "m.task")]) == 1
    assert "task model not found" in capsys.readouterr().err
    assert main(["extract", "--dataset", str(tmp_path)]) == 1
    assert "not a SignVLA dataset" in capsys.readouterr().err


def test_cli_json_on_stdout_progress_on_stderr(clips, tmp_path):
    env = dict(os.environ, SIGNVLA_NO_PROGRESS="0")
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "extract", str(clips / "one.mp4"),
                        "--out", str(tmp_path), "--json"], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)  # exactly one JSON object
    assert res["extracted"] == 1 and res["hands1"] == N
    assert "extract" in r.stderr and "1 clips: 1 extracted" in r.stderr
    assert "W0000" not in r.stderr and "INFO: Created" not in r.stderr


def test_corpus_to_dataset_to_landmarks(clips, tmp_path, capsys):
    """A GLOSS/clip.mp4 corpus -> signvla dataset -> signvla extract --dataset -> loadable
    landmark files with the hands in them."""
    corpus = tmp_path / "corpus"
    for signer in ("s1", "s2", "s3"):
        (corpus / "CUP").mkdir(parents=True, exist_ok=True)
        os.symlink(clips / "one.mp4", corpus / "CUP" / f"{signer}_cup.mp4")
    assert main(["dataset", "folder", str(corpus), "--out", str(tmp_path / "ds")]) == 0
    code, res = _run(["--dataset", str(tmp_path / "ds")], capsys)
    assert code == 0 and res["extracted"] == 3 and res["dataset_rows_updated"] == 3
    ds = SignDataset.open(tmp_path / "ds")
    ds.check_signer_disjoint()
    for s in ds.samples:
        seq = ds.load(s)
        assert seq.present[:, 0].all() and seq.meta["gloss"] == "CUP"


def test_holistic_extract_then_pose_export(tmp_path, capsys):
    """--holistic on a real photo (matplotlib's sample portrait, as a 2-frame image folder):
    the body pose is stored, and survives the export to a pose-format .pose file."""
    import cv2
    import matplotlib

    photo = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    if not photo.is_file():
        pytest.skip(f"matplotlib's sample photo is missing: {photo}")
    (tmp_path / "portrait").mkdir()
    img = cv2.imread(str(photo))
    for i in range(2):
        cv2.imwrite(str(tmp_path / "portrait" / f"{i}.png"), img)
    code, res = _run([str(tmp_path / "portrait"), "--out", str(tmp_path / "o"), "--holistic",
                      "--static-image-mode"], capsys)
    assert code == 0 and res["extractor"].startswith("mediapipe-holistic")
    seq = LandmarkSequence.load(tmp_path / "o" / "portrait.npz")
    assert seq.pose is not None and (seq.pose[:, 11:13, 3] > 0.5).all()  # both shoulders seen
    assert main(["pose", str(tmp_path / "o" / "portrait.npz"), "--out", str(tmp_path / "p")]) == 0
    pf = pytest.importorskip("pose_format", reason="pose-format (dev extra) is not installed")
    pose = pf.Pose.read((tmp_path / "p" / "portrait.pose").read_bytes())
    body = pose.get_components(["POSE_LANDMARKS"])
    assert not body.body.data.mask[:, 0, 11:13].any()
    w, h = seq.image_size
    np.testing.assert_allclose(np.asarray(body.body.data[:, 0, 11, :2]),
                               seq.pose[:, 11, :2] * [w, h], rtol=1e-5)


def test_partly_decodable_video_is_flagged_and_decoder_noise_stays_off(tmp_path):
    """A damaged MP4 (part of its data zeroed): the decodable frames are extracted, the summary
    names the file with both frame counts, and FFmpeg's decoder errors do not reach stderr."""
    frames = (np.random.default_rng(0).random((60, 120, 160, 3)) * 255).astype(np.uint8)
    write_video(tmp_path / "whole.mp4", frames, fps=30)
    b = bytearray((tmp_path / "whole.mp4").read_bytes())
    n = len(b)
    b[n // 2:n * 3 // 4] = bytes(n * 3 // 4 - n // 2)
    (tmp_path / "damaged.mp4").write_bytes(bytes(b))
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"}
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "extract", str(tmp_path / "damaged.mp4"),
                        "--out", str(tmp_path / "out"), "--json"], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    (p,) = res["partial"]
    assert p["input"].endswith("damaged.mp4") and p["expected_frames"] == 60
    assert 0 < p["frames"] < 50
    assert f"only {p['frames']} of its 60 frames could be decoded" in r.stderr
    assert "[mpeg4 @" not in r.stderr and "header damaged" not in r.stderr
    seq = LandmarkSequence.load(tmp_path / "out" / "damaged.npz")
    assert len(seq) == p["frames"] and seq.meta["partial_decode"]["expected_frames"] == 60
    # recognize reads the same file and says so too (it used to read half of it silently)
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "recognize", str(tmp_path / "damaged.mp4"),
                        "--json"], capture_output=True, text=True, env=env, timeout=300)
    assert "Traceback" not in r.stderr  # random pixels hold no hand: a clean "no hand" error
    assert f"only {p['frames']} of its 60 frames could be decoded" in r.stderr
