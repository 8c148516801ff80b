"""pose-format .pose interop: our reader/writer against the spec and the pose-format package."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest

from signvla.errors import InputError
from signvla.landmarks.pose_format import (
    PoseComponent,
    PoseFile,
    encode_pose,
    holistic_components,
    parse_pose,
    read_pose,
    sequence_to_pose,
    write_pose,
)
from signvla.landmarks.sequence import HAND_LANDMARK_NAMES, LandmarkSequence


def make_seq(t=6, seed=0, pose=True) -> LandmarkSequence:
    rng = np.random.default_rng(seed)
    lm = rng.random((t, 2, 21, 3)).astype(np.float32)
    lm[..., 2] -= 0.5
    lm[:, :, 0, 2] = 0.0  # MediaPipe's convention: z relative to the wrist (landmarks.convention)
    present = rng.random((t, 2)) > 0.3
    present[0] = [True, False]
    score = np.where(present, rng.uniform(0.5, 1.0, (t, 2)), 0.0)
    p = None
    if pose:
        p = np.concatenate([rng.random((t, 33, 3)), rng.uniform(0.2, 1, (t, 33, 1))], -1)
        p[1, :5, 3] = 0.0  # some body points missing
        p[1, :5, :3] = 0.0
    return LandmarkSequence(lm, present, score, None, 25.0, "clip.mp4", "test", (640, 480),
                            {}, p)


def test_round_trip_through_our_writer_and_reader(tmp_path):
    seq = make_seq()
    back = read_pose(write_pose(seq, tmp_path / "a.pose"))
    np.testing.assert_allclose(back.landmarks, seq.landmarks, atol=1e-6)
    np.testing.assert_array_equal(back.present, seq.present)
    np.testing.assert_allclose(back.score, seq.score, atol=1e-6)
    np.testing.assert_allclose(back.pose, seq.pose, atol=1e-6)
    assert back.fps == 25.0 and back.image_size == (640, 480)
    assert back.extractor == "pose-format-v0.2"


def test_header_and_body_bytes_follow_the_spec():
    seq = make_seq(t=2, pose=False)
    buf = encode_pose(sequence_to_pose(seq))
    version, w, h, d, ncomp = struct.unpack_from("<fHHHH", buf, 0)
    assert round(version, 3) == 0.2 and (w, h, d, ncomp) == (640, 480, 0, 5)
    off = 12
    (n,) = struct.unpack_from("<H", buf, off)
    assert buf[off + 2:off + 2 + n] == b"POSE_LANDMARKS"
    pf = parse_pose(buf)
    assert [c.name for c in pf.components] == ["POSE_LANDMARKS", "FACE_LANDMARKS",
                                               "LEFT_HAND_LANDMARKS", "RIGHT_HAND_LANDMARKS",
                                               "POSE_WORLD_LANDMARKS"]
    assert [len(c.points) for c in pf.components] == [33, 468, 21, 21, 33]
    assert all(c.format == "XYZC" for c in pf.components) and pf.dims == 3
    # body: fps f32, frames u32, people u16, then data and confidence, nothing else
    body = len(buf) - 4 - 4 - 2 - 2 * 576 * 3 * 4 - 2 * 576 * 4
    fps, frames, people = struct.unpack_from("<fIH", buf, body)
    assert (fps, frames, people) == (25.0, 2, 1)
    # pixels: x * width, y * height, z as is
    sl = pf.component_slice("LEFT_HAND_LANDMARKS")
    np.testing.assert_allclose(pf.data[0, 0, sl], seq.landmarks[0, 0] * [640, 480, 1], rtol=1e-6)


def _v01_bytes(pf: PoseFile) -> bytes:
    """The same content in the older v0.1 body layout (u16 fps, u16 frames, u16 people)."""
    v2 = encode_pose(pf)
    header_end = len(v2) - (10 + pf.data.nbytes + pf.confidence.nbytes)
    head = struct.pack("<f", 0.1) + v2[4:header_end]
    body = struct.pack("<HHH", int(pf.fps), 0, pf.data.shape[1])  # frames field unused in v0.1
    return head + body + pf.data.astype("<f4").tobytes() + pf.confidence.astype("<f4").tobytes()


def _v00_bytes(pf: PoseFile) -> bytes:
    """v0.0: per frame, per person, each component's points with the confidence interleaved."""
    v2 = encode_pose(pf)
    header_end = len(v2) - (10 + pf.data.nbytes + pf.confidence.nbytes)
    out = [struct.pack("<f", 0.0), v2[4:header_end], struct.pack("<HH", int(pf.fps), len(pf.data))]
    for f in range(len(pf.data)):
        out.append(struct.pack("<H", 1) + struct.pack("<h", 0))
        pts = np.concatenate([pf.data[f, 0], pf.confidence[f, 0, :, None]], axis=1)
        out.append(pts.astype("<f4").tobytes())
    return b"".join(out)


@pytest.mark.parametrize("make", [_v01_bytes, _v00_bytes], ids=["v0.1", "v0.0"])
def test_older_versions_are_read(make, tmp_path):
    seq = make_seq(t=4, pose=False)
    pf = sequence_to_pose(seq)
    p = tmp_path / "old.pose"
    p.write_bytes(make(pf))
    back = read_pose(p)
    np.testing.assert_allclose(back.landmarks, seq.landmarks, atol=1e-5)
    np.testing.assert_array_equal(back.present, seq.present)
    assert back.fps == 25.0


def test_bad_files_are_named(tmp_path):
    good = encode_pose(sequence_to_pose(make_seq(t=3)))
    (tmp_path / "cut.pose").write_bytes(good[:-100])
    with pytest.raises(InputError, match=r"cut.pose: truncated .pose file"):
        read_pose(tmp_path / "cut.pose")
    (tmp_path / "x.pose").write_bytes(struct.pack("<f", 7.5) + b"\0" * 20)
    with pytest.raises(InputError, match="unknown version"):
        read_pose(tmp_path / "x.pose")
    with pytest.raises(InputError, match="not found"):
        read_pose(tmp_path / "nope.pose")
    body = PoseComponent("BODY_25", [str(i) for i in range(25)], [], [], "XYC")
    pf = PoseFile(0.2, 100, 100, 0, [body], 30.0, np.zeros((2, 1, 25, 2), np.float32),
                  np.zeros((2, 1, 25), np.float32))
    (tmp_path / "openpose.pose").write_bytes(encode_pose(pf))
    with pytest.raises(InputError, match=r"no LEFT_HAND_LANDMARKS component \(found: BODY_25\)"):
        read_pose(tmp_path / "openpose.pose")


def test_unknown_image_size_uses_pose_formats_default(tmp_path):
    seq = LandmarkSequence(make_seq().landmarks, make_seq().present)
    back = read_pose(write_pose(seq, tmp_path / "u.pose"))
    assert back.image_size == (1000, 1000)
    np.testing.assert_allclose(back.landmarks, seq.landmarks, atol=1e-6)


# ---- against the pose-format package itself -------------------------------------------------

pose_format = pytest.importorskip("pose_format", reason="pose-format (dev extra) is not installed")


def test_pose_format_reads_what_we_write(tmp_path):
    from pose_format import Pose
    from pose_format.utils.generic import detect_known_pose_format

    seq = make_seq()
    path = write_pose(seq, tmp_path / "ours.pose")
    p = Pose.read(path.read_bytes())
    assert detect_known_pose_format(p) == "holistic"
    assert (p.header.dimensions.width, p.header.dimensions.height) == (640, 480)
    assert p.body.fps == 25.0 and p.body.data.shape == (6, 1, 576, 3)
    left = p.get_components(["LEFT_HAND_LANDMARKS"])
    assert list(left.header.components[0].points) == list(HAND_LANDMARK_NAMES)
    got = np.asarray(left.body.data.filled(0))[:, 0]
    m = seq.present[:, 0]
    np.testing.assert_allclose(got[m], seq.landmarks[m, 0] * [640, 480, 1], rtol=1e-6)
    assert left.body.data.mask[~m].all()  # absent hand = masked (confidence 0)


def test_we_read_what_pose_format_writes(tmp_path):
    """A file built with pose-format's own Holistic header and NumPyPoseBody, written by its
    writer: our reader gets the hands and the body back."""
    pytest.importorskip("mediapipe", reason="pose-format's holistic header needs mediapipe")
    from pose_format import Pose, PoseHeader
    from pose_format.numpy import NumPyPoseBody
    from pose_format.pose_header import PoseHeaderDimensions
    from pose_format.utils.holistic import holistic_components as pf_components

    t = 5
    rng = np.random.default_rng(1)
    data = rng.random((t, 1, 576, 3)).astype(np.float32) * [320, 240, 1]
    data[:, :, [33 + 468, 33 + 468 + 21], 2] = 0.0  # hand z relative to the wrist, as MediaPipe
    conf = np.ones((t, 1, 576), np.float32)
    conf[2, 0, 33 + 468:33 + 468 + 21] = 0  # left hand missing in frame 2
    header = PoseHeader(0.2, PoseHeaderDimensions(320, 240, 0), pf_components())
    pose = Pose(header, NumPyPoseBody(fps=30, data=data, confidence=conf))
    buf = io.BytesIO()
    pose.write(buf)
    (tmp_path / "theirs.pose").write_bytes(buf.getvalue())
    seq = read_pose(tmp_path / "theirs.pose")
    assert seq.present[:, 0].tolist() == [True, True, False, True, True]
    assert seq.present[:, 1].all() and seq.image_size == (320, 240) and seq.fps == 30.0
    left = data[:, 0, 33 + 468:33 + 468 + 21] / [320, 240, 1]
    np.testing.assert_allclose(seq.landmarks[[0, 1, 3, 4], 0], left[[0, 1, 3, 4]], atol=1e-5)
    np.testing.assert_allclose(seq.pose[..., :3], data[:, 0, :33] / [320, 240, 1], atol=1e-5)
    # and our component layout equals theirs, point for point
    ours = holistic_components()
    assert [(c.name, c.points, c.format) for c in ours] == \
        [(c.name, list(c.points), c.format) for c in header.components]


def test_pose_cli_converts_both_ways(tmp_path):
    from signvla.cli import main

    seq = make_seq()
    seq.save(tmp_path / "a.npz")
    assert main(["pose", str(tmp_path / "a.npz"), "--out", str(tmp_path / "p")]) == 0
    assert main(["pose", str(tmp_path / "p" / "a.pose"), "--out", str(tmp_path / "n")]) == 0
    back = LandmarkSequence.load(tmp_path / "n" / "a.npz")
    np.testing.assert_allclose(back.landmarks, seq.landmarks, atol=1e-6)
    (tmp_path / "bad.txt").write_text("x")
    assert main(["pose", str(tmp_path / "bad.txt"), "--out", str(tmp_path / "p")]) == 1
    # converting back into the folder of the original never replaces it
    original = (tmp_path / "a.npz").read_bytes()
    assert main(["pose", str(tmp_path / "a.npz"), "--out", str(tmp_path)]) == 0
    assert main(["pose", str(tmp_path / "a.pose"), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "a.npz").read_bytes() == original
