"""The paper's Attention-LSTM and the vanilla LSTM baseline (PyTorch), behind one config.

Both models take raw FeatureSpec v1 windows ``(B, T, 544)`` plus a prefix mask ``(B, T)`` and
return logits. Per-feature input normalisation (mean/std fitted on the training split, see
:func:`fit_normalization`) lives *inside* the model as buffers, so a checkpoint carries it and
no caller can forget it. An absent hand (272 zeros in FeatureSpec v1) stays zeros after
normalisation: "no hand" must not turn into "a hand at minus the mean".

Padding is ignored exactly: the LSTM runs on packed sequences (or on the valid prefix) and the
attention softmax gives padded steps weight 0, so a prediction never depends on the padding.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.features import PER_HAND

MODEL_KINDS = ("attn-lstm", "lstm")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a recognizer; stored in the checkpoint, rebuilt exactly on load."""

    kind: str = "attn-lstm"  # "attn-lstm" (LSTM -> additive attention) or "lstm" (last state)
    input_dim: int = 544  # floats per frame (FeatureSpec v1: 544)
    num_classes: int = 34  # classes (vocabulary size)
    hidden: int = 128  # LSTM hidden units per direction
    layers: int = 1  # stacked LSTM layers
    bidirectional: bool = True  # run the LSTM both ways and concatenate the states
    attn_dim: int = 64  # width of the attention MLP (W1: hidden_out -> attn_dim)
    dropout: float = 0.3  # dropout on the context vector (and between LSTM layers)
    hand_dim: int = PER_HAND  # floats per hand block; a block of zeros is an absent hand

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise KeyError(f"unknown model {self.kind!r}; choose one of: {', '.join(MODEL_KINDS)}")
        for name in ("input_dim", "num_classes", "hidden", "layers", "attn_dim"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"ModelConfig.{name} must be a positive int, got {v!r}")
        if self.num_classes < 2:
            raise ValueError(f"ModelConfig.num_classes must be >= 2, got {self.num_classes}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ModelConfig.dropout must be in [0, 1), got {self.dropout}")
        if self.hand_dim < 1 or self.input_dim % self.hand_dim:
            raise ValueError(f"ModelConfig.input_dim {self.input_dim} is not a multiple of "
                             f"hand_dim {self.hand_dim}")

    @property
    def out_dim(self) -> int:
        return self.hidden * (2 if self.bidirectional else 1)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        known = set(cls.__dataclass_fields__)
        extra = set(d) - known
        if extra:
            raise ValueError(f"model config has unknown fields {sorted(extra)}")
        return cls(**d)


def hand_presence(x: np.ndarray, hand_dim: int = PER_HAND) -> np.ndarray:
    """(..., H) bool: which hand blocks of features ``(..., H * hand_dim)`` are not all zero."""
    blocks = np.asarray(x).reshape(*np.shape(x)[:-1], -1, hand_dim)
    return np.abs(blocks).max(axis=-1) > 0


def fit_normalization(windows: np.ndarray, masks: np.ndarray,
                      hand_dim: int = PER_HAND) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature ``(mean, std)`` over the valid frames where each hand is present.

    Fitted on the training split only. Features that never vary get std 1 (not a divide by 0)."""
    x = np.asarray(windows, np.float64).reshape(-1, windows.shape[-1])
    m = np.asarray(masks, bool).reshape(-1)
    x = x[m]
    d = x.shape[1]
    mean = np.zeros(d)
    std = np.ones(d)
    pres = hand_presence(x, hand_dim)
    for h in range(d // hand_dim):
        rows = x[pres[:, h], h * hand_dim:(h + 1) * hand_dim]
        if len(rows) == 0:
            continue
        sl = slice(h * hand_dim, (h + 1) * hand_dim)
        mean[sl] = rows.mean(axis=0)
        s = rows.std(axis=0)
        std[sl] = np.where(s > 1e-6, s, 1.0)
    return mean.astype(np.float32), std.astype(np.float32)


def build_model(config: ModelConfig):
    """The ``torch.nn.Module`` for ``config`` (torch imported only here)."""
    torch = require("torch", purpose="the sign recognizer")
    nn = torch.nn

    class Recognizer(nn.Module):
        def __init__(self, cfg: ModelConfig) -> None:
            super().__init__()
            self.cfg = cfg
            self.register_buffer("feat_mean", torch.zeros(cfg.input_dim))
            self.register_buffer("feat_std", torch.ones(cfg.input_dim))
            self.lstm = nn.LSTM(cfg.input_dim, cfg.hidden, num_layers=cfg.layers,
                                batch_first=True, bidirectional=cfg.bidirectional,
                                dropout=cfg.dropout if cfg.layers > 1 else 0.0)
            if cfg.kind == "attn-lstm":
                # e_t = W2 tanh(W1 h_t + b1) + b2 (the paper's additive attention)
                self.attn_w1 = nn.Linear(cfg.out_dim, cfg.attn_dim)
                self.attn_w2 = nn.Linear(cfg.attn_dim, 1)
            self.drop = nn.Dropout(cfg.dropout)
            self.head = nn.Linear(cfg.out_dim, cfg.num_classes)

        def set_normalization(self, mean: np.ndarray, std: np.ndarray) -> None:
            self.feat_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
            self.feat_std.copy_(torch.as_tensor(std, dtype=torch.float32))

        def normalize(self, x):
            b, t, d = x.shape
            hd = self.cfg.hand_dim
            blocks = x.reshape(b, t, d // hd, hd)
            present = blocks.abs().amax(dim=-1, keepdim=True) > 0
            z = ((x - self.feat_mean) / self.feat_std).reshape(b, t, d // hd, hd)
            return torch.where(present, z, torch.zeros((), dtype=z.dtype)).reshape(b, t, d)

        def encode(self, x, mask):
            """Hidden states (B, T, out) with zeros on padding, and the final states."""
            lengths = mask.sum(dim=1)
            t = x.shape[1]
            if bool((lengths == t).all()):
                out, (h_n, _) = self.lstm(x)
            elif x.shape[0] == 1:
                n = int(lengths[0])
                out, (h_n, _) = self.lstm(x[:, :n])
                out = nn.functional.pad(out, (0, 0, 0, t - n))
            else:
                packed = nn.utils.rnn.pack_padded_sequence(
                    x, lengths.cpu(), batch_first=True, enforce_sorted=False)
                out, (h_n, _) = self.lstm(packed)
                out, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=t)
            if self.cfg.bidirectional:
                last = torch.cat([h_n[-2], h_n[-1]], dim=-1)
            else:
                last = h_n[-1]
            return out, last

        def forward(self, x, mask, return_attention: bool = False,
                    return_context: bool = False):
            """Logits; with ``return_attention`` also the weights, with ``return_context`` the
            pooled vector the head reads (before dropout; what a training-time domain critic
            sees), each appended in that order."""
            x = self.normalize(x)
            out, last = self.encode(x, mask)
            alpha = None
            if self.cfg.kind == "attn-lstm":
                e = self.attn_w2(torch.tanh(self.attn_w1(out))).squeeze(-1)
                e = e.masked_fill(~mask, float("-inf"))
                alpha = torch.softmax(e, dim=1)
                ctx = torch.bmm(alpha.unsqueeze(1), out).squeeze(1)
            else:
                ctx = last
            logits = self.head(self.drop(ctx))
            out = [logits]
            if return_attention:
                out.append(alpha)
            if return_context:
                out.append(ctx)
            return out[0] if len(out) == 1 else tuple(out)

    return Recognizer(config)


def count_parameters(model) -> int:
    return int(sum(p.numel() for p in model.parameters()))


__all__ = ["MODEL_KINDS", "ModelConfig", "build_model", "count_parameters", "fit_normalization",
           "hand_presence"]
