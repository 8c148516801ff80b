"""The command line: help lists every command, light imports, doctor's real checks and --json."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from signvla.cli import COMMANDS, main


def _signvla(*args: str, env: dict | None = None, timeout: int = 120):
    return subprocess.run([sys.executable, "-m", "signvla.cli", *args], capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=timeout)


def test_help_lists_every_command():
    r = _signvla("--help")
    assert r.returncode == 0
    for name, (_, summary) in COMMANDS.items():
        assert name in r.stdout and summary[:30] in r.stdout
    for name in ("doctor", "extract", "pose", "dataset"):
        assert name in r.stdout


@pytest.mark.parametrize("cmd,needles", [
    ("extract", ["--out", "--workers", "--holistic", "--task-model", "--mirrored", "--dataset"]),
    ("pose", ["--out", "--width"]),
    ("dataset", ["asl-citizen", "wlasl", "gislr", "folder", "--vocab", "--splits"]),
    ("doctor", ["--only", "--json"]),
])
def test_my_commands_help_without_heavy_imports(cmd, needles):
    code = (f"import sys; from signvla.cli import main\n"
            f"try:\n    main([{cmd!r}, '--help'])\nexcept SystemExit:\n    pass\n"
            f"heavy = [m for m in ('mediapipe', 'cv2', 'torch', 'mujoco', 'pyarrow') if m in sys.modules]\n"
            f"print('HEAVY', heavy)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout
    for n in needles:
        assert n in r.stdout, n


def test_unknown_command_lists_choices():
    r = _signvla("extrakt")
    assert r.returncode == 2 and "choose one of" in r.stderr and "extract" in r.stderr


def test_doctor_json_core_checks_really_run():
    r = _signvla("doctor", "--json", "--only", "python", "numpy", "opencv", "mediapipe")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    names = [c["name"] for c in res["checks"]]
    assert names == ["python", "numpy", "opencv", "mediapipe", "mediapipe hand model"]
    assert res["ok"] and all(c["ok"] for c in res["checks"])
    model = res["checks"][-1]["detail"]
    assert "blank frame -> 0 hands" in model and "found in slot 0 (left)" in model
    assert "mp4 write+read works" in res["checks"][2]["detail"]
    assert "W0000" not in r.stderr and "INFO: Created" not in r.stderr


@pytest.mark.sim
def test_doctor_reports_a_broken_render_backend_with_a_fix():
    r = _signvla("doctor", "--json", "--only", "mujoco", env={"MUJOCO_GL": "no-such-backend"})
    res = json.loads(r.stdout)
    render = next(c for c in res["checks"] if c["name"] == "mujoco rendering")
    assert not render["ok"] and "MUJOCO_GL=no-such-backend" in render["detail"]
    assert "MUJOCO_GL=egl" in render["fix"]
    assert r.returncode == 0 and res["ok"]  # optional: reported, not fatal
    ok = _signvla("doctor", "--json", "--only", "mujoco", env={"MUJOCO_GL": "egl"})
    render = next(c for c in json.loads(ok.stdout)["checks"] if c["name"] == "mujoco rendering")
    if not render["ok"]:
        pytest.skip(f"EGL rendering unavailable on this machine: {render['detail']}")
    assert "rendered a 16x16 frame" in render["detail"]


def test_doctor_bad_check_name(capsys):
    assert main(["doctor", "--only", "coffee"]) == 1
    assert "unknown check(s) ['coffee']" in capsys.readouterr().err


def test_errors_print_without_traceback_and_json_says_why(tmp_path):
    r = _signvla("dataset", "wlasl", str(tmp_path), "--out", str(tmp_path / "o"), "--json")
    assert r.returncode == 1
    assert "Traceback" not in r.stderr and "WLASL_v0.3.json not found" in r.stderr
    assert json.loads(r.stdout) == {"ok": False, "error": json.loads(r.stdout)["error"]}


def test_every_public_error_class_is_a_signvla_error():
    """Errors the user can act on share one base, so the CLI prints each as one clean line."""
    import ast
    import importlib
    from pathlib import Path

    from signvla.errors import SignVLAError

    root = Path(importlib.import_module("signvla").__file__).parent
    found = {}
    for f in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if (isinstance(node, ast.ClassDef) and not node.name.startswith("_")
                    and node.name.endswith(("Error", "Exception"))):
                mod = ".".join(f.relative_to(root.parent).with_suffix("").parts)
                found[f"{mod}.{node.name}"] = getattr(importlib.import_module(mod), node.name)
    for must in ("signvla.policy.base.PolicyError", "signvla.policy.remote.RemoteServerError",
                 "signvla.policy.codec_errors.CodecError", "signvla.language.llm.LLMError"):
        assert must in found
    outside = [name for name, cls in found.items() if not issubclass(cls, SignVLAError)]
    assert outside == []
    from signvla.policy.base import PolicyError

    assert issubclass(PolicyError, RuntimeError)  # what callers caught before
    defined = [n for n in found if n.endswith(".RemoteServerError")]
    assert defined == ["signvla.policy.remote.RemoteServerError"]  # one class, every protocol


def test_a_policy_error_with_a_server_traceback_prints_one_error_line(monkeypatch, capsys):
    """A RemoteServerError carries the server's traceback after its first line: the CLI's error
    line is that first line, the traceback goes below it (indented) and into the JSON."""
    import types

    from signvla.policy.remote import RemoteServerError

    def cmd_boom(args):
        raise RemoteServerError("openpi://127.0.0.1:9: server error: KeyError: 'state'\n"
                                "--- server traceback ---\nTraceback (most recent call last):\n"
                                "KeyError: 'state'")

    mod = types.ModuleType("signvla_test_boom")
    mod.add_boom_args, mod.cmd_boom = (lambda p: None), cmd_boom
    monkeypatch.setitem(sys.modules, "signvla_test_boom", mod)
    monkeypatch.setitem(COMMANDS, "boom", ("signvla_test_boom", "raises a policy error"))
    assert main(["boom", "--json"]) == 1
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert lines[0] == "signvla boom: error: openpi://127.0.0.1:9: server error: KeyError: 'state'"
    assert all(line.startswith("    ") for line in lines[1:]) and len(lines) == 4
    res = json.loads(cap.out)
    assert res["ok"] is False and res["error"].endswith("KeyError: 'state'")
    assert "--- server traceback ---" in res["error"]
