"""The atomic-write helpers: the target is whole or untouched, temporaries never linger."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from signvla.files import atomic_path, atomic_write_bytes, atomic_write_json, atomic_write_text


def test_text_bytes_json_round_trip(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "hello\n")
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    atomic_write_json(tmp_path / "sub" / "c.json", {"x": np.float32(1.5), "p": tmp_path})
    assert (tmp_path / "a.txt").read_text() == "hello\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert json.loads((tmp_path / "sub" / "c.json").read_text()) == {"x": 1.5, "p": str(tmp_path)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin", "sub"]


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "keep.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_temporary_keeps_the_suffix_so_writers_pick_the_format(tmp_path):
    with atomic_path(tmp_path / "arrays.npz") as tmp:
        assert tmp.name.endswith(".npz") and tmp.parent == tmp_path
        np.savez(tmp, a=np.arange(3))
    assert (tmp_path / "arrays.npz").exists() and not (tmp_path / "arrays.npz.npz").exists()
    with np.load(tmp_path / "arrays.npz") as z:
        assert z["a"].tolist() == [0, 1, 2]


def test_written_files_get_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "m.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "m.txt").stat().st_mode) == 0o644


def test_demo_side_writers_make_files_others_can_read(tmp_path, capsys):
    """The demo's outputs are shared (copied to a web server, attached to reports): a landmark
    .npz, the extract summary.json, a probability stream, the signer and demo videos and a
    checkpoint must come out 0644 under umask 022 (mkstemp alone would leave them 0600)."""
    pytest.importorskip("cv2", reason="opencv (the 'vision' extra) is not installed")
    from signvla.app.video import VideoWriter
    from signvla.cli import main
    from signvla.data.synth.streams import write_mp4
    from signvla.landmarks.extractors import ExtractorConfig, extractor_name
    from signvla.landmarks.sequence import LandmarkSequence
    from signvla.stream.stabilizer import ProbabilityStream

    frames = np.zeros((3, 32, 32, 3), np.uint8)
    old = os.umask(0o022)
    try:
        # a finished clip: `signvla extract` skips it (no MediaPipe graph) and writes summary.json
        LandmarkSequence.empty(4, extractor=extractor_name(ExtractorConfig())).save(
            tmp_path / "lm" / "clip.npz")
        (tmp_path / "clip.mp4").write_bytes(b"")  # the input exists (extract refuses none at all)
        assert main(["extract", "--json", str(tmp_path / "clip.mp4"), "--out",
                     str(tmp_path / "lm")]) == 0
        assert json.loads(capsys.readouterr().out)["skipped"] == 1
        ProbabilityStream(np.full((2, 2), 0.5), np.arange(2.0), ("A", "B")).save(
            tmp_path / "probs.npz")
        write_mp4(frames, tmp_path / "signer.mp4", fps=15)
        writer = VideoWriter(tmp_path / "demo.mp4", fps=20)
        for f in frames:
            writer.write(f)
        writer.close()
    finally:
        os.umask(old)
    made = [tmp_path / "lm" / "clip.npz", tmp_path / "lm" / "summary.json",
            tmp_path / "probs.npz", tmp_path / "signer.mp4", tmp_path / "demo.mp4"]
    for p in made:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode & 0o044 == 0o044, f"{p.name} is {oct(mode)}, not readable by group/others"
    assert sorted(p.name for p in tmp_path.rglob("*") if p.name.startswith(".")) == []
