"""One rule for every user mistake, kept by one table: the mistake is caught before work
starts, the user reads one line that names the bad value (and the choices), the exit code is
not zero, and with ``--json`` stdout holds one JSON object with ``"ok": false``; never a
traceback. Plus docs/cli.md, generated from the parsers, is current.

Most rows run the real CLI in-process (``signvla.cli.main``: fast); the rows whose exit path
matters (a server that cannot bind, a policy server that is not there) run it as a subprocess.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from signvla.cli import flag_table, main

ROOT = Path(__file__).resolve().parents[1]
POLICIES = "scripted, echo"

# (id, argv, words the one line must contain)
MISTAKES = [
    ("unknown-command", ["demoo"], ["'demoo'", "demo", "serve"]),
    ("argparse-choice", ["serve-policy", "--protocol", "bogus", "--policy", "scripted"],
     ["'bogus'", "gr00t", "openpi"]),
    ("argparse-missing", ["train"], ["--data", "required"]),
    ("demo-policy", ["demo", "--policy", "nonsense"], ["'nonsense'", POLICIES]),
    ("demo-suite", ["demo", "--suite", "nonsense"], ["suite 'nonsense'", "object, goal"]),
    ("demo-checkpoint", ["demo", "--checkpoint", "nonsense"], ["nonsense", "signs"]),
    ("demo-task", ["demo", "--task", "99"], ["task 99", "0..9"]),
    ("demo-command", ["demo", "--command", "PICK KETCHUP"], ["KETCHUP", "K E T C H U P"]),
    ("demo-source", ["demo", "--source", "/nonexistent.mp4"], ["/nonexistent.mp4", "synthetic"]),
    ("demo-out-file", ["demo", "--out", "/tmp/signvla-demo.mp4"], ["--out is a folder", "demo.mp4"]),
    ("demo-local-suite", ["demo", "--policy", "local", "--suite", "object"],
     ["policy 'local'", "libero_object suite only", "'object'", "--suite libero_object"]),
    ("eval-local-suite", ["sim", "eval", "--policy", "local", "--suite", "goal"],
     ["policy 'local'", "libero_object suite only", "'goal'"]),
    ("serve-local-suite", ["serve", "--policy", "local", "--suite", "libero_goal"],
     ["policy 'local'", "'libero_goal'"]),
    ("run-policy", ["run", "--policy", "nonsense", "--source", "/nonexistent.mp4"],
     ["'nonsense'", POLICIES]),
    ("run-task", ["run", "--task", "99"], ["task 99", "0..9"]),
    ("run-out-folder", ["run", "--out", "/tmp"], ["--out is a file", "'/tmp'"]),
    ("run-source", ["run", "--source", "/nonexistent.mp4"], ["/nonexistent.mp4", "webcam:N"]),
    ("stream-checkpoint", ["stream", "--checkpoint", "nonsense"], ["nonsense", "signs"]),
    ("stream-scene", ["stream", "--scene", "nonsense"], ["scene 'nonsense'", "object"]),
    ("stream-preset", ["stream", "--preset", "nonsense"], ["'nonsense'", "live", "paper"]),
    ("stream-source", ["stream", "--source", "/nonexistent.mp4"], ["/nonexistent.mp4"]),
    ("stream-fps", ["stream", "--fps", "0"], ["--fps 0", "1..240"]),
    ("stream-fps-webcam", ["stream", "--source", "webcam:0", "--fps", "15"],
     ["--fps is for files", "webcam:0"]),
    ("demo-fps-synthetic", ["demo", "--fps", "15"], ["--fps is for a video", "synthetic"]),
    ("run-fps-webcam", ["run", "--fps", "15"], ["--fps is for files", "webcam:0"]),
    ("run-fps", ["run", "--fps", "500", "--source", "/nonexistent.mp4"], ["--fps 500", "1..240"]),
    ("recognize-checkpoint", ["recognize", "/nonexistent.mp4", "--checkpoint", "nonsense"],
     ["nonsense", "signs"]),
    ("recognize-clip", ["recognize", "/nonexistent.mp4"], ["/nonexistent.mp4"]),
    ("evaluate-checkpoint", ["evaluate", "--data", "/nonexistent", "--checkpoint", "nonsense"],
     ["nonsense", "signs"]),
    ("train-data", ["train", "--data", "/nonexistent", "--out", "/tmp/signvla-x.pt"],
     ["no such folder", "/nonexistent"]),
    ("dataset-signer-ranges", ["dataset", "npy", "/tmp", "--out", "/tmp/signvla-x",
                               "--signer-ranges", "ann:0-9,bo:5-12"],
     ["ann:0-9", "bo:5-12", "overlap"]),
    ("dataset-signer-ranges-kind", ["dataset", "gislr", "/tmp", "--out", "/tmp/signvla-x",
                                    "--signer-ranges", "ann:0-9"],
     ["--signer-ranges", "npy", "'gislr'"]),
    ("extract-input", ["extract", "/nonexistent.mp4", "--out", "/tmp/signvla-extract"],
     ["input not found", "/nonexistent.mp4"]),
    ("translate-word", ["translate", "PICK", "KETCHUP", "PUT", "IN", "BASKET"],
     ["KETCHUP", "fingerspell", "K E T C H U P"]),
    ("translate-scene", ["translate", "PICK", "--scene", "nonsense"], ["'nonsense'", "object"]),
    ("sim-eval-tasks", ["sim", "eval", "--tasks", "99"], ["task 99", "0..9"]),
    ("sim-eval-tasks-syntax", ["sim", "eval", "--tasks", "one"], ["'one'", "0,2,5-7"]),
    ("sim-eval-suite", ["sim", "eval", "--suite", "nonsense"], ["'nonsense'", "libero_object"]),
    ("sim-eval-policy", ["sim", "eval", "--policy", "nonsense"], ["'nonsense'", POLICIES]),
    ("sim-collect-tasks", ["sim", "collect", "--tasks", "99", "--out", "/tmp/signvla-c"],
     ["task 99", "0..9"]),
    ("sim-render-task", ["sim", "render", "--task", "99"], ["task 99", "0..9"]),
    ("sim-render-suite", ["sim", "render", "--suite", "nonsense"], ["'nonsense'", "object"]),
    ("sim-render-out", ["sim", "render", "--out", "/tmp/x.jpg"], ["--out is a file", ".png"]),
    ("sim-list-suite", ["sim", "list", "--suite", "nonsense"], ["'nonsense'", "libero_10"]),
    ("sim-init-states-where", ["sim", "init-states"], ["--dir", "--in-package"]),
    ("sim-subcommand", ["sim", "evaluate"], ["'evaluate'", "eval"]),
    ("serve-policy-name", ["serve", "--policy", "nonsense"], ["'nonsense'", POLICIES]),
    ("serve-task", ["serve", "--task", "99"], ["task 99", "0..9"]),
    ("serve-suite", ["serve", "--suite", "nonsense"], ["'nonsense'", "object"]),
    ("serve-checkpoint", ["serve", "--checkpoint", "nonsense"], ["nonsense", "signs"]),
    ("serve-preset", ["serve", "--preset", "nonsense"], ["'nonsense'", "live"]),
    ("serve-policy-policy", ["serve-policy", "--protocol", "openpi", "--policy", "nonsense"],
     ["'nonsense'", POLICIES]),
    ("e2e-suite", ["evaluate-e2e", "--suite", "nonsense"], ["'nonsense'", "object"]),
    ("e2e-tasks", ["evaluate-e2e", "--tasks", "99"], ["task 99", "0..9"]),
    ("e2e-policy", ["evaluate-e2e", "--policy", "nonsense"], ["'nonsense'", POLICIES]),
    # every output flag is checked before the work (signvla.cli.check_outputs), not at its end
    ("train-out-folder", ["train", "--data", "/nonexistent", "--out", "/tmp"],
     ["--out is a file", "'/tmp'"]),
    ("train-out-unwritable", ["train", "--data", "/nonexistent", "--out", "/proc/signvla-x.pt"],
     ["--out '/proc/signvla-x.pt' cannot be written"]),
    ("evaluate-report-file", ["evaluate", "--data", "/nonexistent", "--checkpoint", "signs",
                              "--report", str(ROOT / "README.md")],
     ["--report is a folder", "README.md"]),
    ("collect-out-below-file", ["sim", "collect", "--out", str(ROOT / "README.md" / "demos")],
     ["--out", "cannot be created", "README.md", "is a file"]),
    ("stream-record-probs-folder", ["stream", "--record-probs", "/tmp"],
     ["--record-probs is a file", "'/tmp'"]),
    ("train-policy-out-file", ["train-policy", "--data", "/tmp", "--out", str(ROOT / "README.md")],
     ["--out is a folder", "README.md"]),
    # no flag means NaN or infinity; a config's own check names the field and the value
    ("float-nan", ["stream", "--threshold", "nan"], ["--threshold", "finite", "'nan'"]),
    ("float-inf", ["serve-policy", "--protocol", "openpi", "--policy", "echo",
                   "--max-message-mb", "inf"], ["--max-message-mb", "finite", "'inf'"]),
    ("stream-threshold", ["stream", "--threshold", "2"], ["--threshold", "[0, 1]", "2.0"]),
    ("stream-stride", ["stream", "--stride", "0"], ["--stride", ">= 1", "'0'"]),
    ("stream-top", ["stream", "--top", "0"], ["--top", ">= 1", "'0'"]),
    ("run-max-seconds", ["run", "--max-seconds", "-1"], ["--max-seconds", "> 0", "'-1'"]),
    ("synth-signers", ["synth", "--out", "/tmp/signvla-x", "--signers", "0"], ["--signers", "'0'"]),
    ("synth-check-stride", ["synth", "--out", "/tmp/signvla-x", "--check-stride", "2"],
     ["--check-stride", "--check-render"]),
    ("synth-signer", ["synth", "--out", "/tmp/signvla-x", "--signer", "3"], ["--signer", "--stream"]),
    ("recognize-extractor-landmarks", ["recognize", "/tmp/clip.npz", "--extractor", "holistic"],
     ["--extractor", "videos"]),
    ("recognize-hand-npz", ["recognize", "/tmp/clip.npz", "--hand", "left"], ["--hand", ".npy"]),
    ("dataset-fractions-nan", ["dataset", "folder", "/tmp", "--out", "/tmp/signvla-x",
                               "--fractions", "nan,0.5,0.5"], ["--fractions", "nan,0.5,0.5"]),
    ("config-image-size", ["sim", "eval", "--image-size", "0"], ["--image-size must be in 16..1024", "0"]),
    ("config-view-size", ["demo", "--policy", "scripted", "--view-size", "0"],
     ["--view-size must be in 64..1024", "0"]),
    ("demo-max-steps", ["demo", "--policy", "scripted", "--max-steps", "0"], ["--max-steps must be >= 1", "0"]),
    # an option of one mode given in another would be ignored: it is refused instead
    ("dataset-csv-kind", ["dataset", "folder", "/tmp", "--out", "/tmp/signvla-x", "--csv", "a.csv"],
     ["--csv", "gislr", "'folder'"]),
    ("dataset-hand-kind", ["dataset", "gislr", "/tmp", "--out", "/tmp/signvla-x", "--hand", "left"],
     ["--hand", "npy", "'gislr'"]),
    ("translate-llm-timeout", ["translate", "PICK", "--llm-timeout", "5"], ["--llm-timeout", "--llm"]),
    ("collect-beta", ["sim", "collect", "--out", "/tmp/signvla-c", "--beta", "0.5"],
     ["--beta", "--learner"]),
    ("serve-policy-wire", ["serve-policy", "--protocol", "openpi", "--policy", "echo",
                           "--gr00t-wire", "msgpack-numpy"], ["--gr00t-wire", "gr00t", "'openpi'"]),
    ("extract-max-frames-file", ["extract", str(ROOT / "README.md"), "--out", "/tmp/signvla-e",
                                 "--max-frames", "5"], ["--max-frames", "webcam"]),
    ("recipe-init", ["recipe", "signs", "--smoke", "--init", "/nonexistent.pt"],
     ["/nonexistent.pt"]),
]


def _check(code: int, out: str, err: str, words: list[str], json_mode: bool) -> None:
    assert code != 0, (out, err)
    assert "Traceback" not in err and "Traceback" not in out, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, lines  # one line, nothing before it (no bar, no "loading ...")
    assert "error" in lines[0] or "rejected" in lines[0], lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    if json_mode:
        objs = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
        assert len(objs) == 1 and objs[0]["ok"] is False, out
    else:
        assert not out.strip(), out


@pytest.mark.parametrize("json_mode", [True, False], ids=["json", "text"])
@pytest.mark.parametrize("argv,words", [m[1:] for m in MISTAKES], ids=[m[0] for m in MISTAKES])
def test_a_mistake_is_one_line_and_a_nonzero_exit(argv, words, json_mode, capsys, monkeypatch):
    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    monkeypatch.delenv("SIGNVLA_WEB_TOKEN", raising=False)
    code = main([*argv, *(["--json"] if json_mode else [])])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, words, json_mode)


def _run(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "SIGNVLA_NO_PROGRESS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-m", "signvla.cli", *argv], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=ROOT)


@pytest.mark.network
@pytest.mark.parametrize("protocol", ["gr00t", "openpi", "openvla"])
def test_serve_policy_on_a_busy_port_says_so(protocol):
    pytest.importorskip("zmq" if protocol == "gr00t" else "websockets")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        r = _run("serve-policy", "--protocol", protocol, "--policy", "echo", "--port", str(port),
                 "--json", timeout=120)
    _check(r.returncode, r.stdout, r.stderr, [f"127.0.0.1:{port}", "cannot bind"], True)


def _dead_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: nothing listens there


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.network
@pytest.mark.parametrize("scheme,why", [("openpi", "Connection refused"),
                                        ("openvla", "Connection refused"),
                                        ("gr00t", "no reply")])
def test_an_evaluation_that_never_reached_its_policy_fails(scheme, why, tmp_path):
    """Every episode failed at the policy: exit 1 and the reason, not "0/3, 0.0%" and exit 0;
    and only the first episode runs (the rest would fail the same way)."""
    pytest.importorskip("robosuite", reason="the tabletop suites need robosuite (extra 'sim')")
    url = f"{scheme}://127.0.0.1:{_dead_port()}"
    r = _run("sim", "eval", "--policy", url, "--tasks", "0", "--episodes", "3", "--out",
             str(tmp_path), "--json")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    last = [ln for ln in r.stderr.splitlines() if ln.strip()][-1]
    assert "error" in last and url in last and why in last, last
    obj = json.loads(r.stdout)
    assert obj["ok"] is False and why in obj["error"]
    rows = (tmp_path / "episodes.jsonl").read_text().splitlines() if scheme != "gr00t" else []
    assert len(rows) <= 1


def test_docs_cli_md_is_generated_from_the_parsers():
    """docs/cli.md is the parsers' own table; regenerate with
    ``python -m signvla.cli --flag-table > docs/cli.md``."""
    doc = (ROOT / "docs" / "cli.md").read_text()
    assert doc == flag_table(), "docs/cli.md is stale: python -m signvla.cli --flag-table > docs/cli.md"


def test_flags_agree_across_commands():
    """One default recognizer, one token flag (the old name kept), the shared --tasks parser,
    and help that lists the names instead of pointing at code."""
    table = flag_table()
    rows = [ln.split(" | ") for ln in table.splitlines() if ln.startswith("| ") and "`" in ln]
    ckpt = {r[0].strip("| "): r[2] for r in rows if "`--checkpoint`" in r[1]}
    assert {c for c, d in ckpt.items() if d != "`signs`"} == {"evaluate"}  # evaluate: required
    assert "alphabet" in next(r[3] for r in rows if r[0] == "| evaluate" and "--checkpoint" in r[1])
    assert "signs" in next(r[3] for r in rows if r[0] == "| evaluate" and "--checkpoint" in r[1])
    assert any("`--token`, `--api-token`" in r[1] for r in rows if r[0] == "| serve-policy")
    assert any("`--token`" in r[1] for r in rows if r[0] == "| serve")
    tasks_help = {r[0]: r[3] for r in rows if "`--tasks`" in r[1]}
    assert len(tasks_help) == 3 and all("0,2,5-7" in h for h in tasks_help.values()), tasks_help
    policy_help = [r[3] for r in rows if "`--policy`" in r[1] and r[0] != "| serve-policy"]
    assert policy_help and all("scripted, echo" in h and "signvla." not in h for h in policy_help)
    from signvla.sim.cli import csv_ints

    assert csv_ints("0,2,5-7") == (0, 2, 5, 6, 7)


def test_sim_subcommands_describe_themselves_and_list_carries_ok(capsys):
    for sub in ("list", "eval", "collect", "render", "init-states"):
        with pytest.raises(SystemExit):
            main(["sim", sub, "--help"])
        out = capsys.readouterr().out
        assert out.split("\n\n")[1].strip(), f"sim {sub} has no description"
    assert main(["sim", "list", "--suite", "object", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


def test_list_scenes_prints_the_signs_of_each_task(capsys):
    assert main(["translate", "--list-scenes"]) == 0
    err = capsys.readouterr().err
    assert "signs: PICK BUTTER PUT IN BASKET" in err and "signs: PICK K E T C H U P" in err


def _corrupt_inputs(tmp: Path) -> list[tuple[str, list[str], list[str]]]:
    """Files of random bytes (or empty) where a text or array file belongs."""
    import numpy as np

    junk = bytes(np.random.default_rng(0).integers(128, 256, 4096, dtype=np.uint8))
    (tmp / "ds").mkdir()
    (tmp / "ds" / "splits.csv").write_bytes(junk)
    (tmp / "wl").mkdir()
    (tmp / "wl" / "WLASL_v0.3.json").write_bytes(junk)
    (tmp / "gi").mkdir()
    (tmp / "gi" / "train.csv").write_bytes(junk)
    (tmp / "ac" / "splits").mkdir(parents=True)
    for sp in ("train", "val", "test"):
        (tmp / "ac" / "splits" / f"{sp}.csv").write_bytes(junk)
    (tmp / "ac" / "videos").mkdir()
    (tmp / "map.json").write_bytes(junk)
    (tmp / "empty.npy").write_bytes(b"")
    take = tmp / "take" / "HELLO" / "0"
    take.mkdir(parents=True)
    for i in range(5):
        np.save(take / f"{i}.npy", np.full(126, 0.5, np.float32))
    (take / "5.npy").write_bytes(b"")
    return [
        ("splits-csv", ["evaluate", "--data", str(tmp / "ds"), "--checkpoint", "signs"],
         ["splits.csv", "not a readable CSV"]),
        ("wlasl-json", ["dataset", "wlasl", str(tmp / "wl"), "--out", str(tmp / "o1")],
         ["WLASL_v0.3.json", "not valid JSON"]),
        ("gislr-csv", ["dataset", "gislr", str(tmp / "gi"), "--out", str(tmp / "o2")],
         ["train.csv", "not a readable CSV"]),
        ("asl-citizen-csv", ["dataset", "asl-citizen", str(tmp / "ac"), "--out", str(tmp / "o3")],
         [".csv", "not a readable CSV"]),
        ("gloss-map", ["dataset", "folder", str(tmp / "take"), "--out", str(tmp / "o4"),
                       "--gloss-map", str(tmp / "map.json")], ["map.json", "not a UTF-8 text file"]),
        ("empty-npy", ["recognize", str(tmp / "empty.npy")], ["empty.npy", "cannot read"]),
        ("npy-take-empty-frame", ["recognize", str(take)], ["5.npy", "cannot read"]),
    ]


@pytest.mark.parametrize("case", range(7))
def test_a_corrupt_input_file_is_one_line_naming_it(case, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    name, argv, words = _corrupt_inputs(tmp_path)[case]
    code = main([*argv, "--json"])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, words, True)


@pytest.mark.sim
def test_serve_refuses_an_init_state_the_task_lacks_before_it_listens():
    """It used to listen, fail to start the runtime in the background, and exit 0 on Ctrl-C."""
    pytest.importorskip("websockets", reason="the web app needs websockets (extra 'web')")
    r = _run("serve", "--port", "0", "--init-state", "1000", "--json", "-q", timeout=120)
    _check(r.returncode, r.stdout, r.stderr, ["--init-state 1000", "0..49"], True)


@pytest.mark.sim
def test_demo_checks_the_checkpoint_and_the_init_state_before_rendering(tmp_path, capsys,
                                                                       monkeypatch):
    """An unreadable checkpoint or an init state the task lacks: one line, and nothing written
    (no signer video rendered first)."""
    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint" * 64)
    out = tmp_path / "demo"
    for extra, words in ((["--checkpoint", str(bad)], ["cannot read checkpoint", "bad.pt"]),
                         (["--init-state", "1000"], ["--init-state 1000", "0..49"])):
        code = main(["demo", "--policy", "scripted", "--suite", "object", "--out", str(out),
                     *extra, "--json"])
        cap = capsys.readouterr()
        _check(code, cap.out, cap.err, words, True)
        assert not out.exists()


def test_train_never_replaces_a_file_that_is_not_a_checkpoint(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    victim = tmp_path / "video.pt"
    victim.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(64))
    before = victim.read_bytes()
    code = main(["train", "--data", "/nonexistent", "--out", str(victim), "--json"])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, ["--out", "video.pt", "not a SignVLA checkpoint"], True)
    assert victim.read_bytes() == before


def test_a_second_run_on_the_same_output_is_refused_at_once(tmp_path, capsys, monkeypatch):
    """Two runs on one folder appended to one episode log (sim eval counted 6 of 3 episodes)
    or lost each other's demos (sim collect): the second is refused, and the lock goes with
    the first run."""
    from signvla.files import output_lock

    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    out = tmp_path / "demos"
    with output_lock(out, "--out"):
        code = main(["sim", "collect", "--tasks", "0", "--episodes", "1", "--out", str(out),
                     "--json"])
        cap = capsys.readouterr()
        _check(code, cap.out, cap.err, ["--out", "demos", "in use by another signvla run"], True)
    assert not out.exists() and not list(tmp_path.iterdir())  # no lock file left behind
    with output_lock(out, "--out"):  # free again once the first run is over
        pass


def test_an_output_folder_of_another_kind_is_refused(tmp_path, capsys, monkeypatch):
    """Converting a corpus into a synthetic set's folder replaced its splits.csv; an episode
    log or demos went into a data set's folder. Each is refused before any work."""
    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    syn = tmp_path / "syn"
    syn.mkdir()
    (syn / "synth.json").write_text("{}")
    (syn / "splits.csv").write_text("Participant ID,Gloss,split\n")
    for argv, words in (
            (["dataset", "folder", str(tmp_path), "--out", str(syn)], ["synth.json", "of its own"]),
            (["sim", "eval", "--tasks", "0", "--episodes", "1", "--out", str(syn)], ["splits.csv"]),
            (["sim", "collect", "--tasks", "0", "--episodes", "1", "--out", str(syn)],
             ["splits.csv"])):
        code = main([*argv, "--json"])
        cap = capsys.readouterr()
        _check(code, cap.out, cap.err, words, True)
    assert sorted(p.name for p in syn.iterdir()) == ["splits.csv", "synth.json"]


def test_a_corpus_whose_videos_are_missing_says_so(tmp_path, capsys):
    (tmp_path / "wl").mkdir()
    (tmp_path / "wl" / "WLASL_v0.3.json").write_text(json.dumps([{"gloss": "book", "instances": [
        {"video_id": "00042", "signer_id": 1, "split": "train", "frame_start": 1,
         "frame_end": -1}]}]))
    code = main(["dataset", "wlasl", str(tmp_path / "wl"), "--out", str(tmp_path / "o"),
                 "--vocab", "all", "--json"])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, ["video files were found", "00042"], True)


def test_a_pickled_checkpoint_is_refused_without_advising_to_unpickle_it(tmp_path, capsys):
    """torch's own error says to retry with weights_only=False (running the file's code)."""
    import pickle

    bad = tmp_path / "model.pt"
    bad.write_bytes(pickle.dumps({"weights": [1, 2, 3], "cls": object}))
    clip = tmp_path / "clip.npz"
    import numpy as np

    np.savez(clip, landmarks=np.zeros((8, 2, 21, 3), np.float32), present=np.ones((8, 2), bool))
    code = main(["recognize", str(clip), "--checkpoint", str(bad), "--json"])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, ["model.pt", "nothing is unpickled"], True)
    assert "weights_only" not in cap.err and "weights_only" not in cap.out


@pytest.mark.parametrize("command", ["evaluate", "train"])
def test_a_video_data_set_not_yet_extracted_is_one_line_naming_the_fix(command, tmp_path, capsys,
                                                                       monkeypatch):
    """``signvla dataset folder`` on videos, then ``evaluate`` or ``train`` before ``extract``:
    one line that counts the clips and names the command, not one error per clip."""
    import cv2
    import numpy as np

    monkeypatch.setenv("SIGNVLA_NO_PROGRESS", "1")
    for i, gloss in enumerate(("yes", "no", "yes", "no", "yes", "no")):
        (tmp_path / "v" / gloss).mkdir(parents=True, exist_ok=True)
        w = cv2.VideoWriter(str(tmp_path / "v" / gloss / f"p{i % 3}_{i}.mp4"),
                            cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
        for _ in range(5):
            w.write(np.full((48, 64, 3), 40 * i, np.uint8))
        w.release()
    assert main(["dataset", "folder", str(tmp_path / "v"), "--out", str(tmp_path / "ds"),
                 "--vocab", "YES,NO", "-q"]) == 0
    capsys.readouterr()
    argv = {"evaluate": ["evaluate", "--data", str(tmp_path / "ds"), "--checkpoint", "commands",
                         "--split", "all"],
            "train": ["train", "--data", str(tmp_path / "ds"), "--out", str(tmp_path / "m.pt")]}
    code = main([*argv[command], "--json"])
    cap = capsys.readouterr()
    _check(code, cap.out, cap.err, ["6 of 6 clips", "no landmark file yet",
                                    f"signvla extract --dataset {tmp_path / 'ds'}"], True)
    assert not (tmp_path / "m.pt").exists()
