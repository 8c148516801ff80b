"""Behaviour cloning of the local VLA: seeded, resumable, bit-identical across a resume."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.console import info
from signvla.errors import InputError
from signvla.policy.local_vla.configuration import (
    CHECKPOINT_FORMAT,
    CONFIG_FILE,
    TRAIN_STATE_FILE,
    WEIGHTS_FILE,
    LocalVLAConfig,
)
from signvla.policy.local_vla.data import DemoSet
from signvla.policy.local_vla.modeling import (
    build_model,
    read_meta,
    resolve_checkpoint,
    save_checkpoint,
)
from signvla.policy.local_vla.processor import build_vocab, encode_text


def _shift(torch, imgs, pad: int, gen):
    """Random-shift augmentation (pad with edge pixels, crop back at a random offset)."""
    if pad <= 0:
        return imgs
    b, h, w, _ = imgs.shape
    x = imgs.permute(0, 3, 1, 2).float()
    x = torch.nn.functional.pad(x, (pad, pad, pad, pad), mode="replicate")
    ox = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    oy = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    rows = (oy[:, None] + torch.arange(h)[None])  # (B, H)
    cols = (ox[:, None] + torch.arange(w)[None])  # (B, W)
    x = x[torch.arange(b)[:, None, None, None], torch.arange(3)[None, :, None, None],
          rows[:, None, :, None], cols[:, None, None, :]]
    return x.permute(0, 2, 3, 1)


def _lr_at(cfg: LocalVLAConfig, step: int, total: int) -> float:
    warm = min(100, max(1, total // 20))
    if step < warm:
        return float(cfg.lr * (step + 1) / warm)
    frac = (step - warm) / max(1, total - warm)
    return float(cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(1.0, frac)))))


def train(data: DemoSet, out: str | os.PathLike, cfg: LocalVLAConfig, *,
          sources: Sequence[str] = (), progress: Callable | None = None,
          stop_after_steps: int | None = None, save_every_steps: int = 200,
          init: str | os.PathLike | None = None) -> dict[str, Any]:
    """Behaviour cloning with an L1 loss on the (H, 7) chunk; resumes from ``out`` if it holds
    a checkpoint of the same config and data. The batch order and augmentation of step ``s``
    are drawn from ``(seed, epoch, s)``, so a resumed run is bit-identical to an uninterrupted
    one. ``stop_after_steps`` ends early (tests; a stand-in for a kill). ``init`` starts from
    another checkpoint's weights (same architecture and vocabulary: fine-tuning, e.g. after a
    DAgger round) instead of a random initialisation; its state standardisation is kept."""
    torch = require("torch", purpose="training the local VLA policy")
    torch.set_num_threads(int(cfg.threads))
    out = Path(out)
    if len(data) < 1:
        raise InputError("no demo frames to train on")
    vocab = build_vocab(data.instructions)
    n = len(data)
    steps_per_epoch = max(1, n // cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    if cfg.aux_weight > 0:
        data.aux_targets(np.arange(1), cfg.aux_rotation)  # names a missing demo field before any work
    fingerprint = {"frames": int(n), "episodes": int(data.episodes),
                   "instructions": list(data.instructions),
                   "action_sum": round(float(np.abs(data.actions).sum()), 3)}
    torch.manual_seed(cfg.seed)
    model = build_model(cfg, len(vocab))
    optim = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ema = build_model(cfg, len(vocab)) if cfg.ema_decay > 0 else None
    step, history, wall = 0, [], 0.0
    if (out / CONFIG_FILE).exists() or out.with_name(out.name + ".old").exists():
        ck = resolve_checkpoint(out)
        meta = read_meta(ck)
        same = {k: v for k, v in meta["config"].items() if k != "threads"} == \
            {k: v for k, v in cfg.to_dict().items() if k != "threads"}  # threads: speed only
        if not same or meta["train"]["data"] != fingerprint:
            raise InputError(f"{out} holds a checkpoint of another config or data set; use another "
                             "--out, or delete it to start over")
        if meta["train"]["step"] >= total:
            info(f"{out}: this training is done (step {meta['train']['step']}/{total}); nothing "
                 f"to do (delete it to train again)")
            return meta["train"] | {"resumed": True, "already_done": True}
        policy_sd = torch.load(ck / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        ts = torch.load(ck / TRAIN_STATE_FILE, map_location="cpu", weights_only=True)
        model.load_state_dict(ts["raw_model"] if ema is not None else policy_sd)
        if ema is not None:
            ema.load_state_dict(policy_sd)
        optim.load_state_dict(ts["optimizer"])
        step, history, wall = int(meta["train"]["step"]), list(meta["train"]["history"]), \
            float(meta["train"]["wall_s"])
        info(f"resuming {out} from step {step}/{total}")
    elif init is not None:
        src = resolve_checkpoint(init)
        src_meta = read_meta(src)
        arch = ("image_size", "use_wrist", "horizon", "channels", "text_dim", "max_tokens", "hidden")
        mine = cfg.to_dict()
        diff = [k for k in arch if src_meta["config"].get(k) != mine[k]]
        if (cfg.aux_weight > 0) != (float(src_meta["config"].get("aux_weight", 0.0)) > 0):
            diff.append("aux_weight (on/off)")
        if cfg.aux_rotation != bool(src_meta["config"].get("aux_rotation", False)):
            diff.append("aux_rotation")
        if diff or list(src_meta["vocab"]) != vocab:
            raise InputError(f"--init {init}: its architecture differs in {diff or ['vocabulary']}; "
                             "fine-tune only from a checkpoint of the same preset and instructions")
        model.load_state_dict(torch.load(src / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    else:
        mean = data.states.mean(0)
        std = np.maximum(data.states.std(0), 1e-3)
        model.state_mean.copy_(torch.from_numpy(mean))
        model.state_std.copy_(torch.from_numpy(std))
    if ema is not None and step == 0:
        ema.load_state_dict(model.state_dict())
    resumed_from = step
    tokens = torch.from_numpy(np.stack([encode_text(s, vocab, cfg.max_tokens)
                                        for s in data.instructions]))
    agent = torch.from_numpy(data.agent)
    wrist = torch.from_numpy(data.wrist) if data.wrist is not None else None
    states = torch.from_numpy(data.states)

    def meta_now() -> dict[str, Any]:
        return {"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "vocab": vocab,
                "instructions": list(data.instructions),
                "train": {"step": step, "total_steps": total, "epoch": step // steps_per_epoch,
                          "epochs": cfg.epochs, "steps_per_epoch": steps_per_epoch,
                          "history": history, "wall_s": round(wall, 2), "data": fingerprint,
                          "sources": [str(s) for s in sources], "synthetic_demos": True,
                          "init": str(init) if init is not None else None}}

    bar = progress(total) if progress else None
    if bar is not None and step:
        bar.update(step)
    model.train()
    t_last = time.perf_counter()
    epoch_loss: list[float] = []
    epoch_aux: list[float] = []
    try:
        while step < total:
            epoch, k = divmod(step, steps_per_epoch)
            perm = np.random.default_rng([cfg.seed, epoch]).permutation(n)
            idx = perm[k * cfg.batch_size:(k + 1) * cfg.batch_size]
            gen = torch.Generator().manual_seed(int(cfg.seed) * 1_000_003 + step)
            target, valid = data.chunks(idx, cfg.horizon)
            ti = torch.from_numpy(idx)
            a = _shift(torch, agent[ti], cfg.shift_pad, gen)
            w = _shift(torch, wrist[ti], cfg.shift_pad, gen) if wrist is not None else None
            st = states[ti]
            if cfg.gripper_dropout > 0:
                drop = torch.rand(len(idx), generator=gen) < cfg.gripper_dropout
                st = st.clone()
                st[drop, 6:8] = model.state_mean[6:8]
            pred, aux = model(a, st, tokens[torch.from_numpy(data.text_ids[idx])], w,
                              return_aux=True)
            diff = (pred - torch.from_numpy(target)).abs()
            if cfg.gripper_switch_weight != 1.0:
                dim_w = torch.ones(len(idx), 1, 7)
                dim_w[torch.from_numpy(data.gripper_switches(idx, cfg.horizon)), :, 6] = \
                    cfg.gripper_switch_weight
                diff = diff * dim_w
            err = diff.mean(-1)
            vm = torch.from_numpy(valid)
            loss = (err * vm).sum() / vm.sum().clamp(min=1.0)
            if aux is not None:
                tgt = torch.from_numpy(data.aux_targets(idx, cfg.aux_rotation))
                known = ~torch.isnan(tgt)  # rotation targets after an expert retry are unknown
                aux_err = torch.nn.functional.smooth_l1_loss(aux[known], tgt[known])
                loss = loss + cfg.aux_weight * aux_err
                epoch_aux.append(float(aux_err.detach()))
            for g in optim.param_groups:
                g["lr"] = _lr_at(cfg, step, total)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            if ema is not None:
                # the usual warm-up: early on, average over the steps there have been
                d = min(cfg.ema_decay, (1.0 + step) / (10.0 + step))
                with torch.no_grad():
                    for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                        pe.lerp_(pm, 1.0 - d)
            step += 1
            epoch_loss.append(float(loss.detach()))
            if bar is not None:
                bar.update(1)
                if hasattr(bar, "set_postfix"):
                    bar.set_postfix(loss=f"{np.mean(epoch_loss[-50:]):.4f}", refresh=False)
            end_of_epoch = step % steps_per_epoch == 0
            if end_of_epoch:
                rec = {"epoch": step // steps_per_epoch, "loss": round(float(np.mean(epoch_loss)), 5)}
                if epoch_aux:
                    rec["aux_loss"] = round(float(np.mean(epoch_aux)), 5)
                history.append(rec)
                epoch_loss, epoch_aux = [], []
            stopping = stop_after_steps is not None and step - resumed_from >= stop_after_steps
            if end_of_epoch or step % save_every_steps == 0 or step == total or stopping:
                now = time.perf_counter()
                wall += now - t_last
                t_last = now
                model.eval()
                if ema is not None:
                    save_checkpoint(out, ema, optim, meta_now(), raw=model)
                else:
                    save_checkpoint(out, model, optim, meta_now())
                model.train()
            if stopping:
                break
    finally:
        if bar is not None:
            bar.close()
    return meta_now()["train"] | {"resumed_from_step": resumed_from, "out": str(out)}
