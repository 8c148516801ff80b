"""Synthetic-signer data sets in the dataset contract (splits.csv + landmark files + videos).

Layout of ``DIR``::

    splits.csv                    ASL Citizen columns + split + Landmarks file (signer-disjoint)
    synth.json                    the generation config and lexicon fingerprint (a resume
                                  must match both) and counts
    landmarks/<signer>/<GLOSS>-<rep>.npz   LandmarkSequence (meta: gloss, signer, seed, synthetic)
    videos/<signer>/<GLOSS>-<rep>.mp4      with --video: the rendered clip of the same sample

Jobs resume: samples whose files exist and load are kept, so an interrupted run continues where
it stopped. Every file is written atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

from signvla.data.dataset import Sample, assign_signer_splits, write_splits
from signvla.errors import InputError
from signvla.files import atomic_write_text
from signvla.landmarks.sequence import LandmarkSequence
from signvla.vocab import VOCABULARIES

# 44 signers x 33 signs x 1 rep, split 28/7/9 signers by assign_signer_splits, gives
# 924/231/297 samples: the nearest signer-disjoint split to the paper's 921/224/288.
DEFAULT_SIGNERS = 44
DEFAULT_REPS = 1


@dataclass(frozen=True)
class SynthConfig:
    """What a synthetic data set is generated from (stored in synth.json)."""

    vocab: str = "commands"  # vocabulary name (signvla.vocab.VOCABULARIES)
    signers: int = DEFAULT_SIGNERS  # number of synthetic signers (split disjointly)
    reps: int = DEFAULT_REPS  # repetitions of every gloss per signer
    seed: int = 0  # population and sample seed
    video: bool = False  # also render MP4 clips
    noise: str = "mediapipe"  # tracking-noise preset of the landmark files (none = exact)
    width: int = 640  # rendered/projected image width
    height: int = 480  # rendered/projected image height
    real_hands: tuple[str, ...] = ()  # converted real data sets whose train-split hands replace
    #   the synthetic fingers (signvla.data.synth.realhands); () keeps the synthetic hands
    real_hands_p: float = 1.0  # fraction of the clips that get real hands (the rest keep theirs)

    def __post_init__(self) -> None:
        if self.vocab not in VOCABULARIES:
            raise InputError(f"unknown vocabulary {self.vocab!r}; choose one of: {', '.join(VOCABULARIES)}")
        if self.signers < 3:
            raise InputError(f"--signers {self.signers}: need at least 3 for signer-disjoint splits")
        if self.reps < 1:
            raise InputError(f"--reps {self.reps} must be >= 1")
        if self.seed < 0:
            raise InputError(f"--seed {self.seed} must be >= 0")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise InputError(f"--size {self.width}x{self.height}: each side must be in 16..4096")
        object.__setattr__(self, "real_hands", tuple(str(d) for d in self.real_hands))
        if not 0.0 < self.real_hands_p <= 1.0:
            raise InputError(f"--real-hands-p {self.real_hands_p} must lie in (0, 1]")
        check_real_hands(self.real_hands, self.video)
        from signvla.data.synth.variation import NOISE_PRESETS

        if self.noise not in NOISE_PRESETS:
            raise InputError(f"unknown noise preset {self.noise!r}; choose one of: {', '.join(NOISE_PRESETS)}")
        from signvla.data.synth.lexicon import get_sign
        from signvla.vocab import get_vocabulary

        for g in get_vocabulary(self.vocab).glosses:  # a vocabulary the signer cannot sign
            try:
                get_sign(g)
            except KeyError as exc:
                raise InputError(f"vocabulary {self.vocab!r}: {exc.args[0]}") from None


def check_real_hands(dirs: tuple[str, ...], video: bool) -> None:
    """``--real-hands`` folders are converted data sets, and real fingers go on landmark files
    only (one named error before any work)."""
    if dirs and video:
        raise InputError("--real-hands changes the landmark files only; it cannot go with "
                         "--video (the rendered hands would not be the landmarks' hands)")
    for d in dirs:
        if not (Path(d) / "splits.csv").is_file():
            raise InputError(f"--real-hands {d}: not a converted data set (no splits.csv); "
                             f"bring the real sources in with scripts/real_data.sh "
                             f"(docs/datasets.md)")


def _loads_ok(path: Path) -> int | None:
    """The frame count of a readable landmark file, else None."""
    try:
        return len(LandmarkSequence.load(path))
    except InputError:
        return None


def _video_ok(path: Path, frames: int | None) -> bool:
    """A rendered clip a resume may keep: it opens and declares the landmark file's frames (a
    file cut short by a kill or a full disk does not)."""
    if frames is None or not path.is_file():
        return False
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        return cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames
    finally:
        cap.release()


def generate_dataset(out: str | os.PathLike, config: SynthConfig,
                     progress: Callable[[Iterable], Iterable] | None = None) -> dict:
    """Write (or resume) a synthetic data set; returns counts per split."""
    from signvla.data.synth.generate import generate_performance, ground_truth, sample_rng
    from signvla.data.synth.lexicon import check_lexicon, lexicon_digest
    from signvla.data.synth.variation import apply_tracking_noise, get_noise, make_signer

    root = Path(out)
    manifest = root / "synth.json"
    cfg = asdict(config)
    if not config.real_hands:  # a set without real hands keeps the fingerprint it always had
        del cfg["real_hands"], cfg["real_hands_p"]
    else:
        cfg["real_hands"] = list(config.real_hands)
    lexicon = lexicon_digest()
    if manifest.is_file():
        try:
            meta = json.loads(manifest.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"{manifest} is corrupt ({exc}); remove it or pick another --out") from None
        old = meta.get("config", {})
        diff = {k: (old.get(k), v) for k, v in cfg.items() if old.get(k) != v}
        if diff and not meta.get("complete") and not any(
                p.is_file() for sub in ("landmarks", "videos") if (root / sub).is_dir()
                for p in (root / sub).rglob("*")):
            diff = {}  # a run that stopped before its first clip left nothing to keep
        if diff:
            raise InputError(f"{root} holds a synthetic data set made with other settings "
                             f"{ {k: a for k, (a, _) in diff.items()} }; use those settings to "
                             f"resume, or another --out")
        check_lexicon(meta.get("lexicon"), f"synthetic data set {root}",
                      "remove it or pick another --out")
        lexicon = meta.get("lexicon")  # an unfingerprinted set stays so (and keeps warning)
    elif (root / "splits.csv").exists():
        raise InputError(f"{root} already holds a data set that was not made by 'signvla synth'; "
                         f"choose an empty --out")
    atomic_write_text(manifest, json.dumps({"config": cfg, "lexicon": lexicon, "synthetic": True,
                                            "complete": False}, indent=1))

    from signvla.vocab import get_vocabulary

    glosses = get_vocabulary(config.vocab).glosses
    signers = [make_signer(i, config.seed, config.width, config.height) for i in range(config.signers)]
    split_of = assign_signer_splits([s.signer_id for s in signers], seed=config.seed)
    noise = get_noise(config.noise)
    bank = None
    if config.real_hands:
        from signvla.console import info
        from signvla.data.synth.realhands import HandBank

        bank = HandBank.from_datasets(config.real_hands)
        info(f"real hands: {bank.describe()} for {config.real_hands_p:.0%} of the clips")
    samples: list[Sample] = []
    made = kept = 0
    jobs = [(s, g, r) for s in signers for g in glosses for r in range(config.reps)]
    it = progress(jobs) if progress else jobs
    renderer = None
    try:
        for signer, gloss, rep in it:
            name = f"{gloss}-{rep}"
            lm_rel = f"landmarks/{signer.signer_id}/{name}.npz"
            vid_rel = f"videos/{signer.signer_id}/{name}.mp4" if config.video else ""
            lm_path, vid_path = root / lm_rel, root / vid_rel
            n = _loads_ok(lm_path) if lm_path.is_file() else None
            done = n is not None and (not config.video or _video_ok(vid_path, n))
            if not done:
                perf = generate_performance(gloss, signer, config.seed, rep)
                seq = ground_truth(perf, {"gloss": gloss, "seed": config.seed, "rep": rep,
                                          "noise": config.noise})
                if bank is not None:
                    from signvla.data.synth.realhands import transplant_hands

                    rng = sample_rng(signer, gloss, rep, "real-hands")
                    if rng.random() < config.real_hands_p:
                        seq, _ = transplant_hands(seq, bank, rng)
                if config.noise != "none":
                    lm, pr, wd, sc = apply_tracking_noise(
                        seq.landmarks, seq.present, seq.world, noise,
                        sample_rng(signer, gloss, rep, "noise"))
                    seq = LandmarkSequence(lm, pr, sc, wd, seq.fps, seq.source,
                                           f"{seq.extractor} + tracking noise", seq.image_size, seq.meta)
                if config.video:
                    from signvla.data.synth.render import HandRenderer
                    from signvla.data.synth.streams import write_mp4

                    if renderer is None or renderer.signer.signer_id != signer.signer_id:
                        if renderer is not None:
                            renderer.close()
                        renderer = HandRenderer(signer)
                    frames = renderer.render(perf, rng=sample_rng(signer, gloss, rep, "render"))
                    write_mp4(frames, vid_path, fps=perf.fps)
                seq.save(lm_path)
                made += 1
            else:
                kept += 1
            samples.append(Sample(participant=signer.signer_id, video=vid_rel, gloss=gloss,
                                  split=split_of[signer.signer_id], landmarks=lm_rel))
    finally:
        if renderer is not None:
            renderer.close()
    write_splits(root, samples)
    counts = {sp: sum(1 for s in samples if s.split == sp) for sp in ("train", "val", "test")}
    signer_table = {s.signer_id: {"split": split_of[s.signer_id], "left_handed": s.left_handed}
                    for s in signers}
    atomic_write_text(manifest, json.dumps({"config": cfg, "lexicon": lexicon, "synthetic": True,
                                            "complete": True, "counts": counts,
                                            "glosses": list(glosses), "signers": signer_table},
                                           indent=1))
    return {"out": str(root), "samples": len(samples), "generated": made, "kept": kept,
            "counts": counts, "signers": len(signers), "glosses": len(glosses),
            "video": config.video, "synthetic": True}
