"""``signvla train-policy``: its options and the training run (the command is registered by the
rollout layer, which adds the simulator-side label hooks; see :mod:`signvla.rollout.cli`)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from signvla.argtypes import int_at_least
from signvla.console import bar_factory, info
from signvla.errors import InputError
from signvla.policy.lerobot import DemoEpisode
from signvla.policy.local_vla.configuration import PRESETS, LocalVLAConfig, get_preset
from signvla.policy.local_vla.data import GraspRotation, load_demos
from signvla.policy.local_vla.modeling import check_checkpoint_out
from signvla.policy.local_vla.train import train


def add_train_policy_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, action="append",
                   help="LeRobot demo folder (signvla sim collect); repeat for several")
    p.add_argument("--out", required=True, help="checkpoint folder (created, or resumed)")
    p.add_argument("--preset", default="small", help=f"one of: {', '.join(PRESETS)} (default small)")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--batch-size", type=int, default=None, help="override the preset's batch size")
    p.add_argument("--lr", type=float, default=None, help="override the preset's learning rate")
    p.add_argument("--seed", type=int_at_least(0), default=None, help="override the preset's seed")
    p.add_argument("--ema-decay", type=float, default=None,
                   help="override the preset's weight moving average (0 = off, e.g. 0.999)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default 1)")
    p.add_argument("--gripper-dropout", type=float, default=None,
                   help="override: probability of hiding the gripper opening from a training frame")
    p.add_argument("--gripper-switch-weight", type=float, default=None,
                   help="override: loss weight of the gripper on chunks where the expert grasps/releases")
    p.add_argument("--max-episodes", type=int, default=None,
                   help="use only the first N episodes of each folder (quick runs)")
    p.add_argument("--match-expert-yaw", action="store_true",
                   help="leave out box grasps that turn outside the scripted expert's yaw window "
                        "(older demos turn the other way on some layouts; docs/local_vla.md)")
    p.add_argument("--init", default=None,
                   help="start from this checkpoint's weights (fine-tuning, e.g. after a DAgger round)")


def resolve_config(args: argparse.Namespace) -> LocalVLAConfig:
    """The preset named by ``--preset`` with the command line's overrides; a clean error names
    a bad preset or value before any demo is read."""
    try:
        cfg = get_preset(args.preset)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    over = {k: getattr(args, k) for k in ("epochs", "batch_size", "lr", "seed", "threads", "ema_decay",
                                          "gripper_dropout", "gripper_switch_weight")
            if getattr(args, k) is not None}
    try:
        return replace(cfg, **over)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def train_policy(args: argparse.Namespace, *, skip: Callable[[DemoEpisode], bool] | None = None,
                 grasp_rotation: GraspRotation | None = None) -> dict[str, Any]:
    """``signvla train-policy``, given the simulator-side hooks by the caller (the rollout
    layer builds them from ``--match-expert-yaw`` and the preset's ``aux_rotation``)."""
    cfg = resolve_config(args)
    check_checkpoint_out(args.out)
    if cfg.aux_rotation and grasp_rotation is None:
        raise InputError(f"preset {args.preset!r} needs grasp-rotation targets; pass a "
                         "grasp_rotation hook (signvla train-policy does)")
    t0 = time.perf_counter()
    data = load_demos(args.data, cfg.image_size, cfg.use_wrist,
                      progress=bar_factory("reading demos", args.quiet),
                      max_episodes=args.max_episodes,
                      grasp_rotation=grasp_rotation if cfg.aux_rotation else None, skip=skip)
    info(f"{data.episodes} demo episodes, {len(data)} frames, {len(data.instructions)} instructions "
         f"(synthetic expert demos); training preset {args.preset!r} for {cfg.epochs} epochs")
    if skip is not None:
        info(f"left out {data.dropped} episodes that grasp a box outside the expert's yaw window")
    if data.grasp_rotation is not None:
        known = float(np.mean(~np.isnan(data.grasp_rotation[:, 0])))
        info(f"grasp-rotation targets known on {known:.1%} of the frames (the rest follow an "
             "expert retry that chose another grasp, and are left out of that loss)")
    res = train(data, args.out, cfg, sources=args.data, progress=bar_factory("training", args.quiet),
                init=args.init)
    res["total_wall_s"] = round(time.perf_counter() - t0, 2)
    last = res["history"][-1]["loss"] if res.get("history") else None
    info(f"checkpoint {args.out}: step {res['step']}/{res['total_steps']}, last epoch loss {last}, "
         f"training wall time {res['wall_s']:.1f} s")
    return res
