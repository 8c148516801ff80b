"""Dataset splits -> feature clips and labels, for training and evaluation.

Reads only the dataset contract (``splits.csv`` + landmark ``.npz`` files) and computes the
features with the FeatureSpec the model uses; a missing or corrupt clip is named, with all the
others that are also bad, before anything trains.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from signvla.console import info, progress, warn
from signvla.data.dataset import UNREADABLE, Sample, SignDataset
from signvla.errors import InputError
from signvla.features import FEATURES_V1, FeatureSpec
from signvla.vocab import VOCABULARIES, Vocabulary, get_vocabulary


@dataclass
class ClipSet:
    """Feature clips of one split, with labels in a vocabulary's order."""

    features: list[np.ndarray]  # per clip (n_frames, D) float32
    labels: np.ndarray  # (N,) int64 class indices
    samples: list[Sample]  # the rows they came from
    mirrored: list[np.ndarray | None] = field(default_factory=list)  # features of mirrored clips
    cores: list[tuple[int, int] | None] = field(default_factory=list)  # sign frames, if known
    domains: list[str] = field(default_factory=list)  # where each clip comes from ("real",
    #   "synthetic", ...; TrainConfig.domain_prior); empty: all from one unnamed domain

    def __len__(self) -> int:
        return len(self.features)

    @property
    def glosses(self) -> list[str]:
        return [s.gloss for s in self.samples]


def resolve_vocab(ds: SignDataset | list[SignDataset], name: str | None) -> Vocabulary:
    """The vocabulary to train with: a registered name, or "auto" = the data set's glosses.

    "auto" picks a registered vocabulary when the data's glosses are exactly one of them (so the
    class order is the canonical one), else a custom vocabulary of the sorted glosses."""
    if name and name != "auto":
        return get_vocabulary(name)
    dss = ds if isinstance(ds, list) else [ds]
    glosses = {g for d in dss for g in d.glosses()}
    if not glosses:
        raise InputError(f"data set {', '.join(str(d.root) for d in dss)} has no samples")
    for vname, vg in VOCABULARIES.items():
        if set(vg) == glosses:
            return get_vocabulary(vname)
    return Vocabulary(name=f"custom-{len(glosses)}", glosses=tuple(sorted(glosses)))


def load_clips(ds: SignDataset, split: str, vocab: Vocabulary, spec: FeatureSpec = FEATURES_V1,
               mirror: bool = False, desc: str | None = None) -> ClipSet:
    """Features of every sample of ``split`` whose gloss is in ``vocab``.

    Samples of other glosses are skipped with one warning that counts them; unreadable landmark
    files are all collected and reported together (nothing is half-loaded silently)."""
    ds = require_landmarks(ds)
    rows = ds.split(split)
    keep = [s for s in rows if s.gloss in vocab]
    skipped = len(rows) - len(keep)
    if skipped:
        other = sorted({s.gloss for s in rows if s.gloss not in vocab})
        warn(f"{split}: skipped {skipped} samples of {len(other)} glosses outside vocabulary "
             f"{vocab.name!r} ({', '.join(other[:8])}{', ...' if len(other) > 8 else ''})")
    feats: list[np.ndarray] = []
    mirrored: list[np.ndarray | None] = []
    cores: list[tuple[int, int] | None] = []
    bad: list[str] = []
    for s in progress(keep, total=len(keep), desc=desc or f"features {split}"):
        try:
            seq = ds.load(s)
            f = spec.compute(seq)
            if len(f) == 0:
                raise InputError("clip has 0 frames")
            feats.append(f)
            mirrored.append(spec.compute(seq.mirrored()) if mirror else None)
            cores.append(sign_core(seq, s.gloss))
        except InputError as exc:
            bad.append(f"{s.landmarks or s.video}: {exc}")
    if bad:
        raise InputError(f"{len(bad)} unreadable clips in {ds.root} ({split}): "
                         + "; ".join(bad[:5]) + (" ..." if len(bad) > 5 else ""))
    labels = np.array([vocab.index(s.gloss) for s in keep], np.int64)
    return ClipSet(feats, labels, keep, mirrored, cores)


def sign_core(seq, gloss: str) -> tuple[int, int] | None:
    """Frames (start, stop) of the sign itself when the clip's meta records its segments (the
    synthetic signer does: ``meta["segments"] = [{"gloss", "start", "end"}, ...]``)."""
    segs = seq.meta.get("segments") if isinstance(seq.meta, dict) else None
    if not isinstance(segs, list):
        return None
    for seg in segs:
        if isinstance(seg, dict) and str(seg.get("gloss", "")).upper() == gloss.upper():
            try:
                a, b = int(seg["start"]), int(seg["end"])
            except (KeyError, TypeError, ValueError):
                return None
            if 0 <= a < b <= len(seq):
                return a, b
    return None


def merge_clips(parts: list[ClipSet]) -> ClipSet:
    """One ClipSet from several (training on more than one data set at once)."""
    if len(parts) == 1:
        return parts[0]
    return ClipSet(
        features=[f for p in parts for f in p.features],
        labels=np.concatenate([p.labels for p in parts]) if parts else np.zeros(0, np.int64),
        samples=[s for p in parts for s in p.samples],
        mirrored=[m for p in parts for m in (p.mirrored or [None] * len(p))],
        cores=[c for p in parts for c in (p.cores or [None] * len(p))],
        domains=([d for p in parts for d in (p.domains or [""] * len(p))]
                 if any(p.domains for p in parts) else []))


def with_domain(clips: ClipSet, domain: str) -> ClipSet:
    """The same clips, all marked as coming from ``domain`` (TrainConfig.domain_prior)."""
    return replace(clips, domains=[domain] * len(clips))


def generation_record(ds: SignDataset) -> dict | None:
    """What a ``signvla synth`` data set was generated from (its synth.json: the config, e.g.
    the noise preset, and the lexicon fingerprint), for checkpoint headers; None for other
    data sets."""
    import json

    path = Path(ds.root) / "synth.json"
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path} is unreadable ({exc}); regenerate the data set") from None
    return {"config": meta.get("config"), "lexicon": meta.get("lexicon")}


def is_synthetic(ds: SignDataset) -> bool:
    """Whether a data set is synthetic: made by ``signvla synth`` (synth.json) or its clips say
    so in their meta (``synthetic: true``). Reports carry the flag so a number on synthetic
    data is never mistaken for one on real signers."""
    if (Path(ds.root) / "synth.json").is_file():
        return True
    for s in ds.samples[:3]:
        try:
            if ds.load(s).meta.get("synthetic"):
                return True
        except InputError:
            continue
    return False


def dataset_fingerprint(ds: SignDataset) -> str:
    """A short hash of ``splits.csv`` and, for a ``signvla synth`` set, of what it was generated
    from (:func:`generation_record`: two synthetic sets with other noise presets or lexicons
    list the same samples); a resume file checks it resumes on the same data."""
    import json

    p = Path(ds.root) / "splits.csv"
    h = hashlib.sha256(p.read_bytes() if p.is_file() else b"")
    made = generation_record(ds)
    if made is not None:
        h.update(json.dumps(made, sort_keys=True).encode())
    return h.hexdigest()[:16]


def require_landmarks(ds: SignDataset) -> SignDataset:
    """The data set's clips that have landmarks. A video data set not (fully) extracted is one
    line naming the command that fixes it, before any work; the clips the extraction could not
    read (corrupt or unsupported videos) are left out with one warning that names the first."""
    missing = [s for s in ds.samples if not s.landmarks]
    if not missing:
        return ds
    failed = ds.unreadable_videos()
    never = [s for s in missing if s.video not in failed]
    if never:
        raise InputError(f"{len(never)} of {len(ds.samples)} clips of {ds.root} have no "
                         f"landmark file yet (first: {never[0].video}); run 'signvla extract "
                         f"--dataset {ds.root}' first (it resumes)")
    first = missing[0].video
    warn(f"{ds.root}: {len(missing)} of {len(ds.samples)} clips left out: their videos could "
         f"not be read by 'signvla extract' (first: {first}: {failed[first]}; all in "
         f"{ds.root / UNREADABLE})")
    return ds.with_samples(s for s in ds.samples if s.landmarks)


def open_dataset(path: str | os.PathLike, require_disjoint: bool = False) -> SignDataset:
    ds = require_landmarks(SignDataset.open(path))
    try:
        ds.check_signer_disjoint()
    except InputError as exc:
        if require_disjoint:
            raise
        warn(f"{path}: {exc} (results are not signer-independent)")
    info(f"data set {path}: {len(ds)} samples, {len(ds.glosses())} glosses, "
         f"signers train/val/test {len(ds.signers('train'))}/{len(ds.signers('val'))}/"
         f"{len(ds.signers('test'))}")
    return ds


__all__ = ["ClipSet", "dataset_fingerprint", "load_clips", "is_synthetic", "merge_clips",
           "sign_core", "open_dataset", "require_landmarks", "resolve_vocab", "with_domain"]
