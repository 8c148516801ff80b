"""``signvla recipe``: the recipes that rebuild the shipped recognizer checkpoints still run
end to end (``--smoke``: every step at tiny sizes) and write a loadable checkpoint, and the
full-size recipes are the ones the shipped checkpoints record in their headers."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from signvla.recognition.recipes import REAL_DATA, EmbeddedRecipe, LiveRecipe, RenderJob


def _signvla(*args: str, timeout: int = 600):
    return subprocess.run([sys.executable, "-m", "signvla.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "SIGNVLA_NO_PROGRESS": "1"})


def _header(name: str) -> dict:
    pytest.importorskip("torch", reason="reading a checkpoint needs torch (extra 'torch')")
    from signvla.recognition.checkpoint import read_header
    from signvla.recognition.predict import EMBEDDED, embedded_dir

    path = embedded_dir() / EMBEDDED[name]
    if not path.is_file():
        pytest.skip(f"the shipped {path.name} is not in this checkout")
    return read_header(path)


def _digests() -> dict[str, str]:
    from signvla.recognition.predict import embedded_dir

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(embedded_dir().glob("*.pt"))}


def test_recipe_help_lists_the_recipes_without_heavy_imports():
    code = ("import sys; from signvla.cli import main\n"
            "try:\n    main(['recipe', '--help'])\nexcept SystemExit:\n    pass\n"
            "print('HEAVY', [m for m in ('mediapipe', 'cv2', 'torch', 'mujoco') if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "HEAVY []" in r.stdout, r.stdout + r.stderr
    for name in ("commands+idle.pt", "alphabet+idle.pt", "signs+idle.pt", "--smoke"):
        assert name in r.stdout


@pytest.mark.parametrize("argv,needle", [
    (["signs", "--mix-signers", "3"], "--mix-signers applies to the commands and alphabet"),
    (["commands", "--init", "x.pt"], "--init applies to the signs recipe, not 'commands'"),
    (["alphabet", "--check-signers", "2"], "must be 0 or >= 3"),
    (["signs", "--epochs", "0"], "epochs must be a positive int, got 0"),
    (["signs", "--real", "x", "--no-real"], "--real and --no-real exclude each other"),
    (["alphabet", "--real", "x", "--no-real"], "--real and --no-real exclude each other"),
    (["commands", "--seeds", "0,x"], "--seeds '0,x': write integers separated by commas"),
    (["commands", "--seeds", "1,1"], "--seeds must be distinct integers >= 0"),
    (["signs", "--seeds", "1"], "--seeds applies to the commands and alphabet recipes"),
    (["signs", "--domain-prior", "-1"], "--domain-prior must be a number >= 0, got -1"),
    (["signs", "--domain-prior", "nan"], "--domain-prior must be a number >= 0, got nan"),
    (["commands", "--domain-prior", "1"], "--domain-prior applies to the signs recipe"),
    (["alphabet", "--domain-mask"], "--domain-mask applies to the signs recipe"),
    (["commands", "--domain-adversarial", "0.3"], "--domain-adversarial applies to the signs"),
    (["signs", "--domain-adversarial", "-1"],
     "--domain-adversarial must be a number >= 0, got -1"),
    (["commands", "--real-hands-p", "0.5"], "--real-hands-p applies to the signs recipe"),
    (["signs", "--real-hands", "x", "--real-hands-p", "0"],
     "--real-hands-p must be in (0, 1], got 0.0"),
])
def test_bad_recipe_options_are_one_line_errors(argv, needle):
    r = _signvla("recipe", *argv, "--json", "--smoke", "--work", "unused")
    assert r.returncode == 1 and needle in r.stderr and "Traceback" not in r.stderr
    assert json.loads(r.stdout)["ok"] is False
    r = _signvla("recipe", "letters")
    assert r.returncode == 2 and "invalid choice: 'letters'" in r.stderr


def test_recipe_configs_name_bad_values():
    from signvla.errors import InputError

    with pytest.raises(InputError, match=r"LiveRecipe.mirror_p must be in \[0, 1\], got 1.5"):
        LiveRecipe(mirror_p=1.5)
    with pytest.raises(InputError, match=r"LiveRecipe.scale_max must be in \[0, 1\), got 1.0"):
        LiveRecipe(scale_max=1.0)
    with pytest.raises(InputError, match="LiveRecipe.shift_max must be >= 0, got -0.1"):
        LiveRecipe(shift_max=-0.1)
    with pytest.raises(InputError, match="LiveRecipe.during must be one of skip, idle, got 'x'"):
        LiveRecipe(during="x")
    assert LiveRecipe(during="idle").data_id(2).endswith("-during-idle")
    assert "during" not in LiveRecipe().data_id(2)  # the shipped checkpoint's id is unchanged
    with pytest.raises(InputError, match="EmbeddedRecipe.seeds must be distinct"):
        EmbeddedRecipe("commands", seeds=())
    assert EmbeddedRecipe("commands").seeds == (0, 1, 2)
    assert EmbeddedRecipe("commands").smoke().seeds == (0,)
    # real hands are part of the training data's identity (a resume must match them)
    assert LiveRecipe(real_hands=("a", "b"), real_hands_p=0.25).data_id(6).endswith("-hands2x0.25")
    assert "hands" not in LiveRecipe().data_id(6)


def test_real_hands_flags_reach_the_recipes():
    import argparse

    from signvla.recognition.recipes import add_recipe_args, recipe_from_args

    p = argparse.ArgumentParser()
    add_recipe_args(p)
    live = recipe_from_args(p.parse_args(["signs", "--real-hands", "A", "--real-hands", "B",
                                          "--real-hands-p", "0.3"]))
    assert live.real_hands == ("A", "B") and live.real_hands_p == 0.3
    adv = recipe_from_args(p.parse_args(["signs", "--domain-adversarial", "0.3"]))
    assert adv.train_config().domain_adversarial == 0.3
    iso = recipe_from_args(p.parse_args(["commands", "--real-hands", "A"]))
    assert iso.real_hands == ("A",)
    assert recipe_from_args(p.parse_args(["signs"])).real_hands == ()


def test_a_recipe_whose_real_data_is_absent_says_how_to_bring_it_in(tmp_path):
    work = tmp_path / "w"
    r = _signvla("recipe", "alphabet", "--real", str(tmp_path / "nope"), "--work", str(work),
                 "--json")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"real data set {tmp_path / 'nope'} not found" in r.stderr
    assert "scripts/real_data.sh" in r.stderr and "--no-real" in r.stderr
    assert json.loads(r.stdout)["ok"] is False and not work.exists()  # nothing started
    assert EmbeddedRecipe("alphabet").real and EmbeddedRecipe("alphabet").smoke().real == ()
    assert EmbeddedRecipe("alphabet", real=()).real == ()
    # the live recipe checks its real data before the render's minutes
    r = _signvla("recipe", "signs", "--real", str(tmp_path / "nope"), "--work", str(work),
                 "--json")
    assert r.returncode == 1 and f"real data set {tmp_path / 'nope'} not found" in r.stderr
    assert "Traceback" not in r.stderr and not work.exists()
    for name in ("signs", "commands"):  # and the real hands' data sets
        r = _signvla("recipe", name, "--no-real", "--real-hands", str(tmp_path / "gone"),
                     "--work", str(work), "--json")
        assert r.returncode == 1 and f"--real-hands {tmp_path / 'gone'}: not a converted" in r.stderr
        assert "Traceback" not in r.stderr and not work.exists()
    assert LiveRecipe().real == REAL_DATA["signs"] and LiveRecipe().smoke().real == ()
    # the live model reads the other recipes' real sets; Detectron's words are not (yet) among
    # them: the live models trained on them read fewer synthetic test streams (docs/training.md)
    assert set(REAL_DATA["signs"]) == set(REAL_DATA["commands"] + REAL_DATA["alphabet"]) - {
        "runs/data/detectron_words"}


def test_the_live_recipe_is_the_one_the_shipped_signs_checkpoint_records():
    h = _header("signs")
    r = LiveRecipe()
    assert r.data_id(len(r.mp_dirs("w"))) == h["data_id"]  # 300/40 streams, seed 0, 6 folders x2
    assert r.train_config().to_dict() == h["train_config"]  # epochs, lr, augmentation, patience
    # (the shipped header predates StreamWindowConfig.during: its windows were the default, skip)
    assert json.loads(json.dumps(r.window_config().__dict__)) == {"during": "skip",
                                                                   **h["window_labels"]}
    assert r.streams == h["streams"] and r.noise == h["noise"]
    assert h["real_data"] == list(r.real)  # the real isolated clips it also trained on
    assert [d.name for d in r.mp_dirs("w")] == ["lensA", "lensB", "lensL",
                                               "sharpA", "sharpB", "sharpL"]
    # 64 command-sign scripts (signers 0..39) and 14 letter scripts, per look
    assert r.render == (RenderJob("A", "commands+idle", 32, 0, 20, 11),
                        RenderJob("B", "commands+idle", 32, 20, 20, 12),
                        RenderJob("L", "alphabet+idle", 14, 0, 40, 14))


@pytest.mark.parametrize("name,mix", [("commands", 0), ("alphabet", 0)])
def test_the_isolated_recipes_are_the_ones_the_shipped_checkpoints_record(name, mix):
    from signvla.data.dataset import assign_signer_splits
    from signvla.recognition.train import get_preset

    h = _header(name)
    r = EmbeddedRecipe(name, mix_signers=mix)
    # one of the recipe's seeds (the one with the best validation top-1 when there are several)
    seed = h["train_config"]["seed"]
    assert seed in r.seeds
    assert get_preset(f"embedded-{name}").with_overrides(threads=r.threads,
                                                         seed=seed).to_dict() == h["train_config"]
    split = list(assign_signer_splits([f"s{i:03d}" for i in range(r.signers)]).values())
    glosses = h["model"]["num_classes"]
    mixed = 1 if mix else 0  # the 3 rendered signers split 1/1/1
    synthetic = {sp: glosses * (split.count(sp) + mixed) for sp in ("train", "val", "test")}
    # the data sets, in the recipe's order: synthetic, (rendered), then the real ones
    paths = [Path(p).name for p in h["data"]["paths"]]
    assert paths == [r.synth_dir, *([f"render-train-{r.vocab}"] if mix else []),
                     *(Path(d).name for d in r.real)]
    # the synthetic set: the recipe's noise preset, from the lexicon as it is now
    from signvla.data.synth.lexicon import lexicon_digest

    made = h["data"]["generated"][0]
    assert made["config"]["noise"] == r.noise and made["config"]["signers"] == r.signers
    assert made["lexicon"] == lexicon_digest(), f"{name}: the lexicon changed since it was trained"
    assert h["data"]["generated"][1:] == [None] * (len(paths) - 1)
    assert h["data"]["synthetic"] == [True] * (1 + mixed) + [False] * len(r.real)
    if r.real:  # the real clips come on top of the synthetic ones
        assert all(h["data"]["counts"][sp] > n for sp, n in synthetic.items())
    else:
        assert h["data"]["counts"] == synthetic


@pytest.mark.slow
def test_commands_recipe_smoke_writes_a_loadable_checkpoint_and_resumes(tmp_path):
    pytest.importorskip("torch", reason="training needs torch (extra 'torch')")
    from signvla.recognition.checkpoint import read_header
    from signvla.recognition.predict import load_recognizer

    shipped = _digests()
    work = tmp_path / "work"
    r = _signvla("recipe", "commands", "--smoke", "--work", str(work), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    ckpt = Path(res["checkpoint"])
    assert ckpt == work / "commands+idle.pt" and res["smoke"]
    assert [s["command"].split()[1] for s in res["steps"]] == ["synth", "train"]
    assert "--preset embedded-commands --threads 1" in res["steps"][1]["command"]
    assert "$ signvla synth --out" in r.stderr  # each step is printed as the command it runs
    rec = load_recognizer(str(ckpt))
    assert rec.vocab.name == "commands+idle" and read_header(ckpt)["metrics"]["epochs_run"] == 1
    assert (work / "report-commands+idle" / "report.json").is_file()
    assert _digests() == shipped  # a smoke run leaves the shipped checkpoints alone
    # run again: every step resumes; the finished training is not redone
    stamp = ckpt.stat().st_mtime_ns
    r = _signvla("recipe", "commands", "--smoke", "--work", str(work), "--json",
                 "--out", str(tmp_path / "copy.pt"))
    assert r.returncode == 0, r.stderr
    assert "102 kept" in r.stderr and ckpt.stat().st_mtime_ns == stamp
    assert (tmp_path / "copy.pt").read_bytes() == ckpt.read_bytes()
    # several seeds: each trains (into its own file) and the best validation top-1 is kept
    r = _signvla("recipe", "commands", "--smoke", "--work", str(work), "--json", "--seeds", "0,3",
                 "--out", str(tmp_path / "best.pt"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert [s["command"].split()[1] for s in res["steps"]] == ["synth", "train", "train"]
    assert "--seed 3" in res["steps"][2]["command"] and set(res["seeds"]) == {"0", "3"}
    vals = {int(k): v for k, v in res["seeds"].items()}
    assert res["seed"] == max(vals, key=lambda k: (vals[k], -k))
    kept = work / f"commands+idle-s{res['seed']}.pt"
    assert (tmp_path / "best.pt").read_bytes() == kept.read_bytes()
    assert read_header(kept)["train_config"]["seed"] == res["seed"]


@pytest.mark.slow
@pytest.mark.mediapipe
@pytest.mark.sim
def test_signs_recipe_smoke_renders_reads_and_trains(tmp_path):
    """The live recipe at tiny size: one stream rendered and read by the real MediaPipe, four
    landmark-only streams, one epoch; the checkpoint loads and names what it trained on."""
    pytest.importorskip("torch", reason="training needs torch (extra 'torch')")
    pytest.importorskip("mediapipe", reason="needs the real MediaPipe (extra 'vision')")
    pytest.importorskip("mujoco", reason="rendering the synthetic signer needs mujoco")
    from signvla.landmarks.sequence import LandmarkSequence
    from signvla.recognition.checkpoint import read_header
    from signvla.recognition.predict import load_recognizer

    work = tmp_path / "work"
    r = _signvla("recipe", "signs", "--smoke", "--work", str(work), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["checkpoint"] == str(work / "signs+idle.pt")
    seq = LandmarkSequence.load(work / "lensA" / "stream_000.npz")
    assert seq.meta["synthetic"] and seq.meta["optics"] is True and seq.meta["signer"] == 0
    assert any(s["gloss"] != "IDLE" for s in seq.meta["segments"])
    assert load_recognizer(res["checkpoint"]).vocab.name == "signs+idle"
    h = read_header(res["checkpoint"])
    assert h["mediapipe_streams"] == [str(work / "lensA")]
    assert h["data_id"] == "live-signs+idle-4-2-0-mediapipe-mp1x2-mpval0"
    assert h["metrics"]["epochs_run"] == 1 and h["live"]
