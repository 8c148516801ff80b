"""Evaluation: top-1/top-5, per-class correct/total (the paper's Table II), confusion matrix.

The numbers are computed from scores with plain numpy (:func:`score_metrics`), so they can be
checked by hand on a small confusion matrix; the report folder holds ``report.json``,
``table2.md`` (per-class table in the paper's three-column layout), ``per_class.csv`` and
``confusion.png``.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.console import to_json
from signvla.errors import InputError
from signvla.files import atomic_path, atomic_write_text
from signvla.recognition.data import ClipSet
from signvla.recognition.sequence import to_windows


def topk_indices(scores: np.ndarray, k: int) -> np.ndarray:
    """(N, k) class indices by descending score; ties go to the lower class index."""
    s = np.asarray(scores, np.float64)
    k = max(1, min(int(k), s.shape[1]))
    return np.argsort(-s, axis=1, kind="stable")[:, :k]


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, num_classes: int) -> np.ndarray:
    """``cm[i, j]`` = samples of true class i predicted as j."""
    y_true = np.asarray(y_true, np.int64)
    y_pred = np.asarray(y_pred, np.int64)
    if y_true.shape != y_pred.shape:
        raise InputError(f"y_true {y_true.shape} and y_pred {y_pred.shape} differ in shape")
    for name, y in (("y_true", y_true), ("y_pred", y_pred)):
        if len(y) and (y.min() < 0 or y.max() >= num_classes):
            raise InputError(f"{name} has labels outside 0..{num_classes - 1}")
    cm = np.zeros((num_classes, num_classes), np.int64)
    np.add.at(cm, (y_true, y_pred), 1)
    return cm


def per_class(cm: np.ndarray, glosses: list[str] | tuple[str, ...]) -> list[dict[str, Any]]:
    """Per-class ``correct/total`` and accuracy (%) from a confusion matrix (Table II rows).

    Classes without test samples get ``accuracy`` None (not 0: nothing was measured)."""
    cm = np.asarray(cm)
    rows = []
    for i, g in enumerate(glosses):
        total = int(cm[i].sum())
        correct = int(cm[i, i])
        rows.append({"gloss": g, "correct": correct, "total": total,
                     "accuracy": round(100.0 * correct / total, 2) if total else None})
    return rows


@dataclass(frozen=True)
class EvalResult:
    """One evaluation's numbers. ``to_dict()`` is the report (``report.json``, ``--json``),
    keys ``samples, top1, top5, per_class, perfect_classes, mean_class_accuracy, confusion,
    top_confusions`` and, from :func:`evaluate_clips`, ``signers``. ``result["top1"]`` reads
    the same keys, for code written against the dict this replaced."""

    samples: int  # clips evaluated
    topk: dict[int, float]  # k -> top-k accuracy in %, rounded to 0.01, in the order asked
    per_class: list[dict[str, Any]]  # gloss, correct, total, accuracy (%, None if no sample)
    perfect_classes: list[str]  # glosses whose every sample was right (classes with samples)
    mean_class_accuracy: float  # mean of per-class accuracy over classes with samples, %
    confusion: list[list[int]]  # [true][predicted] top-1 counts, vocabulary order
    top_confusions: list[dict[str, Any]]  # the 10 largest off-diagonal cells: true, pred, count
    signers: list[str] | None = None  # participants in the evaluated clips (evaluate_clips)
    per_signer: list[dict[str, Any]] | None = None  # signer, correct, total, top1 (%) per
    #   participant (evaluate_clips): on real data, whom the model fails, not only what

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ValueError(f"EvalResult.samples must be >= 1, got {self.samples!r}")

    @property
    def top1(self) -> float:
        return self.topk[1]

    @property
    def top5(self) -> float:
        return self.topk[5]

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"samples": self.samples}
        out.update({f"top{k}": v for k, v in self.topk.items()})
        out.update(per_class=self.per_class, perfect_classes=self.perfect_classes,
                   mean_class_accuracy=self.mean_class_accuracy, confusion=self.confusion,
                   top_confusions=self.top_confusions)
        if self.signers is not None:
            out["signers"] = self.signers
        if self.per_signer is not None:
            out["per_signer"] = self.per_signer
        return out

    def __getitem__(self, key: str) -> Any:
        d = self.to_dict()
        if key not in d:
            raise KeyError(f"no {key!r} in this evaluation; choose one of: {', '.join(d)}")
        return d[key]


def score_metrics(y_true: np.ndarray, scores: np.ndarray, glosses: list[str] | tuple[str, ...],
                  ks: tuple[int, ...] = (1, 5)) -> EvalResult:
    """Top-k accuracies (%), per-class table and confusion matrix from scores (N, C)."""
    y = np.asarray(y_true, np.int64)
    s = np.asarray(scores)
    if s.ndim != 2 or s.shape[0] != len(y) or s.shape[1] != len(glosses):
        raise InputError(f"scores must have shape ({len(y)}, {len(glosses)}), got {s.shape}")
    if len(y) == 0:
        raise InputError("no samples to evaluate")
    top = topk_indices(s, max(ks))
    topk = {}
    for k in ks:
        kk = min(k, s.shape[1])
        topk[k] = round(100.0 * float((top[:, :kk] == y[:, None]).any(axis=1).mean()), 2)
    cm = confusion_matrix(y, top[:, 0], len(glosses))
    rows = per_class(cm, glosses)
    measured = [r for r in rows if r["total"]]
    off = [(int(cm[i, j]), glosses[i], glosses[j]) for i in range(len(glosses))
           for j in range(len(glosses)) if i != j and cm[i, j] > 0]
    return EvalResult(
        samples=int(len(y)), topk=topk, per_class=rows,
        perfect_classes=[r["gloss"] for r in measured if r["correct"] == r["total"]],
        mean_class_accuracy=round(float(np.mean([r["accuracy"] for r in measured])), 2),
        confusion=cm.tolist(),
        top_confusions=[{"true": a, "pred": b, "count": c}
                        for c, a, b in sorted(off, key=lambda t: (-t[0], t[1], t[2]))[:10]])


def evaluate_clips(recognizer, clips: ClipSet, batch: int = 256) -> EvalResult:
    """Metrics of ``recognizer`` on ``clips`` (windowed exactly as in training)."""
    if len(clips) == 0:
        raise InputError("no clips to evaluate")
    x, m = to_windows(clips.features, recognizer.window)
    probs = np.concatenate([recognizer.predict_proba_batch(x[i:i + batch], m[i:i + batch])
                            for i in range(0, len(x), batch)])
    res = score_metrics(clips.labels, probs, recognizer.vocab.glosses)
    who = np.asarray([s.participant for s in clips.samples], dtype=object)
    right = probs.argmax(axis=1) == np.asarray(clips.labels)
    per_signer = []
    for name in sorted(set(who)):
        sel = who == name
        n, c = int(sel.sum()), int(right[sel].sum())
        per_signer.append({"signer": str(name), "correct": c, "total": n,
                           "top1": round(100.0 * c / n, 2)})
    return replace(res, signers=sorted(set(who)), per_signer=per_signer)


def table2(rows: list[dict[str, Any]], columns: int = 3, only_measured: bool = True) -> str:
    """The per-class table in the paper's Table II layout: ``Sign | C/T | Acc`` x ``columns``."""
    rows = [r for r in rows if r["total"] or not only_measured]
    if not rows:
        return "(no classes with test samples)"
    per = -(-len(rows) // columns)
    cols = [rows[i * per:(i + 1) * per] for i in range(columns)]
    gw = max(4, max(len(r["gloss"]) for r in rows))
    head = " | ".join([f"{'Sign':<{gw}} {'C/T':>7} {'Acc':>6}"] * len(cols))
    lines = [head, "-" * len(head)]
    for i in range(per):
        cells = []
        for col in cols:
            if i < len(col):
                r = col[i]
                acc = "-" if r["accuracy"] is None else f"{r['accuracy']:.1f}"
                cells.append(f"{r['gloss']:<{gw}} {str(r['correct']) + '/' + str(r['total']):>7} "
                             f"{acc:>6}")
            else:
                cells.append(" " * (gw + 15))
        lines.append(" | ".join(cells).rstrip())
    return "\n".join(lines)


def save_confusion_png(cm: np.ndarray, glosses: list[str] | tuple[str, ...], path: Path,
                       title: str = "") -> Path:
    """Row-normalised confusion matrix image (matplotlib, Agg backend), written atomically."""
    mpl = require("matplotlib", purpose="the confusion-matrix image")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    cm = np.asarray(cm, np.float64)
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    n = len(glosses)
    size = max(5.0, 0.28 * n + 2)
    fig, ax = plt.subplots(figsize=(size, size))
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(n), glosses, rotation=90, fontsize=7)
    ax.set_yticks(range(n), glosses, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if title:
        ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
    return path


def write_report(report_dir: str | Path, result: EvalResult | dict[str, Any],
                 glosses: list[str] | tuple[str, ...], title: str = "",
                 image: bool = True) -> dict[str, str]:
    """report.json, table2.md, per_class.csv and confusion.png in ``report_dir``.

    ``result`` is an :class:`EvalResult` or its ``to_dict()`` with extra keys (the CLI adds
    the checkpoint, model and vocabulary); report.json holds every key."""
    if isinstance(result, EvalResult):
        result = result.to_dict()
    d = Path(report_dir)
    d.mkdir(parents=True, exist_ok=True)
    files = {"report": str(d / "report.json"), "table2": str(d / "table2.md"),
             "per_class": str(d / "per_class.csv")}
    atomic_write_text(d / "report.json", to_json(result, indent=1) + "\n")
    atomic_write_text(d / "table2.md", (f"# {title}\n\n" if title else "")
                 + f"top-1 {result['top1']:.2f} %  top-5 {result['top5']:.2f} %  "
                 f"({result['samples']} samples)\n\n```\n{table2(result['per_class'])}\n```\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["gloss", "correct", "total", "accuracy"])
    for r in result["per_class"]:
        w.writerow([r["gloss"], r["correct"], r["total"],
                    "" if r["accuracy"] is None else r["accuracy"]])
    atomic_write_text(d / "per_class.csv", buf.getvalue())
    if image:
        save_confusion_png(np.asarray(result["confusion"]), glosses, d / "confusion.png", title)
        files["confusion"] = str(d / "confusion.png")
    return files


def load_report(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read report {p}: {exc}") from None


__all__ = ["EvalResult", "confusion_matrix", "evaluate_clips", "load_report", "per_class", "save_confusion_png",
           "score_metrics", "table2", "topk_indices", "write_report"]
