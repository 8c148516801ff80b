"""The README's main command, `signvla demo`, end to end on the embedded defaults: the rendered
SYNTHETIC signer (held-out signer 100) signs PICK BUTTER PUT IN BASKET YES, the real MediaPipe
and the live recognizer read the video, the instruction is confirmed and the scripted expert
carries it out in the object suite; the run writes the side-by-side video and the reports."""

from __future__ import annotations

import json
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
def test_demo_signs_a_command_and_the_robot_does_it(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "demo", "--json", "--out", str(out)],
                       capture_output=True, text=True, timeout=1200,
                       env={"PYTHONPATH": str(REPO / "src"), "SIGNVLA_NO_PROGRESS": "1",
                            "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl", "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["synthetic_signer"] is True
    assert rep["recognized_glosses"] == ["PICK", "BUTTER", "PUT", "IN", "BASKET", "YES"], rep["commits"]
    assert rep["instruction"] == "pick up the butter and place it in the basket"
    assert rep["instruction_correct"] and rep["success"], rep
    assert rep["policy_faults"] == []
    # The instruction runs from the control step its YES was committed on.
    assert rep["latency"]["confirm_to_action_steps"]["p95"] <= 1
    for name in ("demo.mp4", "signer.mp4", "report.json", "report.md", "frame_success.png"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "report.json").read_text())["success"] is True
    assert "pick up the butter" in (out / "report.md").read_text()
