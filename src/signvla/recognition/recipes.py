"""``signvla recipe NAME``: rebuild a shipped recognizer checkpoint from the SYNTHETIC signer.

    signvla recipe commands   ->  signvla/assets/checkpoints/commands+idle.pt
    signvla recipe alphabet   ->  signvla/assets/checkpoints/alphabet+idle.pt
    signvla recipe signs      ->  signvla/assets/checkpoints/signs+idle.pt   (the live model)
    signvla recipe NAME --smoke   the same steps at tiny sizes, into the work folder only

A recipe is the exact sequence of steps (data, rendering, MediaPipe, training, transfer check)
that made a shipped file, with its data sizes, seeds and hyper-parameters as defaults, so a
rebuild is one command and the recipe cannot rot unnoticed: ``--smoke`` runs every step of it
at a few clips and one epoch (tests/test_recipes.py), and the full size is only a matter of
time. Every step resumes when the command is run again (data sets, rendered streams and
training all skip or continue what is already written). The synthetic signer (docs/synthetic.md)
is the base of every recipe; the isolated-sign recipes also train on the converted real public
data sets in :data:`REAL_DATA` (MIT-licensed, brought in by ``scripts/real_data.sh``; never
committed; docs/datasets.md). docs/training.md says how long each recipe takes and what the
shipped models measure, on synthetic and on held-out real signers.

The isolated-sign recipes (``commands``, ``alphabet``) run the ordinary ``signvla synth``,
``extract``, ``train`` and ``evaluate`` commands, printed as they run so each step can be
repeated by hand; the live recipe renders streams (:func:`signvla.recognition.streamdata.
render_mp_streams`) and trains on windows cut from continuous signing (:func:`train_live`).
"""

from __future__ import annotations

import argparse
import math
import shlex
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from signvla.console import info
from signvla.errors import InputError, SignVLAError

#: recipe name -> (vocabulary of the checkpoint, one-line description)
RECIPES: dict[str, tuple[str, str]] = {
    "commands": ("commands+idle", "the 33 command signs + IDLE, isolated clips "
                                  "(signvla recognize / evaluate)"),
    "alphabet": ("alphabet+idle", "A-Z fingerspelling + IDLE, isolated clips"),
    "signs": ("signs+idle", "the live model of stream / demo / web app: command signs + A-Z + "
                            "IDLE on windows of continuous signing"),
}
#: recipe name -> the converted real data sets (``scripts/real_data.sh``) its shipped
#: checkpoint was also trained on; every one MIT-licensed (docs/datasets.md), and none of their
#: signers is in the real-signer evaluations of that model
REAL_DATA: dict[str, tuple[str, ...]] = {
    "commands": ("runs/data/trad_words", "runs/data/fowl", "runs/data/avanish",
                 "runs/data/lobo_a", "runs/data/lobo_b", "runs/data/detectron_words"),
    "alphabet": ("runs/data/trad_letters", "runs/data/trad_mpletters"),
    # the live model reads both: its vocabulary is the command signs + A-Z + IDLE
    "signs": ("runs/data/trad_words", "runs/data/fowl", "runs/data/avanish", "runs/data/lobo_a",
              "runs/data/lobo_b", "runs/data/trad_letters", "runs/data/trad_mpletters"),
}
#: recipe name -> the tracking-noise preset of its landmark-only synthetic data set
#: (signvla.data.synth.variation.NOISE_PRESETS; "mediapipe-flatz": MediaPipe's flat z of camera
#: video, which lifted the command models on real signers, docs/training.md)
SYNTH_NOISE: dict[str, str] = {"commands": "mediapipe-flatz", "alphabet": "mediapipe"}
#: recipe name -> the training seeds it runs; with more than one, the checkpoint with the best
#: validation top-1 (the training sources' own val splits, never an evaluation signer) is kept:
#: retrains of the commands model differ by up to 20 points on real signers (docs/training.md)
TRAIN_SEEDS: dict[str, tuple[int, ...]] = {"commands": (0, 1, 2), "alphabet": (0,)}
#: default work folders (intermediate data sets, rendered streams, reports, resume files)
DEFAULT_WORK = {"commands": "runs/embedded", "alphabet": "runs/embedded", "signs": "runs/live4"}
# The training signers of the live model; 40..43 validate; >= 100 are never used (evaluation).
LIVE_TRAIN_SIGNERS = tuple(range(40))
LIVE_VAL_SIGNERS = tuple(range(40, 44))
#: look name -> the renderer's camera-lens switch (``optics``) for the live model's streams
LOOKS: dict[str, bool] = {"lens": True, "sharp": False}


def _positive(owner: str, **values: int | None) -> None:
    for name, v in values.items():
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise InputError(f"{owner}.{name} must be a positive int, got {v!r}")


def _threads(owner: str, v: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise InputError(f"{owner}.threads must be >= 0 (0: torch's default), got {v!r}")


# ---- commands / alphabet -------------------------------------------------------------------
@dataclass(frozen=True)
class EmbeddedRecipe:
    """An isolated-sign embedded recognizer (``commands+idle``, ``alphabet+idle``)."""

    name: str  # "commands" or "alphabet": vocabulary NAME+idle, training preset embedded-NAME
    signers: int = 44  # synthetic signers of the landmark-only data set (seed 0; 28/7/9 split)
    mix_signers: int = 0  # rendered-clip signers (seed 2) read by MediaPipe, added to training; 0: none
    check_signers: int = 3  # unseen rendered signers (seed 1) of the transfer check; 0: no check
    epochs: int | None = None  # maximum training epochs (None: the preset's, 30)
    threads: int = 1  # torch CPU threads (more thrash on a shared CPU; docs/training.md)
    workers: int = 1  # MediaPipe extraction processes
    real: tuple[str, ...] | None = None  # converted real data sets added to training (None:
    #   the shipped checkpoint's, REAL_DATA[name]; () trains on synthetic signing only)
    noise: str | None = None  # tracking-noise preset of the synthetic data set (None: the
    #   shipped checkpoint's, SYNTH_NOISE[name])
    seeds: tuple[int, ...] | None = None  # training seeds; the best validation top-1 is kept
    #   (None: the shipped checkpoint's, TRAIN_SEEDS[name])
    real_hands: tuple[str, ...] = ()  # converted real data sets (train splits) whose hands
    #   sign a second copy of the synthetic data set (signvla synth --real-hands); (): none

    def __post_init__(self) -> None:
        if self.name not in ("commands", "alphabet"):
            raise InputError(f"unknown isolated-sign recipe {self.name!r}; choose one of: "
                             f"commands, alphabet")
        if self.real is None:
            object.__setattr__(self, "real", REAL_DATA[self.name])
        if self.noise is None:
            object.__setattr__(self, "noise", SYNTH_NOISE[self.name])
        if self.seeds is None:
            object.__setattr__(self, "seeds", TRAIN_SEEDS[self.name])
        object.__setattr__(self, "seeds", tuple(self.seeds))
        object.__setattr__(self, "real_hands", tuple(str(d) for d in self.real_hands))
        if not self.seeds or any(not isinstance(x, int) or isinstance(x, bool) or x < 0
                                 for x in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise InputError(f"EmbeddedRecipe.seeds must be distinct integers >= 0, got "
                             f"{self.seeds!r}")
        from signvla.data.synth.variation import get_noise

        try:
            get_noise(self.noise)
        except KeyError as exc:  # the registry's own line, which lists the choices
            raise InputError(exc.args[0]) from None
        _positive("EmbeddedRecipe", epochs=self.epochs, workers=self.workers)
        _threads("EmbeddedRecipe", self.threads)
        for field_name in ("signers", "mix_signers", "check_signers"):
            v = getattr(self, field_name)
            least = 3 if field_name == "signers" else 0
            if not isinstance(v, int) or v < least or 0 < v < 3:
                raise InputError(f"EmbeddedRecipe.{field_name} must be 0 or >= 3 (signer-disjoint "
                                 f"splits need 3 signers), got {v!r}")

    @property
    def vocab(self) -> str:
        return RECIPES[self.name][0]

    @property
    def synth_dir(self) -> str:
        """The synthetic data set's folder name in the work folder (the noise preset in the
        name when it is not the plain "mediapipe", so an older set is not resumed into)."""
        return f"synth-{self.vocab}" + ("" if self.noise == "mediapipe" else f"-{self.noise}")

    def smoke(self) -> EmbeddedRecipe:
        """The same steps at tiny sizes: 3 signers, one epoch, no real data (which a fresh
        machine does not have; the rendered steps stay as configured: they render every gloss
        of 3 signers, minutes on a CPU)."""
        return replace(self, signers=3, epochs=1, real=(), seeds=self.seeds[:1])

    def check_real(self) -> None:
        from signvla.data.synth.dataset import check_real_hands

        check_real_sets(self.real or ())
        check_real_hands(self.real_hands, video=False)


def check_real_sets(dirs: tuple[str, ...]) -> None:
    """Every real data set is there (before any work starts), else one line that says how to
    bring it in, or to train without it."""
    for d in dirs:
        if not (Path(d) / "splits.csv").is_file():
            raise InputError(f"real data set {d} not found (no splits.csv): bring the real "
                             f"sources in with scripts/real_data.sh (docs/datasets.md), or "
                             f"--no-real to train on synthetic signing only")


def _rendered_set(out: Path, vocab: str, signers: int, seed: int, workers: int) -> list[dict[str, Any]]:
    """The steps that render a population of synthetic signers as video (``seed`` picks the
    population) and read it back with the real MediaPipe Hands into ``out/mediapipe``."""
    return [_run_command(["synth", "--out", str(out), "--vocab", vocab, "--signers", str(signers),
                          "--seed", str(seed), "--video"]),
            _run_command(["extract", "--dataset", str(out), "--out", str(out / "mediapipe"),
                          "--workers", str(workers)])]


def _run_command(argv: list[str]) -> dict[str, Any]:
    """Run ``signvla ARGV`` in this process (its own argument parser, so exactly the command a
    user would type) and stop the recipe when it reports a failure."""
    from signvla.data.extract import add_extract_args, cmd_extract
    from signvla.data.synth_cli import add_synth_args, cmd_synth
    from signvla.recognition.cli import add_evaluate_args, add_train_args, cmd_evaluate, cmd_train

    commands = {"synth": (add_synth_args, cmd_synth), "extract": (add_extract_args, cmd_extract),
                "train": (add_train_args, cmd_train),
                "evaluate": (add_evaluate_args, cmd_evaluate)}
    name, rest = argv[0], argv[1:]
    add_args, run = commands[name]
    parser = argparse.ArgumentParser(prog=f"signvla {name}")
    add_args(parser)
    line = shlex.join(["signvla", *argv])
    info(f"$ {line}")
    t0 = time.perf_counter()
    res = run(parser.parse_args(rest)) or {}
    if int(res.get("_exit_code", 0)) or res.get("ok") is False:
        raise SignVLAError(f"recipe step failed: {line}")
    return {"command": line, "seconds": round(time.perf_counter() - t0, 1), "result": res}


def _copy_atomic(src: Path, dst: Path) -> None:
    import shutil

    from signvla.files import atomic_path

    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def run_embedded(recipe: EmbeddedRecipe, work: str | Path, out: str | Path | None
                 ) -> dict[str, Any]:
    """Synthetic data set -> (rendered clips read by MediaPipe) -> train -> (transfer check on
    rendered clips of unseen signers) -> copy the checkpoint to ``out`` (None: leave it in
    ``work``)."""
    recipe.check_real()
    work = Path(work)
    v, vocab = recipe.name, recipe.vocab
    data = work / recipe.synth_dir
    steps: list[dict[str, Any]] = []
    work.mkdir(parents=True, exist_ok=True)
    # 1. landmark-only synthetic data set, signer-disjoint splits (paper-sized by default)
    steps.append(_run_command(["synth", "--out", str(data), "--vocab", vocab, "--signers",
                               str(recipe.signers), "--seed", "0", "--noise", recipe.noise]))
    extra: list[str] = []
    if recipe.real_hands:  # the same signing with real people's fingers (realhands)
        hands = work / f"{recipe.synth_dir}-realhands"
        steps.append(_run_command(["synth", "--out", str(hands), "--vocab", vocab, "--signers",
                                   str(recipe.signers), "--seed", "0", "--noise", recipe.noise,
                                   "--real-hands", *recipe.real_hands]))
        extra.append(str(hands))
    if recipe.mix_signers:
        # rendered clips of another population, run through the real MediaPipe Hands
        mix = work / f"render-train-{vocab}"
        steps += _rendered_set(mix, vocab, recipe.mix_signers, 2, recipe.workers)
        extra = [str(mix)]
    extra += [str(d) for d in recipe.real or ()]  # real public data (MIT; docs/datasets.md)
    # 2. train (resumes after a kill; a finished run is not retrained), once per seed; the
    #    best validation top-1 is kept (ties: the earlier seed)
    runs: list[tuple[float, int, Path, dict[str, Any]]] = []
    for seed in recipe.seeds:
        tag = "" if recipe.seeds == (0,) else f"-s{seed}"
        path = work / f"{vocab}{tag}.pt"
        train = ["train", "--data", str(data), *extra, "--out", str(path), "--vocab", vocab,
                 "--preset", f"embedded-{v}", "--threads", str(recipe.threads),
                 "--report", str(work / f"report-{vocab}{tag}")]
        if recipe.epochs is not None:
            train += ["--epochs", str(recipe.epochs)]
        if seed:  # seed 0 is train's default: the one-seed command reads as it always did
            train += ["--seed", str(seed)]
        steps.append(_run_command(train))
        res = steps[-1]["result"]
        runs.append((float((res.get("metrics") or {}).get("val_top1", 0.0)), seed, path, res))
    best = max(runs, key=lambda r: (r[0], -r[1]))
    ckpt, res = best[2], best[3]
    summary: dict[str, Any] = {"metrics": res.get("metrics"), "test": _scores(res.get("test"))}
    if len(runs) > 1:
        summary["seeds"] = {str(sd): round(val, 4) for val, sd, _, _ in runs}
        summary["seed"] = best[1]
        info(f"kept seed {best[1]} (validation top-1 "
             f"{', '.join(f'seed {sd}: {val:.4f}' for val, sd, _, _ in runs)})")
    # 3. transfer check: unseen signers (seed 1), rendered, landmarks from the real MediaPipe
    if recipe.check_signers:
        check = work / f"render-check-{vocab}"
        steps += _rendered_set(check, vocab, recipe.check_signers, 1, recipe.workers)
        steps.append(_run_command(["evaluate", "--data", str(check), "--split", "all",
                                   "--checkpoint", str(ckpt), "--report",
                                   str(work / f"report-render-{vocab}")]))
        summary["rendered_check"] = _scores(steps[-1]["result"])
    final = ckpt
    if out is not None and Path(out).resolve() != ckpt.resolve():
        _copy_atomic(ckpt, Path(out))
        final = Path(out)
    return {**summary, "checkpoint": str(final),
            "steps": [{k: s[k] for k in ("command", "seconds")} for s in steps]}


def _scores(res: dict | None) -> dict | None:
    if not res:
        return None
    return {k: res.get(k) for k in ("top1", "top5", "samples")}


# ---- signs (the live model) ----------------------------------------------------------------
@dataclass(frozen=True)
class RenderJob:
    """One folder of rendered SYNTHETIC streams read by the real MediaPipe Hands."""

    name: str  # folder suffix: the work folder gets LOOK+NAME (lensA, sharpA, ...)
    vocab: str  # vocabulary the random stream scripts draw from
    streams: int  # streams to render
    first_signer: int  # stream i is signed by first_signer + i % signers
    signers: int  # how many signers take turns
    seed: int  # seed of the scripts (and of the rendered streams)

    def __post_init__(self) -> None:
        _positive("RenderJob", streams=self.streams, signers=self.signers)
        if self.first_signer < 0 or self.first_signer + self.signers > 100:
            raise InputError(f"RenderJob {self.name!r}: signers {self.first_signer}.."
                             f"{self.first_signer + self.signers - 1} must lie in 0..99 (>= 100 "
                             f"are held out for evaluation)")


@dataclass(frozen=True)
class LiveRecipe:
    """The live recognizer (``signs+idle``): windows of landmark-only streams plus the windows
    of rendered streams read by MediaPipe, through the lens and pixel-sharp."""

    render: tuple[RenderJob, ...] = (  # rendered streams, once per look (64 command, 14 letter scripts)
        RenderJob("A", "commands+idle", 32, 0, 20, 11),
        RenderJob("B", "commands+idle", 32, 20, 20, 12),
        RenderJob("L", "alphabet+idle", 14, 0, 40, 14),
    )
    looks: tuple[str, ...] = ("lens", "sharp")  # each job rendered through the lens and pixel-sharp
    vocab: str = "signs+idle"  # the model's vocabulary
    streams: int = 300  # landmark-only training streams (signers 0..39)
    val_streams: int = 40  # landmark-only validation streams (signers 40..43)
    epochs: int = 12  # maximum epochs
    hidden: int = 64  # LSTM hidden units per direction
    seed: int = 0  # seed of the landmark-only streams (validation: seed + 1) and of training
    noise: str = "mediapipe"  # tracking-noise preset of the landmark-only streams
    mp_repeat: int = 2  # how many times each MediaPipe window is repeated in the training set
    lr: float = 2e-3  # peak learning rate
    init: str | None = None  # fine-tune from this checkpoint instead of a fresh model
    threads: int = 1  # torch CPU threads
    workers: int = 2  # render + MediaPipe processes (one per core on the 2-core machine)
    real: tuple[str, ...] | None = None  # converted real data sets of isolated clips added
    #   to training (:func:`~signvla.recognition.streamdata.isolated_clip_windows`; their val
    #   splits to validation); None: the shipped checkpoint's, REAL_DATA["signs"]; (): none
    real_repeat: int = 1  # how many times each real clip's windows are repeated in training
    real_full_window: bool = False  # also put each real clip at the end of a hand-less full
    #   window (isolated_clip_windows; off: it made the model repeat commits)
    mirror_p: float = 0.0  # probability that a training window is mirrored (a left-handed
    #   signer; in feature space, FeatureSpec.mirror; never LEFT/RIGHT)
    scale_max: float = 0.15  # ABS/VEL scaled by up to this about the image centre (camera
    #   distance; the commands recipe uses 0.4)
    shift_max: float = 0.05  # ABS x, y shifted by up to this image fraction (where the signer
    #   stands; the commands recipe uses 0.15)
    during: str = "skip"  # windows ending while a sign goes on: left out ("skip") or IDLE
    #   ("idle": the command expert of the live mixture; StreamWindowConfig.during)
    domain_prior: float = 0.0  # TrainConfig.domain_prior: the real clips' own class mix (real
    #   letters, YES, NO, IDLE; no real APPLE or BOOK) explains their labels in training, so
    #   "looks like a camera" is not learnt as evidence for those classes; 0 = off
    domain_mask: bool = False  # TrainConfig.domain_mask: a real window's softmax runs over only
    #   the classes real clips hold, so real hands are never taught "not BOOK"
    domain_adversarial: float = 0.0  # TrainConfig.domain_adversarial: weight of a domain
    #   critic whose reversed gradient makes each class look alike from the synthetic, rendered
    #   and real windows; 0 = off
    real_hands: tuple[str, ...] = ()  # converted real data sets (train splits) whose hands
    #   replace the fingers of a real_hands_p share of the landmark-only training streams
    #   (signvla.data.synth.realhands), so real-looking hands sign every class; (): none
    real_hands_p: float = 0.5  # share of the landmark-only training streams with real hands

    def __post_init__(self) -> None:
        if self.real is None:
            object.__setattr__(self, "real", REAL_DATA["signs"])
        _positive("LiveRecipe", streams=self.streams, val_streams=self.val_streams,
                  epochs=self.epochs, hidden=self.hidden, mp_repeat=self.mp_repeat,
                  workers=self.workers, real_repeat=self.real_repeat)
        _threads("LiveRecipe", self.threads)
        bad = [look for look in self.looks if look not in LOOKS]
        if bad:
            raise InputError(f"unknown look {bad[0]!r}; choose from: {', '.join(LOOKS)}")
        if not 0.0 <= self.mirror_p <= 1.0:
            raise InputError(f"LiveRecipe.mirror_p must be in [0, 1], got {self.mirror_p}")
        if not self.lr > 0:
            raise InputError(f"LiveRecipe.lr must be positive, got {self.lr}")
        if not (self.domain_prior >= 0 and math.isfinite(self.domain_prior)):
            raise InputError(f"LiveRecipe.domain_prior must be a number >= 0, got "
                             f"{self.domain_prior}")
        if not (self.domain_adversarial >= 0 and math.isfinite(self.domain_adversarial)):
            raise InputError(f"LiveRecipe.domain_adversarial must be a number >= 0, got "
                             f"{self.domain_adversarial}")
        if not 0.0 <= self.scale_max < 1.0:
            raise InputError(f"LiveRecipe.scale_max must be in [0, 1), got {self.scale_max}")
        if self.shift_max < 0:
            raise InputError(f"LiveRecipe.shift_max must be >= 0, got {self.shift_max}")
        object.__setattr__(self, "real_hands", tuple(str(d) for d in self.real_hands))
        if not 0.0 < self.real_hands_p <= 1.0:
            raise InputError(f"LiveRecipe.real_hands_p must be in (0, 1], got {self.real_hands_p}")
        from signvla.recognition.streamdata import DURING

        if self.during not in DURING:
            raise InputError(f"LiveRecipe.during must be one of {', '.join(DURING)}, got "
                             f"{self.during!r}")

    def window_config(self):
        """How training windows are cut from the streams and labelled."""
        from signvla.recognition.streamdata import StreamWindowConfig

        return StreamWindowConfig(idle_stride=6, sign_stride=2, during=self.during)

    def train_config(self):
        from signvla.recognition.augment import AugmentConfig
        from signvla.recognition.train import TrainConfig

        # No temporal crops: a window's end is what its label is about.
        aug = AugmentConfig(crop_p=0.0, mirror_p=self.mirror_p, swap_p=0.1, hand_drop_p=0.2,
                            scale_max=self.scale_max, shift_max=self.shift_max)
        return TrainConfig(hidden=self.hidden, epochs=self.epochs, patience=4, augment=aug,
                           seed=self.seed, lr=self.lr, threads=self.threads,
                           domain_prior=self.domain_prior, domain_mask=self.domain_mask,
                           domain_adversarial=self.domain_adversarial)

    def data_id(self, n_mp_dirs: int) -> str:
        """The training data's identity (a resume must match it). "-mpval0": the id format of
        the script this recipe replaced (no MediaPipe validation streams), kept so the shipped
        checkpoint's id and old resume files still match."""
        real = (f"-real{len(self.real)}x{self.real_repeat}{'f' if self.real_full_window else ''}"
                if self.real else "")
        during = "" if self.during == "skip" else f"-during-{self.during}"
        hands = (f"-hands{len(self.real_hands)}x{self.real_hands_p:g}" if self.real_hands
                 else "")
        return (f"live-{self.vocab}-{self.streams}-{self.val_streams}-{self.seed}-{self.noise}"
                f"-mp{n_mp_dirs}x{self.mp_repeat}-mpval0{real}{during}{hands}")

    def mp_dirs(self, work: str | Path) -> list[Path]:
        """The rendered-stream folders, look by look (lensA lensB lensL sharpA ...)."""
        return [Path(work) / f"{look}{job.name}" for look in self.looks for job in self.render]

    def smoke(self) -> LiveRecipe:
        """The same steps at tiny sizes: one rendered stream (~a minute on a busy CPU), four
        landmark-only training streams, one epoch."""
        return replace(self, render=(replace(self.render[0], streams=1),), looks=self.looks[:1],
                       streams=4, val_streams=2, epochs=1, workers=1, real=())

    def check_real(self) -> None:
        from signvla.data.synth.dataset import check_real_hands

        check_real_sets(self.real or ())
        check_real_hands(self.real_hands, video=False)


def _render_job(folder: str, job: RenderJob, optics: bool) -> int:
    import os

    from signvla.recognition.streamdata import render_mp_streams
    from signvla.vocab import get_vocabulary

    os.environ.setdefault("SIGNVLA_NO_PROGRESS", "1")
    return len(render_mp_streams(folder, get_vocabulary(job.vocab), job.streams,
                                 job.first_signer, job.signers, job.seed, optics=optics))


def render_live_streams(recipe: LiveRecipe, work: str | Path) -> list[Path]:
    """Every (look, job) folder of rendered streams, ``recipe.workers`` at a time (each stream
    is a pure function of its job and index, so the order of the work changes nothing)."""
    todo = [(str(d), job, LOOKS[look]) for d, (look, job) in
            zip(recipe.mp_dirs(work), [(lk, j) for lk in recipe.looks for j in recipe.render],
                strict=True)]
    if recipe.workers <= 1:
        for args in todo:
            _render_job(*args)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(recipe.workers, len(todo)),
                                 mp_context=mp.get_context("spawn")) as pool:
            for f in [pool.submit(_render_job, *args) for args in todo]:
                f.result()
    return recipe.mp_dirs(work)


def train_live(recipe: LiveRecipe, out: str | Path, mp_dirs: list[Path] | None = None):
    """Train the live recognizer on windows labelled the way the stability buffer needs them
    (a sign right after it ends, IDLE otherwise; :mod:`signvla.recognition.streamdata`), cut
    from landmark-only streams and from the rendered streams in ``mp_dirs``. Resumes after a
    kill (:func:`signvla.recognition.train.fit`)."""
    from signvla.recognition.data import load_clips, merge_clips, open_dataset, with_domain
    from signvla.recognition.streamdata import (
        build_stream_clipset,
        isolated_clip_windows,
        mediapipe_stream_clipset,
    )
    from signvla.recognition.train import fit
    from signvla.vocab import get_vocabulary

    r = recipe
    mp_dirs = list(mp_dirs or [])
    vocab = get_vocabulary(r.vocab)
    wcfg = r.window_config()
    r.check_real()
    bank = None
    if r.real_hands:
        from signvla.data.synth.realhands import HandBank

        bank = HandBank.from_datasets(r.real_hands)
        info(f"real hands: {bank.describe()} for {r.real_hands_p:.0%} of the training streams")
    train = build_stream_clipset(vocab, r.streams, list(LIVE_TRAIN_SIGNERS), seed=r.seed,
                                 noise=r.noise, config=wcfg, desc="train streams",
                                 real_hands=bank, real_hands_p=r.real_hands_p)
    train = with_domain(train, "synthetic")
    val = build_stream_clipset(vocab, r.val_streams, list(LIVE_VAL_SIGNERS), seed=r.seed + 1,
                               noise=r.noise, config=wcfg, split="val", desc="val streams")
    if mp_dirs:
        mp = with_domain(mediapipe_stream_clipset(vocab, mp_dirs, config=wcfg), "rendered")
        info(f"{len(mp)} windows from {len(mp_dirs)} MediaPipe stream folder(s), x{r.mp_repeat}")
        train = merge_clips([train] + [mp] * r.mp_repeat)
    for d in r.real or ():  # real signers' isolated clips (MIT; docs/datasets.md)
        ds = open_dataset(d)
        real = with_domain(isolated_clip_windows(load_clips(ds, "train", vocab,
                                                            desc=f"real {d}"), wcfg,
                                                 full_window=r.real_full_window), "real")
        info(f"{len(real)} windows from the real data set {d}, x{r.real_repeat}")
        train = merge_clips([train] + [real] * r.real_repeat)
        if ds.split("val"):
            val = merge_clips([val, load_clips(ds, "val", vocab, desc=f"real {d} (val)")])
    info(f"{len(train)} training windows, {len(val)} validation windows")
    meta: dict[str, Any] = {"synthetic": True, "live": True, "streams": r.streams,
                            "window_labels": asdict(wcfg), "noise": r.noise,
                            "recipe": "signvla recipe signs",
                            "mediapipe_streams": [str(d) for d in mp_dirs],
                            "real_data": list(r.real or ())}
    if r.real_hands:
        meta["real_hands"] = {"data": list(r.real_hands), "share": r.real_hands_p}
    if r.init:
        meta["fine_tuned_from"] = str(r.init)
    return fit(train, val, vocab, r.train_config(), out, data_id=r.data_id(len(mp_dirs)),
               meta=meta, init=r.init, replace_finished=True)


def run_live(recipe: LiveRecipe, work: str | Path, out: str | Path) -> dict[str, Any]:
    """Rendered streams read by MediaPipe -> train the live model into ``out``."""
    recipe.check_real()  # before the render's minutes
    t0 = time.perf_counter()
    mp_dirs = render_live_streams(recipe, work)
    t1 = time.perf_counter()
    res = train_live(recipe, out, mp_dirs)
    return {"metrics": res.metrics, "checkpoint": str(out),
            "steps": [{"step": "render", "folders": [str(d) for d in mp_dirs],
                       "seconds": round(t1 - t0, 1)},
                      {"step": "train", "seconds": round(time.perf_counter() - t1, 1)}]}


# ---- the command ---------------------------------------------------------------------------
def add_recipe_args(p: argparse.ArgumentParser) -> None:
    listing = "; ".join(f"{n} ({v}.pt): {h}" for n, (v, h) in RECIPES.items())
    p.add_argument("name", metavar="NAME", choices=list(RECIPES),
                   help=f"which shipped checkpoint to rebuild: {listing}")
    p.add_argument("--work", metavar="DIR",
                   help="folder for intermediate data, rendered streams, reports and resume "
                        "files (default: runs/embedded for commands/alphabet, runs/live4 for "
                        "signs; with --smoke the same name + '-smoke')")
    p.add_argument("--out", metavar="CKPT",
                   help="where the checkpoint goes (default: the shipped file in "
                        "signvla/assets/checkpoints/; with --smoke: WORK/VOCAB.pt)")
    p.add_argument("--smoke", action="store_true",
                   help="run every step at tiny sizes (a few clips, one epoch) to check the "
                        "recipe still works; the checkpoint stays in WORK unless --out is given")
    p.add_argument("--epochs", type=int, help="maximum training epochs (default: the recipe's)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--workers", type=int,
                   help="MediaPipe processes (default: 1; signs: 2, rendering two jobs at once)")
    p.add_argument("--real", action="append", metavar="DIR",
                   help="also train on this converted real data set (repeat for several; "
                        "default: the shipped checkpoint's, made by scripts/real_data.sh: "
                        + "; ".join(f"{n}: {', '.join(d) or 'none'}" for n, d in REAL_DATA.items())
                        + ")")
    p.add_argument("--no-real", action="store_true",
                   help="train on synthetic signing only")
    p.add_argument("--real-hands", action="append", metavar="DIR",
                   help="real people's fingers on synthetic signing: the hands of this converted "
                        "real data set's train split (repeat for several) replace the synthetic "
                        "ones, in a second copy of the synthetic set (commands, alphabet) or in "
                        "a share of the landmark-only streams (signs; --real-hands-p)")
    g = p.add_argument_group("commands and alphabet only")
    g.add_argument("--mix-signers", type=int, metavar="N",
                   help="also train on MediaPipe landmarks of rendered clips of N more signers "
                        "(seed 2; default 0 = landmark-only, as the shipped models)")
    g.add_argument("--check-signers", type=int, metavar="N",
                   help="transfer check on rendered clips of N unseen signers (seed 1) read by "
                        "MediaPipe (default 3; 0 skips it; with --smoke default 0)")
    g.add_argument("--seeds", metavar="S,S,...",
                   help="training seeds; with several, the best validation top-1 is kept "
                        "(default: " + "; ".join(f"{n}: {','.join(map(str, sd))}"
                                                  for n, sd in TRAIN_SEEDS.items()) + ")")
    g = p.add_argument_group("signs only")
    g.add_argument("--init", metavar="CKPT",
                   help="fine-tune from this checkpoint instead of training a fresh model")
    g.add_argument("--lr", type=float, help="peak learning rate (default 2e-3)")
    g.add_argument("--domain-prior", type=float, metavar="TAU",
                   help="per-domain logit adjustment of the real clips' class mix in training "
                        "(TrainConfig.domain_prior; default 0 = off)")
    g.add_argument("--domain-mask", action="store_true", default=None,
                   help="each real window's softmax over only the classes the real clips hold "
                        "(TrainConfig.domain_mask; default off)")
    g.add_argument("--domain-adversarial", type=float, metavar="W",
                   help="weight of a class-conditional domain critic whose reversed gradient "
                        "makes each class look alike from synthetic, rendered and real windows "
                        "(TrainConfig.domain_adversarial; default 0 = off)")
    g.add_argument("--real-hands-p", type=float, metavar="P",
                   help="with --real-hands: the share of landmark-only training streams that "
                        "get real fingers (default 0.5)")


def recipe_from_args(args: argparse.Namespace) -> EmbeddedRecipe | LiveRecipe:
    """The recipe the flags describe (full size, or its smoke version)."""
    name = args.name
    if args.real and args.no_real:
        raise InputError("--real and --no-real exclude each other")
    # the flags every recipe takes (None: the recipe's own value)
    common = {"epochs": args.epochs, "threads": args.threads, "workers": args.workers,
              "real": () if args.no_real else (tuple(args.real) if args.real else None),
              "real_hands": tuple(args.real_hands) if args.real_hands else None}
    if name == "signs":
        wrong = [f for f, v in (("--mix-signers", args.mix_signers),
                                ("--check-signers", args.check_signers),
                                ("--seeds", args.seeds)) if v is not None]
        if wrong:
            raise InputError(f"{wrong[0]} applies to the commands and alphabet recipes, not "
                             f"{name!r}")
        if args.init is not None:  # before any rendering: the fine-tune's start must load
            from signvla.recognition.predict import load_recognizer

            load_recognizer(args.init, threads=1)
        live = LiveRecipe()
        live = live.smoke() if args.smoke else live
        over = {**common, "lr": args.lr, "init": args.init, "domain_prior": args.domain_prior,
                "domain_mask": args.domain_mask, "real_hands_p": args.real_hands_p,
                "domain_adversarial": args.domain_adversarial}
        return replace(live, **{k: v for k, v in over.items() if v is not None})
    wrong = [f for f, v in (("--init", args.init), ("--lr", args.lr),
                            ("--domain-prior", args.domain_prior),
                            ("--domain-mask", args.domain_mask),
                            ("--domain-adversarial", args.domain_adversarial),
                            ("--real-hands-p", args.real_hands_p)) if v is not None]
    if wrong:
        raise InputError(f"{wrong[0]} applies to the signs recipe, not {name!r}")
    rec = EmbeddedRecipe(name)
    if args.smoke:
        rec = replace(rec.smoke(), check_signers=0)
    over = {**common, "mix_signers": args.mix_signers, "check_signers": args.check_signers,
            "seeds": None if args.seeds is None else _parse_seeds(args.seeds)}
    return replace(rec, **{k: v for k, v in over.items() if v is not None})


def _parse_seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--seeds {text!r}: write integers separated by commas, e.g. 0,1,2") from None


def cmd_recipe(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.recognition.predict import embedded_dir

    recipe = recipe_from_args(args)
    vocab = RECIPES[args.name][0]
    work = Path(args.work or DEFAULT_WORK[args.name] + ("-smoke" if args.smoke else ""))
    out: Path | None = Path(args.out) if args.out else None
    if out is None and not args.smoke:
        out = embedded_dir() / f"{vocab}.pt"
    real = getattr(recipe, "real", ()) or ()  # run_embedded checks it before any work
    info(f"recipe {args.name}{' (smoke: tiny sizes)' if args.smoke else ''}: {vocab} from "
         f"SYNTHETIC signing{' + real data ' + ', '.join(real) if real else ''}; work folder "
         f"{work}")
    t0 = time.perf_counter()
    if isinstance(recipe, LiveRecipe):
        res = run_live(recipe, work, out if out is not None else work / f"{vocab}.pt")
    else:
        res = run_embedded(recipe, work, out)
    seconds = time.perf_counter() - t0
    info(f"recipe {args.name}: {res['checkpoint']} ({seconds:.0f} s)")
    return {"ok": True, "recipe": args.name, "smoke": bool(args.smoke), "work": str(work),
            "config": asdict(recipe), "seconds": round(seconds, 1), **res}
