"""The local VLA network and its checkpoint folder.

The network: instruction tokens -> learned word embeddings (mean-pooled) -> FiLM (scale, shift)
on every conv block of a small CNN -> spatial soft-argmax keypoints + state -> MLP -> ``tanh``
chunk (H, 7). FiLM makes the instruction gate *which* image features survive, which is what
grounding "the ketchup" among four distractors needs. torch is imported inside functions, so
importing this module is free.

A checkpoint is a folder: ``model.pt`` (tensors only, ``weights_only=True``), ``config.json``
(config, vocabulary, training record) and, while training, ``train_state.pt``. It is swapped in
whole, so a kill never leaves half a checkpoint.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy.local_vla.configuration import (
    AUX_DIM,
    AUX_ROT_DIM,
    CHECKPOINT_FORMAT,
    CONFIG_FILE,
    TRAIN_STATE_FILE,
    WEIGHTS_FILE,
    LocalVLAConfig,
)


def build_model(cfg: LocalVLAConfig, vocab_size: int):
    """The network (a torch ``nn.Module``); torch is imported here, not at module import."""
    torch = require("torch", purpose="the local VLA policy")
    nn = torch.nn

    class FiLMBlock(nn.Module):
        """conv -> GroupNorm -> FiLM(text) -> ReLU: the instruction scales and shifts every
        channel, so the same pixels light up different features for different objects."""

        def __init__(self, c_in: int, c_out: int, stride: int, cond: int) -> None:
            super().__init__()
            self.conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)
            self.norm = nn.GroupNorm(min(8, c_out), c_out)
            self.film = nn.Linear(cond, 2 * c_out)
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)

        def forward(self, x, t):
            gamma, beta = self.film(t).chunk(2, dim=-1)
            x = self.norm(self.conv(x))
            return torch.relu(x * (1 + gamma[..., None, None]) + beta[..., None, None])

    class Encoder(nn.Module):
        """A small FiLM-conditioned CNN ending in spatial soft-argmax keypoints + mean pool."""

        def __init__(self, cond: int) -> None:
            super().__init__()
            chans = [3, *cfg.channels]
            n = len(cfg.channels)
            self.blocks = nn.ModuleList(
                FiLMBlock(chans[i], chans[i + 1], 2 if i < n - 1 else 1, cond) for i in range(n))
            self.out_dim = 3 * chans[-1]

        def forward(self, img, t):
            x = img.permute(0, 3, 1, 2).float() / 255.0 - 0.5
            for b in self.blocks:
                x = b(x, t)
            bsz, c, h, w = x.shape
            attn = torch.softmax(x.reshape(bsz, c, h * w), dim=-1)
            ys = torch.linspace(-1.0, 1.0, h, device=x.device)
            xs = torch.linspace(-1.0, 1.0, w, device=x.device)
            gy, gx = torch.meshgrid(ys, xs, indexing="ij")
            kx = (attn * gx.reshape(1, 1, -1)).sum(-1)
            ky = (attn * gy.reshape(1, 1, -1)).sum(-1)
            return torch.cat([kx, ky, x.mean(dim=(2, 3))], dim=-1)

    class LocalVLA(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.embed = nn.Embedding(vocab_size, cfg.text_dim, padding_idx=0)
            self.text = nn.Sequential(nn.Linear(cfg.text_dim, cfg.hidden), nn.ReLU(),
                                      nn.Linear(cfg.hidden, cfg.hidden))
            self.agent = Encoder(cfg.hidden)
            self.wrist = Encoder(cfg.hidden) if cfg.use_wrist else None
            feat = self.agent.out_dim + (self.wrist.out_dim if self.wrist is not None else 0)
            # the auxiliary head says where the named object and its goal are (relative to the
            # gripper); its estimate also feeds the action head, so grounding drives the action
            self.aux = None
            aux_dim = AUX_DIM + (AUX_ROT_DIM if cfg.aux_rotation else 0)
            if cfg.aux_weight > 0:
                self.aux = nn.Sequential(nn.Linear(feat + 8 + cfg.hidden, cfg.hidden), nn.ReLU(),
                                         nn.Linear(cfg.hidden, aux_dim))
            self.head = nn.Sequential(
                nn.Linear(feat + 8 + cfg.hidden + (aux_dim if self.aux is not None else 0), cfg.hidden),
                nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.horizon * 7))
            self.register_buffer("state_mean", torch.zeros(8))
            self.register_buffer("state_std", torch.ones(8))

        def encode_text(self, tokens):
            mask = (tokens != 0).float()[..., None]
            e = (self.embed(tokens) * mask).sum(1) / mask.sum(1).clamp(min=1.0)
            return self.text(e)

        def forward(self, agent, state, tokens, wrist=None, return_aux=False):
            t = self.encode_text(tokens)
            parts = [self.agent(agent, t)]
            if self.wrist is not None:
                if wrist is None:
                    raise ValueError("this model reads the wrist camera; pass wrist images")
                parts.append(self.wrist(wrist, t))
            if cfg.gripper_dropout >= 1.0:  # trained without the opening: never read it
                state = torch.cat([state[:, :6], self.state_mean[6:8].expand(len(state), 2)], dim=1)
            s = (state - self.state_mean) / self.state_std
            x = torch.cat([*parts, s, t], dim=-1)
            aux = self.aux(x) if self.aux is not None else None
            out = self.head(x if aux is None else torch.cat([x, aux], dim=-1))
            chunk = torch.tanh(out).reshape(-1, cfg.horizon, 7)
            return (chunk, aux) if return_aux else chunk

    return LocalVLA()


def save_checkpoint(path: Path, model, optim, meta: dict[str, Any], raw=None) -> None:
    """Write the checkpoint folder atomically: a sibling temp folder, then swapped in (the old
    one survives as ``<name>.old`` until the swap is done, and is used if a kill hits between).
    ``model`` is what the policy runs (the EMA when there is one); ``raw``, the weights being
    trained, goes to the training state so that a resumed run goes on from them."""
    import shutil

    torch = require("torch")
    path = Path(path)
    check_checkpoint_out(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    old = path.with_name(path.name + ".old")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    torch.save(model.state_dict(), tmp / WEIGHTS_FILE)
    if optim is not None:
        ts = {"optimizer": optim.state_dict(), "step": int(meta["train"]["step"])}
        if raw is not None:
            ts["raw_model"] = raw.state_dict()
        torch.save(ts, tmp / TRAIN_STATE_FILE)
    (tmp / CONFIG_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    if path.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(path, old)
    os.replace(tmp, path)
    if old.exists():
        shutil.rmtree(old)


def check_checkpoint_out(path: str | os.PathLike) -> None:
    """A save replaces only what a save wrote: the folder (and its ``.old`` twin) must be
    absent, empty, or a local VLA checkpoint (it holds ``config.json``). Anything else, a data
    set or a file the user named by mistake, is refused, never deleted."""
    for p in (Path(path), Path(path).with_name(Path(path).name + ".old")):
        if not p.exists():
            continue
        if not p.is_dir():
            raise InputError(f"{p} exists and is not a local VLA checkpoint folder; give --out a "
                             "new folder or an earlier checkpoint of this training")
        if any(p.iterdir()) and not (p / CONFIG_FILE).exists():
            raise InputError(f"{p} is a folder that is not a local VLA checkpoint (no "
                             f"{CONFIG_FILE}); it would be replaced: give --out a new folder")


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_file() and p.name in (WEIGHTS_FILE, CONFIG_FILE):
        p = p.parent
    if not (p / CONFIG_FILE).exists():
        old = p.with_name(p.name + ".old")
        if (old / CONFIG_FILE).exists():
            return old  # a kill hit between the two renames of a save
        raise InputError(f"{path} is not a local VLA checkpoint: {p / CONFIG_FILE} is missing "
                         "(train one with 'signvla train-policy --data DEMOS --out CKPT')")
    return p


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    p = resolve_checkpoint(path)
    try:
        meta = json.loads((p / CONFIG_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p / CONFIG_FILE} is not JSON: {exc}") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{p / CONFIG_FILE}: format {meta.get('format')!r}, expected "
                         f"{CHECKPOINT_FORMAT!r}")
    return meta


def load_model(path: str | os.PathLike):
    """(model in eval mode, meta dict) from a checkpoint folder; tensors only, no pickle."""
    torch = require("torch", purpose="the local VLA policy")
    p = resolve_checkpoint(path)
    meta = read_meta(p)
    cfg = LocalVLAConfig.from_dict(meta["config"])
    model = build_model(cfg, len(meta["vocab"]))
    try:
        sd = torch.load(p / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        model.load_state_dict(sd)
    except FileNotFoundError:
        raise InputError(f"{p / WEIGHTS_FILE} is missing") from None
    except (RuntimeError, KeyError, ValueError) as exc:
        raise InputError(f"{p / WEIGHTS_FILE} does not fit its {CONFIG_FILE}: {exc}") from None
    model.eval()
    return model, meta
