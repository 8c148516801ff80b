"""The README's main command, `signvla demo`, end to end on the embedded defaults: the rendered
SYNTHETIC signer (held-out signer 100) signs PICK BUTTER PUT IN BASKET YES, the real MediaPipe
and the live recognizer read the video, the instruction is confirmed and the shipped learned
policy (the local VLA, trained on expert demos in real LIBERO-Object) carries it out in real
LIBERO-Object from an init state its evaluation measured; and with --policy scripted --suite
object the privileged expert does the tomato-sauce task in the project's tabletop suite. Each
run writes the side-by-side video and the reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
pytest.importorskip("mediapipe", reason="the demo reads the video with MediaPipe (extra 'mediapipe')")
pytest.importorskip("robosuite", reason="the demo runs the robot in robosuite (extra 'sim')")

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.sim
@pytest.mark.parametrize("variant", ["default", "scripted"])
def test_demo_signs_a_command_and_the_robot_does_it(tmp_path, variant):
    out = tmp_path / "demo"
    extra = [] if variant == "default" else ["--policy", "scripted", "--suite", "object",
                                             "--command", "PICK TOMATO SAUCE PUT IN BASKET"]
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "demo", "--json", "--out", str(out),
                        *extra],
                       capture_output=True, text=True, timeout=1200,
                       env={"PYTHONPATH": str(REPO / "src"), "SIGNVLA_NO_PROGRESS": "1",
                            "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl", "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["synthetic_signer"] is True
    if variant == "default":  # the learned policy, in real LIBERO-Object where it was trained
        obj, glosses = "butter", ["PICK", "BUTTER", "PUT", "IN", "BASKET", "YES"]
        assert rep["suite"] == "libero_object" and rep["config"]["policy"] == "local"
        assert "learned local VLA" in rep["policy_description"], rep["policy_description"]
        assert "learned VLA" in rep["policy_label"] and "LIBERO-trained" in rep["policy_label"]
        assert "succeeded from on this task" in rep["init_state_why"]
        from signvla.policy.local_vla.embedded import embedded_path
        from signvla.policy.local_vla.modeling import read_meta

        won = read_meta(embedded_path())["shipped"]["measured"]["succeeded"][str(rep["task_id"])]
        assert rep["init_state"] == won[0]
    else:  # the scripted expert in the project's tabletop suite
        obj, glosses = "tomato sauce", ["PICK", "TOMATO", "SAUCE", "PUT", "IN", "BASKET", "YES"]
        assert rep["suite"] == "object", rep["suite"]
    assert rep["recognized_glosses"] == glosses, rep["commits"]
    assert rep["instruction"] == f"pick up the {obj} and place it in the basket"
    assert rep["instruction_correct"] and rep["success"], rep
    assert rep["policy_faults"] == []
    # The instruction runs from the control step its YES was committed on.
    assert rep["latency"]["confirm_to_action_steps"]["p95"] <= 1
    for name in ("demo.mp4", "signer.mp4", "report.json", "report.md", "frame_success.png"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "report.json").read_text())["success"] is True
    assert f"pick up the {obj}" in (out / "report.md").read_text()
    # The story at a readable pace: the start, the pending command, the first action and the
    # result held on screen for HOLD_RESULT_S after the success (not one 1/20 s frame).
    for name in ("start", "pending", "first_action", "success", "result_held"):
        assert (out / f"frame_{name}.png").stat().st_size > 0, name
    assert rep["video_frames"] >= rep["success_step"] + int(rep["video_hold_s"] * 20) - 1
    assert "steps count from the robot's first control step" in (out / "report.md").read_text()
    # Outputs are ordinary files (0666 less the umask: 0644 for the usual 022), not mkstemp's
    # 0600.
    mask = os.umask(0)
    os.umask(mask)
    for f in out.iterdir():
        assert f.stat().st_mode & 0o777 == 0o666 & ~mask, (f.name, oct(f.stat().st_mode))


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.sim
def test_run_carries_out_a_command_signed_in_a_variable_rate_video(tmp_path):
    """`signvla run --source VIDEO` (the lockstep driver on a recorded video), with a video as
    a phone records one in a dim room: 30 fps, then 15 fps from the second sign on, in one
    file. The frames are read from the file as the run goes (not all into memory first) and put
    on the model's grid by their timestamps; the command is confirmed and the scripted expert
    does it in the tabletop suite."""
    pytest.importorskip("av", reason="PyAV (the 'sim' extra) writes variable-rate video")
    from signvla.data.synth import generate_stream
    from videos import write_vfr_mp4

    st = generate_stream("PICK BUTTER PUT IN BASKET YES", signer=100, seed=0, render=True)
    cut = st.sign_segments()[1]["start"]
    keep = [i for i in range(len(st.frames)) if i < cut or (i - cut) % 2 == 0]
    vfr = write_vfr_mp4(tmp_path / "phone.mp4", st.frames[keep], [i / st.truth.fps for i in keep])
    out = tmp_path / "run" / "run.mp4"
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "run", "--json", "--source", str(vfr),
                        "--policy", "scripted", "--suite", "object", "--task", "6", "--headless",
                        "--out", str(out)],
                       capture_output=True, text=True, timeout=1200,
                       env={"PYTHONPATH": str(REPO / "src"), "SIGNVLA_NO_PROGRESS": "1",
                            "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl", "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["synthetic_signer"] is False and rep["signed"] is None
    assert rep["recognized_glosses"] == ["PICK", "BUTTER", "PUT", "IN", "BASKET", "YES"], rep["commits"]
    assert rep["instruction"] == "pick up the butter and place it in the basket"
    assert rep["instruction_correct"] and rep["success"], rep
    assert rep["frames"] >= len(st.frames) - 2  # grid steps: the 15 fps part filled in
    assert out.stat().st_size > 0


def test_demo_and_run_read_a_folder_at_the_rate_fps_gives(tmp_path):
    """--fps on demo/run reaches the source: an image folder of a 15 fps recording is read at
    15 fps (frames 1/15 s apart), not the folder default of 30."""
    import numpy as np

    from signvla.app.demo import DemoConfig, _frames_for

    cv2 = pytest.importorskip("cv2", reason="opencv (the 'vision' extra) writes the images")
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(4):
        cv2.imwrite(str(folder / f"f{i}.png"), np.full((24, 32, 3), 40 * i, np.uint8))
    for fps, want in ((None, 30.0), (15.0, 15.0)):
        src, rate, size, truth = _frames_for(DemoConfig(source=str(folder), fps=fps), tmp_path)
        assert rate == want and size == (32, 24) and truth is None
        assert [f.t for f in src] == pytest.approx([i / want for i in range(4)])
    with pytest.raises(ValueError, match="DemoConfig.fps must be in 1..240"):
        DemoConfig(source=str(folder), fps=0)


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.sim
def test_evaluate_e2e_resumes_a_finished_episode_and_reruns_a_changed_one(tmp_path):
    """One task of the tabletop suite signed by held-out SYNTHETIC signer 100, the scripted
    expert: the rerun keeps the finished episode (no second rendering), and a stored episode of
    other settings is not taken for this one."""
    from signvla.app.demo import DemoConfig
    from signvla.app.e2e import _finished

    out = tmp_path / "e2e"
    argv = [sys.executable, "-m", "signvla.cli", "evaluate-e2e", "--suite", "object", "--tasks",
            "6", "--episodes", "1", "--policy", "scripted", "--out", str(out), "--json"]
    env = {"PYTHONPATH": str(REPO / "src"), "SIGNVLA_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin",
           "MUJOCO_GL": "egl", "HOME": str(tmp_path)}
    first = subprocess.run(argv, capture_output=True, text=True, timeout=1200, env=env)
    assert first.returncode == 0, first.stderr[-3000:]
    a = json.loads(first.stdout)
    assert a["total"] == 1 and a["instruction_correct"] == 1 and a["success"] == 1
    again = subprocess.run(argv, capture_output=True, text=True, timeout=600, env=env)
    assert again.returncode == 0, again.stderr[-3000:]
    b = json.loads(again.stdout)
    assert "finished before: kept" in again.stderr and "rendering" not in again.stderr
    assert b["episodes"] == a["episodes"] and b["wall_s"] < a["wall_s"] / 5
    cfg = DemoConfig(command=" ".join(a["episodes"][0]["expected"][:-1]), suite="object",
                     task_id=6, policy="scripted", checkpoint="signs", signer=100, seed=0,
                     init_state=0, out=str(out / "task6" / "ep0"))
    assert _finished(cfg) is not None
    from dataclasses import replace

    assert _finished(replace(cfg, checkpoint="commands")) is None
