"""tools/: measurement probes that are not ``signvla`` commands still run as scripts, on
signvla's public names only (no sys.path patches, no private imports)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOOLS = sorted((REPO / "tools").glob("*.py"))


@pytest.mark.parametrize("path", TOOLS, ids=lambda p: p.name)
def test_tools_import_only_public_signvla_names(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("signvla"):
            bad += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
            bad += [node.module for part in node.module.split(".") if part.startswith("_")]
        elif isinstance(node, ast.Import):
            bad += [a.name for a in node.names
                    if a.name.startswith("signvla") and any(p.startswith("_")
                                                             for p in a.name.split("."))]
        elif isinstance(node, ast.Attribute) and node.attr == "path" and \
                isinstance(node.value, ast.Name) and node.value.id == "sys":
            bad.append("sys.path")
    assert not bad, f"{path.name} uses private names or patches sys.path: {bad}"


def _tool(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_eval_rendered_streams_signers_for_selection_are_named_apart():
    """``--first-signer 40`` signs the same commands with the live recipe's validation signers
    (for choosing between models without touching the held-out ones): other signers, other
    cache names, the same scripts."""
    mod = _tool("eval_rendered_streams")
    held, val = mod.streams("object", 2), mod.streams("object", 2, first_signer=40)
    assert [it["glosses"] for it in held] == [it["glosses"] for it in val]
    assert {it["signer"] for it in held} == {100, 101} and {it["signer"] for it in val} == {40, 41}
    assert not {it["name"] for it in held} & {it["name"] for it in val}
    assert all(it["name"].endswith("-s40") for it in val)


@pytest.mark.slow
def test_eval_rendered_streams_scores_a_cache_of_streams(tmp_path):
    """The probe end to end on a cache of ground-truth SYNTHETIC landmarks (what the cache
    would hold after rendering + MediaPipe; MediaPipe itself is tested elsewhere): one row per
    stream in the table and in --json, scores consistent with the rows."""
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.data.synth import generate_stream

    items = _tool("eval_rendered_streams").streams("object", 1)
    assert items[0]["name"] == "demo" and len(items) == 11  # the demo + 10 object-suite tasks
    cache = tmp_path / "cache"
    for it in items:
        seq = generate_stream(it["glosses"], signer=it["signer"], seed=it["seed"],
                              noise="mediapipe").truth
        seq.save(cache / f"{it['name']}.npz")
    out = tmp_path / "scores.json"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "eval_rendered_streams.py"),
                        "--cache", str(cache), "--checkpoint", "signs", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "hands in" not in r.stderr  # the cache was used: nothing rendered
    [res] = json.loads(out.read_text())
    assert res["checkpoint"] == "signs" and res["total"] == len(items) == len(res["rows"])
    assert res["right"] == sum(row["right"] for row in res["rows"])
    assert res["wrong"] == sum(row["wrong"] for row in res["rows"])
    assert f"signs: right instruction {res['right']}/{res['total']}" in r.stdout
    assert sum(line.startswith(("  ok ", "  BAD", "   - ")) for line in r.stdout.splitlines()) \
        == len(items)
    # the shipped live model on ground-truth landmarks of held-out signers: mostly right
    assert res["right"] >= len(items) // 2 and res["wrong"] <= 1, r.stdout


@pytest.mark.slow
def test_score_val_streams_counts_commit_errors(tmp_path):
    """The validation-stream probe on three streams: its error count is the edit distance
    between what was signed and what was committed, summed, and exact rows have none."""
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.language.spelling import edit_distance

    out = tmp_path / "val.json"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_val_streams.py"),
                        "--checkpoint", "signs", "--streams", "3", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    [res] = json.loads(out.read_text())
    assert res["streams"] == 3 == len(res["rows"])
    for row in res["rows"]:
        a, b = row["signed"].split(), row["read"].split()
        assert row["errors"] == edit_distance(a, b, limit=len(a) + len(b) + 1)
    assert res["errors"] == sum(row["errors"] for row in res["rows"])
    assert res["exact"] == sum(row["errors"] == 0 for row in res["rows"])
    assert res["glosses"] == sum(len(row["signed"].split()) for row in res["rows"])
    assert f"signs: gloss error rate {res['gloss_error_rate']:.1f} %" in r.stdout
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_val_streams.py"),
                        "--checkpoint", "signs", "--streams", "0"], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "--streams must be >= 1, got 0" in r.stderr


@pytest.mark.slow
def test_score_val_streams_reads_rendered_stream_folders(tmp_path):
    """``--rendered DIR`` scores the stream files render_mp_streams writes (here two
    ground-truth SYNTHETIC streams carrying the same meta; MediaPipe is tested elsewhere): the
    scripts come from each file's meta.glosses, and a folder without streams is refused."""
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.data.synth import generate_stream

    scripts = [["PICK", "BOWL", "YES"], ["STOP", "A", "B"]]
    folder = tmp_path / "rendered"
    for i, script in enumerate(scripts):
        st = generate_stream(script, signer=40 + i, seed=3, noise="mediapipe")
        seq = st.truth
        seq.meta.update({"segments": st.segments, "glosses": list(st.glosses), "signer": 40 + i})
        seq.save(folder / f"stream_{i:03d}.npz")
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_val_streams.py"),
                        "--checkpoint", "signs", "--rendered", str(folder), "--json", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    [res] = json.loads(out.read_text())
    assert [row["signed"].split() for row in res["rows"]] == scripts
    assert res["glosses"] == 6
    empty = tmp_path / "empty"
    empty.mkdir()
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_val_streams.py"),
                        "--checkpoint", "signs", "--rendered", str(empty)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode != 0 and "no rendered streams (stream_*.npz)" in r.stderr


def test_validation_renders_use_only_the_validation_signers():
    """--render-val renders the live recipe's validation signers, never a training or held-out
    one, through the lens as the training renders are, with seeds unlike the training jobs'."""
    from signvla.recognition.recipes import LIVE_TRAIN_SIGNERS, LIVE_VAL_SIGNERS, LiveRecipe

    r = _tool("score_val_streams").validation_render_recipe()
    assert r.looks == ("lens",)
    for job in r.render:
        signers = set(range(job.first_signer, job.first_signer + job.signers))
        assert signers == set(LIVE_VAL_SIGNERS) and not signers & set(LIVE_TRAIN_SIGNERS)
    assert {j.vocab for j in r.render} == {"commands+idle", "alphabet+idle"}
    assert not {j.seed for j in r.render} & {j.seed for j in LiveRecipe().render}
    assert [p.name for p in r.mp_dirs("w")] == ["lensVA", "lensVL"]


@pytest.mark.parametrize("tool", ["score_val_streams", "eval_rendered_streams"])
def test_rendering_tools_refuse_a_bad_checkpoint_before_rendering(tmp_path, tool):
    """A mistyped --checkpoint is one usage line and exit 2, before minutes of rendering."""
    where = ["--render-val", str(tmp_path / "r")] if tool == "score_val_streams" else \
        ["--cache", str(tmp_path / "r")]
    r = subprocess.run([sys.executable, str(REPO / "tools" / f"{tool}.py"), "--checkpoint",
                        "nosuch", *where], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--checkpoint nosuch: checkpoint not found" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "r").exists()


def test_score_real_streams_commits_synthetic_isolated_clips(tmp_path):
    """The real-clips-as-a-stream probe on a tiny SYNTHETIC set (3 signers x 33 signs, one take
    each): the shipped live model commits nearly every clean isolated sign (99 of 99 when
    written), the counts add up, and a folder without splits.csv is refused before any work."""
    pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    data = tmp_path / "syn"
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "synth", "--out", str(data),
                        "--vocab", "commands", "--signers", "3", "--reps", "1", "-q"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "rs.json"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"), "--data",
                        str(data), "--checkpoint", "signs", "--concat", "6", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    [res] = json.loads(out.read_text())
    per = res["sets"][str(data)]
    assert len(per) == 33 and sum(v["clips"] for v in per.values()) == 99
    assert all(v["only"] <= v["committed"] <= v["clips"] and v["wrong"] <= v["clips"]
               for v in per.values())
    assert sum(v["committed"] for v in per.values()) >= 90, per
    assert f"signs on {data}: committed" in r.stdout
    # six streams of 3-5 clean clips one after another: read nearly as well as one at a time
    cat = res["concatenated"][str(data)]
    assert cat["streams"] == 6 and 18 <= cat["glosses"] <= 30
    assert cat["gloss_error"] == cat["errors"] / cat["glosses"] <= 0.25, cat
    assert "6 concatenated streams: gloss error" in r.stdout and res["repeat_gap"] == 40
    # one split only, another buffer gap: the split's clips, and the gap the run used
    import csv

    with open(data / "splits.csv", newline="") as f:
        n_test = sum(row["split"] == "test" for row in csv.DictReader(f))
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"), "--data",
                        str(data), "--checkpoint", "signs", "--split", "test", "--repeat-gap", "0",
                        "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    [one] = json.loads(out.read_text())
    assert one["split"] == "test" and one["repeat_gap"] == 0 and one["concatenated"] == {}
    assert 0 < sum(v["clips"] for v in one["sets"][str(data)].values()) == n_test < 99
    # the left-handed reading of these right-handed signers: the same clips, fewer committed
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"), "--data",
                        str(data), "--checkpoint", "signs", "--left-handed", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lefty = json.loads(out.read_text())[0]["sets"][str(data)]
    assert sum(v["clips"] for v in lefty.values()) == 99
    assert sum(v["committed"] for v in lefty.values()) < sum(v["committed"] for v in per.values())
    # the confirmation step: each test clip while a command waits for YES/NO and while it runs
    probe_is_right = _tool("score_real_streams").probe_is_right
    for weight in ("1", "0"):
        r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"),
                            "--data", str(data), "--checkpoint", "signs", "--split", "test",
                            "--confirm", "--unexpected-weight", weight, "--json", str(out)],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        [conf] = json.loads(out.read_text())
        assert conf["unexpected_weight"] == float(weight) and "sets" not in conf
        wait, run = conf["confirm"][str(data)]["wait"], conf["confirm"][str(data)]["exec"]
        assert sum(v["clips"] for v in wait.values()) == sum(v["clips"] for v in run.values()) == n_test
        assert wait["YES"]["confirmed"] == wait["YES"]["right"] >= 1
        assert wait["NO"]["right"] >= 1 and wait["NO"]["confirmed"] == 0
        assert run["STOP"]["stopped"] == run["STOP"]["right"] >= 1
        assert all(v["stopped"] == 0 for g, v in run.items() if g != "STOP"), run
        assert all(v["right"] <= v["clips"] for v in (*wait.values(), *run.values()))
        assert "wait (weight" in r.stdout and "false confirmations" in r.stdout
    assert probe_is_right("YES", "wait", {"confirmed": True, "discarded_by_no": False,
                                          "discarded": False, "stopped": False})
    assert not probe_is_right("S", "wait", {"confirmed": True, "discarded_by_no": False,
                                            "discarded": False, "stopped": False})
    assert not probe_is_right("PICK", "exec", {"confirmed": False, "discarded_by_no": False,
                                               "discarded": True, "stopped": True})
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"), "--data",
                        str(tmp_path / "none"), "--checkpoint", "signs"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no splits.csv there" in r.stderr
    for bad, said in ((["--concat", "-1"], "--concat must be >= 0, got -1"),
                      (["--repeat-gap", "-2"], "--repeat-gap must be >= 0, got -2"),
                      (["--split", "dev"], "invalid choice: 'dev'"),
                      (["--unexpected-weight", "2"], "--unexpected-weight must be in [0, 1], got 2.0")):
        r = subprocess.run([sys.executable, str(REPO / "tools" / "score_real_streams.py"),
                            "--data", str(data), "--checkpoint", "signs", *bad],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_check_aspect_finds_known_frame_sizes_of_pose_files(tmp_path):
    """The aspect probe on .pose recordings written at three known frame sizes (the synthetic
    signer's hands with real palm proportions, tests/test_aspect.py): each estimated from the
    others' calibration within a few per cent."""
    from dataclasses import replace

    from tests.test_aspect import GLOSSES, recorded_at

    from signvla.landmarks.pose_format import write_pose

    files = []
    for size in ((1280, 720), (640, 480), (800, 800)):
        clip = recorded_at(GLOSSES[:2], size[0] / size[1])[0]
        f = tmp_path / f"{size[0]}x{size[1]}.pose"
        write_pose(replace(clip, image_size=size), f)
        files.append(str(f))
    r = subprocess.run([sys.executable, str(REPO / "tools" / "check_aspect.py"), *files, "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["recordings"]) == 3
    for row in out["recordings"]:
        assert abs(row["error_pct"]) < 5, row


def test_score_frame_rates_reads_a_command_at_two_camera_rates(tmp_path):
    """The frame-rate probe on the demo's command at 30 and 60 fps: at 30 the bare sign side
    and the adapted one read alike; its errors are one usage line and exit 2."""
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "score_frame_rates.py"), "--limit",
                        "1", "--fps", "30,60", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["streams"] == 1 and set(res["rates"]) == {"30", "60"}
    assert res["rates"]["30"]["bare"] == res["rates"]["30"]["grid"]
    assert res["rates"]["30"]["grid"]["right"] == 1 and res["rates"]["60"]["grid"]["right"] == 1
    assert "| 60 |" in r.stdout
    for bad, msg in ((["--fps", "0"], "--fps rates must lie in 1..240"),
                     (["--checkpoint", "nosuch"], "checkpoint not found"),
                     (["--noise", "nosuch"], "unknown noise preset")):
        r = subprocess.run([sys.executable, str(REPO / "tools" / "score_frame_rates.py"), *bad],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, bad


@pytest.mark.mediapipe
def test_stills_to_clips_makes_a_folder_data_set_of_photos(tmp_path):
    """Photo sets (Image/GLOSS/N.png) -> N-frame clips of each photo -> real MediaPipe ->
    GLOSS/PREFIX_N.npz that `signvla dataset folder` reads; a rerun redoes nothing."""
    pytest.importorskip("mediapipe", reason="extraction needs mediapipe (extra 'vision')")
    import cv2

    from signvla.landmarks.drawn_hand import draw_hands
    from signvla.landmarks.sequence import LEFT, LandmarkSequence

    src = tmp_path / "Image"
    for gloss, cx in (("B", 300), ("C", 340), ("Play", 320)):
        (src / gloss).mkdir(parents=True)
        for n in range(2):
            img, _ = draw_hands((640, 480), ((LEFT, cx + 10 * n, 330, 90),))
            cv2.imwrite(str(src / gloss / f"{n}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    out = tmp_path / "stills"
    tool = [sys.executable, str(REPO / "tools" / "stills_to_clips.py"), str(src), str(out),
            "--frames", "4", "--only", "B,C", "--prefix", "toy"]
    r = subprocess.run(tool, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["photos"] == 4 and res["clips"] == 4, res  # Play was not asked for
    got = sorted(p.relative_to(out / "clips").as_posix() for p in (out / "clips").rglob("*.npz"))
    assert got == ["B/toy_0.npz", "B/toy_1.npz", "C/toy_0.npz", "C/toy_1.npz"]
    seq = LandmarkSequence.load(out / "clips" / "B" / "toy_0.npz")
    assert len(seq.present) == 4 and seq.present[:, LEFT].all()
    before = (out / "landmarks" / "B__0.npz").stat().st_mtime_ns
    r = subprocess.run(tool, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and (out / "landmarks" / "B__0.npz").stat().st_mtime_ns == before
    from signvla.cli import main

    assert main(["dataset", "folder", str(out / "clips"), "--out", str(tmp_path / "ds"),
                 "--vocab", "alphabet", "-q"]) == 0
    assert "toy_0.npz" in (tmp_path / "ds" / "splits.csv").read_text()


def _sweep(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / "seed_sweep.py"), *args],
                          capture_output=True, text=True, timeout=900, cwd=cwd)


@pytest.mark.parametrize("args, says", [
    (["--recipe", "signs"], "--recipe 'signs': choose one of commands, alphabet"),
    (["--arm", "A0"], "--arm 'A0': write NAME=DIR"),
    (["--arm", "A0=none", "--arm", "A0=default"], "the name 'A0' is given twice"),
    (["--seeds", "1,x"], "--seeds '1,x': write integers"),
    (["--seeds", "1,1"], "distinct integers"),
    (["--read", "nowhere"], "nowhere: no splits.csv there"),
    (["--jobs", "0"], "--jobs must be >= 1, got 0"),
])
def test_seed_sweep_refuses_bad_arguments_before_any_run(tmp_path, args, says):
    base = {"--recipe": "alphabet", "--arm": "A0=none", "--seeds": "0", "--read": str(tmp_path),
            "--out": str(tmp_path / "out")}
    (tmp_path / "splits.csv").write_text("x\n")
    given = {args[i] for i in range(0, len(args), 2)}
    argv = [*args] + [a for k, v in base.items() if k not in given for a in (k, v)]
    r = _sweep(*argv)
    assert r.returncode == 2 and says in r.stderr.strip().splitlines()[-1], r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_seed_sweep_trains_reads_and_resumes(tmp_path, capsys):
    """Two arms x two seeds of the alphabet recipe at smoke sizes (SYNTHETIC sets stand in for
    the real ones): every cell read, the arm's own training set marked and not read, the same
    numbers as `signvla evaluate`, and a rerun that retrains and rereads nothing."""
    pytest.importorskip("torch", reason="the recipes need torch (extra 'torch')")
    sets = {}
    for name, seed in (("train_set", 3), ("held_out", 4)):
        sets[name] = tmp_path / name
        r = subprocess.run([sys.executable, "-m", "signvla.cli", "synth", "--out",
                            str(sets[name]), "--vocab", "alphabet", "--signers", "3", "--reps",
                            "1", "--seed", str(seed), "-q"], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
    out = tmp_path / "sweep"
    argv = ["--recipe", "alphabet", "--seeds", "0,1", "--arm", "syn=none",
            "--arm", f"plus={sets['train_set']}", "--read", str(sets["held_out"]),
            "--read", str(sets["train_set"]), "--out", str(out), "--jobs", "2", "--smoke",
            "--json", str(tmp_path / "s.json")]
    r = _sweep(*argv, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "s.json").read_text())
    plus, syn = res["arms"]["plus"], res["arms"]["syn"]
    assert plus["sets"][str(sets["train_set"])] is None and "(trained on)" in r.stdout
    assert syn["sets"][str(sets["train_set"])] is not None
    cell = plus["sets"][str(sets["held_out"])]
    assert set(cell["seeds"]) == {"0", "1"} and cell["mean"] == round(
        (cell["seeds"]["0"] + cell["seeds"]["1"]) / 2, 2)
    assert all(0 < v <= 1 for v in syn["validation"].values())
    best = max(syn["validation"].values())
    assert syn["validation"][str(syn["kept"])] == best
    assert syn["kept"] == min(int(s) for s, v in syn["validation"].items() if v == best)
    from signvla.cli import main

    capsys.readouterr()
    assert main(["evaluate", "--data", str(sets["held_out"]), "--checkpoint",
                 str(out / "plus-s1.pt"), "--split", "all", "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["top1"] == cell["seeds"]["1"]
    # the checkpoints and reads stay: a rerun prints the same table and runs nothing
    stamp = (out / "plus-s1.pt").stat().st_mtime_ns
    again = _sweep(*argv, cwd=tmp_path)
    assert again.returncode == 0 and "[sweep]" not in again.stdout, again.stdout
    assert (out / "plus-s1.pt").stat().st_mtime_ns == stamp
    assert json.loads((tmp_path / "s.json").read_text()) == res
    assert r.stdout.strip().endswith(again.stdout.strip())


def _tiny_set(root: Path, clips: int = 4) -> None:
    """A converted data set of ``clips`` one-hand clips (5 frames, the right hand only)."""
    import numpy as np

    from signvla.data.dataset import Sample, write_splits
    from signvla.landmarks.sequence import LandmarkSequence

    rng = np.random.default_rng(0)
    samples = []
    for i in range(clips):
        lm = np.zeros((5, 2, 21, 3), np.float32)
        lm[:, 1, :, :2] = 0.4 + 0.2 * rng.random((5, 21, 2))
        lm[:, 1, :, 2] = 0.05 * rng.standard_normal((5, 21))
        lm[:, 1, 0, 2] = 0.0  # wrist-relative z
        present = np.zeros((5, 2), bool)
        present[:, 1] = True
        rel = f"landmarks/c{i}.npz"
        LandmarkSequence(lm, present, image_size=(640, 480)).save(root / rel)
        samples.append(Sample(participant=f"s{i % 3}", video="", gloss="A",
                              split=("train", "val", "test")[i % 3], landmarks=rel))
    write_splits(root, samples)


def _transform(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / "transform_set.py"), *args],
                          capture_output=True, text=True, timeout=120)


def test_transform_set_scales_z_and_rolls_hands_exactly(tmp_path):
    import numpy as np

    from signvla.data.dataset import SignDataset

    _tiny_set(tmp_path / "src")
    assert _transform(str(tmp_path / "src"), str(tmp_path / "z"), "--z-scale", "2,2").returncode == 0
    assert _transform(str(tmp_path / "src"), str(tmp_path / "r"), "--roll", "40").returncode == 0
    src, z, r = (SignDataset.open(tmp_path / n) for n in ("src", "z", "r"))
    assert [s.landmarks for s in z.samples] == [s.landmarks for s in src.samples]
    assert [s.split for s in r.samples] == [s.split for s in src.samples]  # same splits
    angles = set()
    for a, b, c in zip(src.samples, z.samples, r.samples, strict=True):
        sa, sz, sr = src.load(a), z.load(b), r.load(c)
        h, hz, hr = (q.landmarks[:, 1].astype(np.float64) for q in (sa, sz, sr))
        np.testing.assert_allclose(hz[..., :2], h[..., :2], atol=1e-7)  # x, y untouched
        np.testing.assert_allclose(hz[..., 2] - hz[:, :1, 2], 2 * (h[..., 2] - h[:, :1, 2]),
                                   atol=1e-6)
        np.testing.assert_allclose(hr[..., 2], h[..., 2], atol=1e-7)  # roll keeps z
        unit = np.array([sa.aspect, 1.0])  # x and y in the same unit
        # a rigid turn in the aspect-corrected frame: every distance kept, the angle in range
        np.testing.assert_allclose(np.linalg.norm((hr[:, 8, :2] - hr[:, 0, :2]) * unit, axis=-1),
                                   np.linalg.norm((h[:, 8, :2] - h[:, 0, :2]) * unit, axis=-1),
                                   atol=1e-5)
        deg = sr.meta["transform"]["roll_deg"]
        assert -40 <= deg <= 40 and not sa.present[:, 0].any() and not sr.present[:, 0].any()
        angles.add(round(deg, 3))
    assert len(angles) == 4  # one angle per clip
    again = _transform(str(tmp_path / "src"), str(tmp_path / "r2"), "--roll", "40")
    assert again.returncode == 0
    for smp in r.samples:  # seeded per clip: the same copy twice
        np.testing.assert_array_equal(np.load(tmp_path / "r" / smp.landmarks)["landmarks"],
                                      np.load(tmp_path / "r2" / smp.landmarks)["landmarks"])


@pytest.mark.parametrize("args, says", [
    ([], "nothing to change"),
    (["--z-scale", "3,1"], "need 0 < LO <= HI"),
    (["--z-scale", "2"], "write LO,HI"),
    (["--roll", "200"], "need 0 <= DEG <= 180"),
])
def test_transform_set_refuses_bad_arguments(tmp_path, args, says):
    _tiny_set(tmp_path / "src", clips=1)
    r = _transform(str(tmp_path / "src"), str(tmp_path / "out"), *args)
    assert r.returncode == 2 and says in r.stderr.strip().splitlines()[-1], r.stderr
    assert not (tmp_path / "out").exists()


def test_transform_set_refuses_a_folder_that_is_there_or_not_a_data_set(tmp_path):
    _tiny_set(tmp_path / "src", clips=1)
    (tmp_path / "out").mkdir()
    r = _transform(str(tmp_path / "src"), str(tmp_path / "out"), "--roll", "10")
    assert r.returncode == 2 and "already exists" in r.stderr
    r = _transform(str(tmp_path), str(tmp_path / "new"), "--roll", "10")
    assert r.returncode == 2 and "no splits.csv" in r.stderr and not (tmp_path / "new").exists()
