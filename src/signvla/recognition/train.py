"""Training: class-weighted, label-smoothed cross-entropy, augmentation, early stopping, resume.

Determinism: every epoch draws its shuffling, augmentation and dropout from generators seeded by
``(seed, epoch)``, so a run resumed after a kill (from the resume file written atomically after
every epoch: weights, optimizer state, epoch, best weights, early-stopping counter, history)
continues exactly as the uninterrupted run would have, bit for bit on the same machine and
thread count. The best checkpoint (by validation top-1, ties broken by validation loss) is
rewritten atomically whenever it improves, so a kill never leaves a broken model file either.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.console import info, progress_bar
from signvla.errors import InputError
from signvla.features import FEATURES_V1, FeatureSpec
from signvla.recognition.augment import NO_AUGMENT, AugmentConfig, augment_clip
from signvla.recognition.checkpoint import (
    atomic_torch_save,
    load_checkpoint,
    read_header,
    safe_torch_load,
    save_checkpoint,
)
from signvla.recognition.data import ClipSet
from signvla.recognition.models import MODEL_KINDS, ModelConfig, build_model, fit_normalization
from signvla.recognition.sequence import WINDOW, to_windows
from signvla.vocab import Vocabulary

RESUME_FORMAT = "signvla-train-resume"


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (stored in the checkpoint)."""

    model: str = "attn-lstm"  # "attn-lstm" (the paper's model) or "lstm" (the baseline)
    hidden: int = 128  # LSTM hidden units per direction
    layers: int = 1  # stacked LSTM layers
    bidirectional: bool = True  # bidirectional LSTM
    attn_dim: int = 64  # attention MLP width
    dropout: float = 0.3  # dropout before the classifier (and between LSTM layers)
    window: int = WINDOW  # T: frames per model window (the paper's 32)
    epochs: int = 80  # maximum epochs
    batch_size: int = 32  # clips per optimisation step
    lr: float = 2e-3  # peak AdamW learning rate (linear warm-up, then cosine decay)
    weight_decay: float = 1e-4  # AdamW weight decay
    warmup_epochs: int = 2  # epochs of linear learning-rate warm-up
    label_smoothing: float = 0.1  # cross-entropy label smoothing
    class_weighted: bool = True  # weight classes by inverse training frequency
    patience: int = 15  # stop after this many epochs without a better validation top-1
    grad_clip: float = 1.0  # max gradient norm (0 = off)
    seed: int = 0  # seeds shuffling, augmentation, dropout and initialisation
    threads: int = 1  # torch intra-op threads (0 = torch's default; >1 thrashes on a busy CPU)
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # training augmentation
    domain_prior: float = 0.0  # tau of the per-domain logit adjustment: each training logit
    #   gets tau * (log p_d(y) - log p(y)), p_d the class frequencies of the clip's domain
    #   (ClipSet.domains; Laplace-smoothed), p those of the whole training set, so which
    #   classes a domain holds (real recordings exist of only some signs) is not learnt as
    #   evidence from how that domain looks; validation and inference use the plain logits.
    #   0 = off
    domain_mask: bool = False  # each training clip's softmax (and label smoothing) runs over
    #   only the classes its domain holds (ClipSet.domains), so a domain with recordings of some
    #   signs (real letters, YES, NO; no real BOOK) cannot teach "looks like that domain" as
    #   evidence against the signs it lacks; unlike domain_prior, the classes it holds keep
    #   their plain logits. Validation and inference use the full softmax. False = off
    domain_adversarial: float = 0.0  # weight of a class-conditional domain critic (training
    #   only, never saved with the model) that tells a window's domain (ClipSet.domains) from
    #   the model's pooled vector and its label, on the classes two or more domains hold; its
    #   gradient reaches the model reversed (Ganin & Lempitsky 2015), ramped up over training,
    #   so a class looks the same to the model from every domain and "looks like a real
    #   camera" stops being evidence for the classes real recordings hold (on the live
    #   model it did not: docs/training.md). 0 = off

    def __post_init__(self) -> None:
        if self.model not in MODEL_KINDS:
            raise KeyError(f"unknown model {self.model!r}; choose one of: {', '.join(MODEL_KINDS)}")
        for name in ("hidden", "layers", "attn_dim", "window", "epochs", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive int, got {v!r}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"TrainConfig.lr must be positive, got {self.lr}")
        if self.weight_decay < 0:
            raise ValueError(f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay}")
        if not 0.0 <= self.label_smoothing < 1.0:
            raise ValueError(f"TrainConfig.label_smoothing must be in [0, 1), got "
                             f"{self.label_smoothing}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"TrainConfig.dropout must be in [0, 1), got {self.dropout}")
        if self.patience < 1 or self.warmup_epochs < 0 or self.threads < 0 or self.grad_clip < 0:
            raise ValueError(f"TrainConfig: patience >= 1, warmup_epochs/threads/grad_clip >= 0 "
                             f"(got {self.patience}, {self.warmup_epochs}, {self.threads}, "
                             f"{self.grad_clip})")
        if isinstance(self.augment, dict):
            object.__setattr__(self, "augment", AugmentConfig(**self.augment))
        if not (self.domain_prior >= 0 and math.isfinite(self.domain_prior)):
            raise ValueError(f"TrainConfig.domain_prior must be >= 0, got {self.domain_prior}")
        if not (self.domain_adversarial >= 0 and math.isfinite(self.domain_adversarial)):
            raise ValueError(f"TrainConfig.domain_adversarial must be >= 0, got "
                             f"{self.domain_adversarial}")

    def model_config(self, num_classes: int, input_dim: int = 544) -> ModelConfig:
        return ModelConfig(kind=self.model, input_dim=input_dim, num_classes=num_classes,
                           hidden=self.hidden, layers=self.layers,
                           bidirectional=self.bidirectional, attn_dim=self.attn_dim,
                           dropout=self.dropout)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["augment"] = self.augment.to_dict()
        for name in ("domain_prior", "domain_mask", "domain_adversarial"):  # off: the dict (and every run's
            if not d[name]:  # fingerprint) as before the option existed
                del d[name]
        return d

    def with_overrides(self, **kw: Any) -> TrainConfig:
        """A copy with the non-None keyword values replaced (how CLI flags override a preset)."""
        names = {f.name for f in fields(self)}
        bad = set(kw) - names
        if bad:
            raise KeyError(f"unknown training option(s) {sorted(bad)}; choose from: "
                           f"{', '.join(sorted(names))}")
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


_PAPER_AUG = AugmentConfig(mirror_p=0.0, crop_p=0.0, warp_p=0.0, scale_max=0.0, shift_max=0.0)
# Live video through MediaPipe: partial windows, handedness flips, missed hands.
_EMBEDDED_AUG = AugmentConfig(crop_p=0.6, crop_min=0.4, swap_p=0.1, hand_drop_p=0.3)
# Real people film themselves closer, farther, higher and lower than the synthetic camera (real
# YES clips: wrist at y 0.56-0.78 of the image, hand size 0.09-0.17 of it; synthetic: 0.72,
# 0.13; docs/training.md), so the command model's ABS positions are scaled and shifted more.
_COMMANDS_AUG = replace(_EMBEDDED_AUG, scale_max=0.4, shift_max=0.15)

PRESETS: dict[str, TrainConfig] = {
    # SignVLA's default recipe: the paper's loss and augmentations plus mirror/crop/warp/scale.
    "default": TrainConfig(),
    # Only what the paper states: weighted CE + label smoothing, Gaussian noise, temporal masking.
    "paper": TrainConfig(augment=_PAPER_AUG),
    # A quicker run (smaller model, fewer epochs) for laptops and busy CPUs.
    "fast": TrainConfig(hidden=64, epochs=25, patience=6),
    # The embedded demo models: small (a ~1.3 MB file), more crops for partial live windows.
    "embedded-commands": TrainConfig(hidden=64, epochs=30, patience=6, augment=_COMMANDS_AUG),
    "embedded-alphabet": TrainConfig(hidden=64, epochs=30, patience=6, augment=_EMBEDDED_AUG),
    # Seconds-long runs for tests.
    "tiny": TrainConfig(hidden=16, attn_dim=8, epochs=6, batch_size=8, lr=1e-2, patience=50,
                        warmup_epochs=0, dropout=0.0, augment=NO_AUGMENT),
}


def get_preset(name: str) -> TrainConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; choose one of: {', '.join(PRESETS)}") from None


@dataclass(frozen=True)
class TrainResult:
    """What a finished run reports (its ``metrics`` are also stored in the checkpoint), typed so
    callers read ``res.metrics`` rather than guess dict keys; ``to_dict()`` is the ``--json``
    form."""

    checkpoint: Path  # the best checkpoint written (or found finished)
    metrics: dict  # val_top1, val_top5, best_epoch, seconds_per_epoch, finished, ...
    resumed_from_epoch: int = 0  # first epoch this call trained (0: from scratch)
    skipped: bool = False  # True when a finished checkpoint for the same run already existed

    def to_dict(self) -> dict:
        return {"checkpoint": str(self.checkpoint), "metrics": self.metrics,
                "resumed_from_epoch": self.resumed_from_epoch, "skipped": self.skipped}


def resume_path(out: Path) -> Path:
    return out.with_name(out.name + ".resume")


def run_fingerprint(config: TrainConfig, vocab: Vocabulary, data_id: str,
                    spec: FeatureSpec = FEATURES_V1) -> str:
    blob = json.dumps({"config": config.to_dict(), "vocab": vocab.to_dict(), "data": data_id,
                       "spec": spec.id}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _lr_at(cfg: TrainConfig, epoch: int) -> float:
    if epoch < cfg.warmup_epochs:
        return cfg.lr * (epoch + 1) / (cfg.warmup_epochs + 1)
    span = max(1, cfg.epochs - cfg.warmup_epochs)
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * (epoch - cfg.warmup_epochs) / span))


def class_weights(labels: np.ndarray, num_classes: int) -> np.ndarray:
    """Inverse-frequency weights, mean 1 over the classes that occur; 0 for absent classes."""
    counts = np.bincount(labels, minlength=num_classes).astype(np.float64)
    present = counts > 0
    w = np.zeros(num_classes)
    w[present] = counts[present].sum() / (present.sum() * counts[present])
    return w.astype(np.float32)


def domain_offsets(labels: np.ndarray, domains: list[str], num_classes: int,
                   tau: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(offsets (n_domains, C) float32, domain index per clip, domain names)``: row d is
    ``tau * (log p_d(y) - log p(y))`` with Laplace-smoothed class frequencies p_d of domain d
    and p of all clips. Added to the training logits, it lets a domain's own class mix explain
    its labels, so the model need not learn "looks like domain d" as evidence for d's classes
    (logit adjustment, Menon et al. 2021, per domain instead of per data set)."""
    names = sorted(set(domains))
    index = np.asarray([names.index(d) for d in domains], np.int64)
    labels = np.asarray(labels, np.int64)

    def log_prior(lab: np.ndarray) -> np.ndarray:
        counts = np.bincount(lab, minlength=num_classes).astype(np.float64) + 1.0
        return np.log(counts / counts.sum())

    base = log_prior(labels)
    offs = np.stack([tau * (log_prior(labels[index == i]) - base) for i in range(len(names))])
    return offs.astype(np.float32), index, names


def domain_classes(labels: np.ndarray, dom_index: np.ndarray, n_domains: int,
                   num_classes: int) -> np.ndarray:
    """``(n_domains, C)`` bool: which classes each domain's training clips hold."""
    held = np.zeros((n_domains, num_classes), bool)
    held[np.asarray(dom_index, np.int64), np.asarray(labels, np.int64)] = True
    return held


def masked_cross_entropy(logits, y, held, weight=None, label_smoothing: float = 0.0):
    """Cross-entropy with each row's softmax and label smoothing over only the classes
    ``held`` (B, C bool) marks: the classes a row's domain has examples of. A row whose mask
    is all True gives exactly ``torch.nn.functional.cross_entropy(logits, y, weight,
    label_smoothing=...)`` (weights on both terms, over the sum of the targets' weights)."""
    torch = require("torch", purpose="training the recognizer")
    logp = torch.log_softmax(logits.masked_fill(~held, -1e4), dim=1)
    wc = (weight if weight is not None else torch.ones(logits.shape[1]))[None, :] * held
    wy = wc.gather(1, y[:, None])[:, 0]
    nll = -logp.gather(1, y[:, None])[:, 0] * wy
    smooth = -(logp * wc).sum(1) / held.sum(1).clamp(min=1)
    return ((1.0 - label_smoothing) * nll + label_smoothing * smooth).sum() / wy.sum()


def critic_targets(labels: np.ndarray, dom_index: np.ndarray,
                   held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(shared (C,) bool, domain weights (n_domains,) float32)`` for the domain critic: the
    classes two or more domains hold (only there can a class look the same from every domain;
    elsewhere the domain is told by the label alone), and weights that make each domain count
    alike among those classes' clips (real clips are a few percent of the live set)."""
    shared = held.sum(0) >= 2
    if not shared.any():
        raise InputError("domain_adversarial needs a class that two or more domains hold; "
                         "no class of the training clips is in more than one domain")
    counts = np.bincount(dom_index[shared[labels]], minlength=held.shape[0]).astype(np.float64)
    w = np.zeros_like(counts)
    w[counts > 0] = counts.sum() / ((counts > 0).sum() * counts[counts > 0])
    return shared, w.astype(np.float32)


def _ramp(progress: float) -> float:
    """Ganin & Lempitsky's schedule of the reversed gradient: 0 at the start, when the pooled
    vector means nothing yet, rising to 1."""
    return 2.0 / (1.0 + math.exp(-10.0 * progress)) - 1.0


def build_domain_critic(in_dim: int, num_classes: int, n_domains: int, hidden: int = 64):
    """The critic (a ``torch.nn.Module``): pooled vector (its gradient reversed and scaled by
    ``lam`` on the way back) and one-hot label in, domain logits out. Conditioning on the label
    asks only that each class look alike across domains, not that the domains' class mixes
    match (they cannot: real recordings exist of only some signs)."""
    torch = require("torch", purpose="training the recognizer")
    nn = torch.nn

    class Reverse(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, lam):
            ctx.lam = lam
            return x.view_as(x)

        @staticmethod
        def backward(ctx, g):
            return -ctx.lam * g, None

    class DomainCritic(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.num_classes = num_classes
            self.net = nn.Sequential(nn.Linear(in_dim + num_classes, hidden), nn.ReLU(),
                                     nn.Linear(hidden, n_domains))

        def forward(self, pooled, y, lam: float):
            onehot = nn.functional.one_hot(y, self.num_classes).to(pooled.dtype)
            return self.net(torch.cat([Reverse.apply(pooled, lam), onehot], dim=1))

    return DomainCritic()


def fit(train: ClipSet, val: ClipSet, vocab: Vocabulary, config: TrainConfig, out: str | Path,
        data_id: str = "", meta: dict | None = None, resume: bool = True,
        on_epoch_end: Callable[[int, dict], None] | None = None,
        spec: FeatureSpec = FEATURES_V1, init: str | Path | None = None,
        replace_finished: bool = False) -> TrainResult:
    """Train on ``train``, early-stop on ``val``, write the best checkpoint to ``out``.

    ``init``: fine-tune: start from this checkpoint's weights and input normalisation (same
    vocabulary, window and architecture, or a clear error) instead of a fresh model; its path
    is part of the run's fingerprint.

    ``resume``: continue from ``out``'s resume file when one exists for this same run (same
    config, vocabulary and data), and skip training when ``out`` already holds the finished
    run. With ``resume=False`` any old resume file is discarded. A finished checkpoint of
    another run at ``out`` is refused unless ``resume=False`` or ``replace_finished`` (a recipe
    rebuilding the file it owns)."""
    torch = require("torch", purpose="training the recognizer")
    out = Path(out)
    if len(train) == 0:
        raise InputError("the training split is empty (no samples in the vocabulary)")
    if len(val) == 0:
        raise InputError("the validation split is empty: early stopping needs a 'val' split "
                         "(signer-disjoint, see 'signvla dataset' / 'signvla synth')")
    if config.threads:
        torch.set_num_threads(config.threads)
    if init is not None:
        data_id = f"{data_id}|init={Path(init).resolve()}"
    offsets = dom_index = present = held = None
    if config.domain_prior or config.domain_mask or config.domain_adversarial:
        if len(train.domains) != len(train) or len(set(train.domains)) < 2:
            what = (f"domain_prior {config.domain_prior}" if config.domain_prior
                    else "domain_mask" if config.domain_mask
                    else f"domain_adversarial {config.domain_adversarial}")
            raise InputError(f"{what} needs the training clips "
                             f"marked with at least two domains (ClipSet.domains; got "
                             f"{sorted(set(train.domains)) or 'none'})")
        offs, dom_index, dom_names = domain_offsets(train.labels, train.domains, len(vocab),
                                                    config.domain_prior)
        counts = np.bincount(dom_index, minlength=len(dom_names))
        mix = ", ".join(f"{n} {k}" for n, k in zip(dom_names, counts, strict=True))
        if config.domain_prior:
            offsets = torch.from_numpy(offs)
            info(f"per-domain logit adjustment, tau {config.domain_prior}: {mix} clips")
        held = domain_classes(train.labels, dom_index, len(dom_names), len(vocab))
        if config.domain_mask:
            present = torch.from_numpy(held)
            info("per-domain softmax over the classes each domain holds: " + ", ".join(
                f"{n} {int(h.sum())} of {len(vocab)}" for n, h in zip(dom_names, held,
                                                                         strict=True)))
        data_id = f"{data_id}|domains={mix}"
    fp = run_fingerprint(config, vocab, data_id, spec)
    rpath = resume_path(out)

    if resume and out.is_file() and not rpath.is_file():
        try:
            head = read_header(out)
        except InputError:
            head = {}
        if head.get("run_fingerprint") == fp and head.get("metrics", {}).get("finished"):
            info(f"{out}: this run is already trained (val top-1 "
                 f"{head['metrics'].get('val_top1', float('nan')):.4f}); skipping "
                 f"(use --restart to train again)")
            return TrainResult(out, head["metrics"], skipped=True)
        if head.get("run_fingerprint") and head.get("metrics", {}).get("finished") and \
                not replace_finished:
            # a finished model of another run is not replaced by a resume (as a resume file of
            # another run is not resumed): training again is --restart's decision
            raise InputError(f"{out} holds a finished checkpoint of another run (other config, "
                             f"vocabulary or data); pass --restart to replace it, or another "
                             f"--out")

    t_len = config.window
    c = len(vocab)
    xtr, mtr = to_windows(train.features, t_len)
    mean, std = fit_normalization(xtr, mtr)
    xva, mva = to_windows(val.features, t_len)
    yva = val.labels

    torch.manual_seed(config.seed)
    model_cfg = config.model_config(c, spec.dim)
    model = build_model(model_cfg)
    model.set_normalization(mean, std)
    if init is not None:
        base = load_checkpoint(init, spec, vocab=vocab, window=t_len)
        if base.config != model_cfg:
            raise InputError(f"--init {init}: its architecture {base.config} differs from this "
                             f"run's {model_cfg}")
        model.load_state_dict(base.model.state_dict())
        info(f"fine-tuning from {init} (its weights and input normalisation)")
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    critic = shared = dom_weight = None
    if config.domain_adversarial:
        shared_np, dw = critic_targets(train.labels, dom_index, held)
        shared, dom_weight = torch.from_numpy(shared_np), torch.from_numpy(dw)
        critic = build_domain_critic(model_cfg.out_dim, c, held.shape[0])
        opt.add_param_group({"params": list(critic.parameters())})
        info(f"domain critic, weight {config.domain_adversarial}, on the "
             f"{int(shared_np.sum())} classes two or more domains hold")
    weight = torch.from_numpy(class_weights(train.labels, c)) if config.class_weighted else None
    loss_fn = torch.nn.CrossEntropyLoss(weight=weight, label_smoothing=config.label_smoothing)
    val_loss_fn = torch.nn.CrossEntropyLoss()

    start_epoch, history, bad_epochs = 0, [], 0
    best: dict[str, Any] = {"val_top1": -1.0, "val_loss": float("inf"), "epoch": -1}
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    if rpath.is_file():
        if not resume:
            rpath.unlink()
        else:
            r = safe_torch_load(rpath, "resume file")
            if not isinstance(r, dict) or r.get("format") != RESUME_FORMAT:
                raise InputError(f"{rpath} is not a SignVLA training resume file; delete it")
            if r.get("fingerprint") != fp:
                raise InputError(f"{rpath} belongs to a different run (other config, vocabulary "
                                 f"or data); delete it or pass --restart to start over")
            model.load_state_dict(r["model"])
            if critic is not None:
                critic.load_state_dict(r["critic"])
            opt.load_state_dict(r["optimizer"])
            best_state = r["best_state"]
            state = json.loads(r["state"])
            start_epoch, history, bad_epochs, best = (state["epoch"] + 1, state["history"],
                                                      state["bad_epochs"], state["best"])
            info(f"resuming {out} from epoch {start_epoch} (best val top-1 so far "
                 f"{best['val_top1']:.4f} at epoch {best['epoch']})")

    base_meta = {"run_fingerprint": fp, "train_config": config.to_dict(), "data_id": data_id,
                 "normalization": "per-feature mean/std over present hands of the train split",
                 **(meta or {})}
    n = len(train)
    nb = math.ceil(n / config.batch_size)
    stopped_early = False
    for epoch in range(start_epoch, config.epochs):
        if bad_epochs >= config.patience:
            stopped_early = True
            break
        t0 = time.perf_counter()
        rng = np.random.default_rng([config.seed, epoch])
        torch.manual_seed(config.seed * 1_000_003 + epoch + 1)
        lr = _lr_at(config, epoch)
        for g in opt.param_groups:
            g["lr"] = lr
        model.train()
        perm = rng.permutation(n)
        tot_loss, tot_ok, seen = 0.0, 0, 0
        crit_ok = crit_seen = 0
        bar = progress_bar(nb, desc=f"epoch {epoch + 1}/{config.epochs}")
        for b in range(nb):
            idx = perm[b * config.batch_size:(b + 1) * config.batch_size]
            pairs = [augment_clip(train.features[i],
                                  train.mirrored[i] if train.mirrored else None,
                                  train.samples[i].gloss, config.augment, rng, t_len, std,
                                  train.cores[i] if train.cores else None)
                     for i in idx]
            xb = torch.from_numpy(np.stack([p[0] for p in pairs]))
            mb = torch.from_numpy(np.stack([p[1] for p in pairs]))
            yb = torch.from_numpy(train.labels[idx])
            if critic is not None:
                logits, pooled = model(xb, mb, return_context=True)
            else:
                logits = model(xb, mb)
            if offsets is not None:
                logits = logits + offsets[torch.from_numpy(dom_index[idx])]
            if present is not None:
                held = present[torch.from_numpy(dom_index[idx])]
                loss = masked_cross_entropy(logits, yb, held, weight, config.label_smoothing)
                logits = logits.masked_fill(~held, -1e4)
            else:
                loss = loss_fn(logits, yb)
            total = loss
            if critic is not None:
                on = shared[yb]
                if bool(on.any()):
                    lam = config.domain_adversarial * _ramp((epoch * nb + b) / (config.epochs * nb))
                    dy = torch.from_numpy(dom_index[idx])[on]
                    dlog = critic(pooled[on], yb[on], lam)
                    total = loss + torch.nn.functional.cross_entropy(dlog, dy, weight=dom_weight)
                    crit_ok += int((dlog.argmax(1) == dy).sum())
                    crit_seen += int(on.sum())
            opt.zero_grad(set_to_none=True)
            total.backward()
            if config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            tot_loss += float(loss.detach()) * len(idx)
            tot_ok += int((logits.argmax(1) == yb).sum())
            seen += len(idx)
            bar.update(1)
            bar.set_postfix(loss=f"{tot_loss / seen:.3f}", acc=f"{tot_ok / seen:.3f}")
        bar.close()
        model.eval()
        with torch.inference_mode():
            vlog = model(torch.from_numpy(xva), torch.from_numpy(mva))
            vloss = float(val_loss_fn(vlog, torch.from_numpy(yva)))
            vtop = vlog.topk(min(5, c), dim=1).indices.numpy()
        v1 = float((vtop[:, 0] == yva).mean())
        v5 = float((vtop == yva[:, None]).any(axis=1).mean())
        rec = {"epoch": epoch, "lr": lr, "loss": tot_loss / seen, "acc": tot_ok / seen,
               "val_loss": vloss, "val_top1": v1, "val_top5": v5,
               "seconds": time.perf_counter() - t0}
        if critic is not None:
            rec["critic_acc"] = crit_ok / max(crit_seen, 1)
        history.append(rec)
        improved = v1 > best["val_top1"] or (v1 == best["val_top1"] and vloss < best["val_loss"])
        if improved:
            best = {"val_top1": v1, "val_top5": v5, "val_loss": vloss, "epoch": epoch}
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            bad_epochs = 0
            _save_best(out, model, best_state, vocab, config, spec, base_meta, best, history,
                       train, val, finished=False)
        else:
            bad_epochs += 1
        info(f"epoch {epoch + 1:3d}/{config.epochs}  loss {rec['loss']:.4f}  acc {rec['acc']:.4f}"
             f"  val_loss {vloss:.4f}  val_top1 {v1:.4f}  val_top5 {v5:.4f}"
             + (f"  critic_acc {rec['critic_acc']:.3f}" if critic is not None else "")
             + f"{'  *' if improved else ''}  ({rec['seconds']:.1f}s)")
        state = {"epoch": epoch, "history": history, "bad_epochs": bad_epochs, "best": best}
        atomic_torch_save({"format": RESUME_FORMAT, "fingerprint": fp,
                           "model": model.state_dict(), "optimizer": opt.state_dict(),
                           "best_state": best_state, "state": json.dumps(state),
                           **({"critic": critic.state_dict()} if critic is not None else {})},
                          rpath)
        if on_epoch_end is not None:
            on_epoch_end(epoch, rec)
    else:
        stopped_early = bad_epochs >= config.patience

    metrics = _save_best(out, model, best_state, vocab, config, spec, base_meta, best, history,
                         train, val, finished=True, stopped_early=stopped_early)
    rpath.unlink(missing_ok=True)
    return TrainResult(out, metrics, resumed_from_epoch=start_epoch)


def _save_best(out: Path, model, best_state: dict, vocab: Vocabulary, config: TrainConfig,
               spec: FeatureSpec, base_meta: dict, best: dict, history: list, train: ClipSet,
               val: ClipSet, finished: bool, stopped_early: bool = False) -> dict:
    current = {k: v.detach().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    secs = [h["seconds"] for h in history]
    metrics = {
        "val_top1": best.get("val_top1"), "val_top5": best.get("val_top5"),
        "val_loss": best.get("val_loss"), "best_epoch": best.get("epoch"),
        "epochs_run": len(history), "finished": finished, "stopped_early": stopped_early,
        "train_samples": len(train), "val_samples": len(val),
        "train_signers": sorted({s.participant for s in train.samples}),
        "val_signers": sorted({s.participant for s in val.samples}),
        "seconds_per_epoch": float(np.median(secs)) if secs else None,
    }
    save_checkpoint(out, model, vocab, config.window, spec, metrics=metrics,
                    history=history, **base_meta)
    model.load_state_dict(current)
    return metrics


__all__ = ["PRESETS", "TrainConfig", "TrainResult", "class_weights", "fit", "get_preset",
           "resume_path", "run_fingerprint"]
