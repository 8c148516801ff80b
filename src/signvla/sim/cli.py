"""``signvla sim`` subcommands of the simulator alone: list suites, render cameras, init states."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from signvla.argtypes import int_at_least
from signvla.console import info, progress
from signvla.errors import InputError
from signvla.files import atomic_path


def csv_ints(text: str) -> tuple[int, ...]:
    """``--tasks``, the one way every command parses it: comma-separated ids and ranges
    (``0,2,5-7``); whether the ids exist in the suite is checked once the suite is known."""
    ids: list[int] = []
    try:
        for part in (x.strip() for x in text.split(",")):
            if not part:
                continue
            lo, sep, hi = part.partition("-")
            if sep and lo.strip():
                ids.extend(range(int(lo), int(hi) + 1))
            else:
                ids.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated task ids or ranges (0,2,5-7), "
                                         f"got {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError(f"no task id in {text!r}")
    if any(i < 0 for i in ids):
        raise argparse.ArgumentTypeError(f"task ids are >= 0, got {text!r}")
    return tuple(dict.fromkeys(ids))


def suite_list(text: str) -> tuple[str, ...]:
    """``--suite`` of eval, collect and init-states: a name, a comma list, or all (the
    project's own suites); every name is checked here, so a typo fails before any work."""
    from signvla.sim.envs import check_suite
    from signvla.sim.suites import SUITES

    if text == "all":
        return tuple(SUITES)
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    try:
        for s in names:
            check_suite(s)
    except InputError as exc:
        raise argparse.ArgumentTypeError(f"{exc}, all") from None
    if not names:
        raise argparse.ArgumentTypeError(f"no suite name in {text!r}")
    return names


def suite_name(text: str) -> str:
    """One suite name (``--suite`` of render), checked at parse time."""
    from signvla.sim.envs import check_suite

    try:
        return check_suite(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_env_subcommands(sub) -> list[argparse.ArgumentParser]:
    """The ``signvla sim`` subcommands that need only the simulator (list, render, init-states);
    :mod:`signvla.rollout.cli` adds eval and collect, which also need policies."""
    ls = sub.add_parser("list", help="the suites, their tasks, instructions and objects",
                        description="List the suites, their tasks, instructions and objects "
                                    "(the project's tabletop suites and real LIBERO's).")
    ls.add_argument("--suite", default="all", help="suite name or 'all' (default)")

    rd = sub.add_parser("render", help="a PNG of a task's cameras",
                        description="Render a task's agent-view and eye-in-hand cameras to one "
                                    "PNG file.")
    rd.add_argument("--suite", default="object", type=suite_name, help="suite name")
    rd.add_argument("--task", type=int, default=0, help="task id in the suite")
    rd.add_argument("--init-state", type=int, default=0, help="fixed init state of the task")
    rd.add_argument("--size", type=int, default=256, help="camera size in pixels")
    rd.add_argument("--out", default="runs/sim_render.png", metavar="FILE",
                    help="PNG file to write")
    rd.add_argument("--raw", action="store_true",
                    help="LIBERO's raw (upside-down) arrays instead of the upright view")

    gi = sub.add_parser("init-states", help="(re)generate the fixed init states of a suite",
                        description="(Re)generate the fixed init states of the project's suites "
                                    "into --dir, or, for maintainers, into the package's own "
                                    "assets with --in-package.")
    gi.add_argument("--suite", default="all", type=suite_list,
                    help="object, goal, a comma list, or all")
    gi.add_argument("--num", type=int_at_least(1), default=None, help="states per task (default 50)")
    gi.add_argument("--seed", type=int, default=None, help="layout seed (default: the stored one)")
    where = gi.add_mutually_exclusive_group(required=True)
    where.add_argument("--dir", metavar="DIR", default=None, help="output folder")
    where.add_argument("--in-package", action="store_true",
                       help="overwrite the package's own stored init states (maintainers)")
    return [ls, rd, gi]


def run_env_subcommand(args: argparse.Namespace) -> dict[str, Any] | None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    return {"list": _list, "render": _render, "init-states": _init_states}[args.sim_command](args)


def _list(args: argparse.Namespace) -> dict[str, Any]:
    """The project's suites, and real LIBERO's when it is installed (else how to get it)."""
    from signvla.errors import SignVLAError
    from signvla.sim.libero import LIBERO_MAX_STEPS, LIBERO_SUITES, libero_task_specs
    from signvla.sim.libero.expert import covered
    from signvla.sim.suites import SUITES, get_suite, max_steps

    if args.suite not in ("all", *SUITES, *LIBERO_SUITES):
        raise InputError(f"unknown suite {args.suite!r}; choose one of: "
                         f"{', '.join((*SUITES, *LIBERO_SUITES))}, all")
    out: dict[str, Any] = {"ok": True, "suites": {}}
    names = list(SUITES) if args.suite == "all" else [s for s in SUITES if s == args.suite]
    for s in names:
        specs = get_suite(s)
        info(f"suite {s} (the project's own tabletop): {len(specs)} tasks, max_steps {max_steps(s)}")
        for t in specs:
            info(f"  {t.task_id:2d}  {t.instruction:<55s} objects: {', '.join(t.objects)}")
        out["suites"][s] = [t.to_dict() for t in specs]
    real = list(LIBERO_SUITES) if args.suite == "all" else [s for s in LIBERO_SUITES if s == args.suite]
    for s in real:
        try:
            specs = libero_task_specs(s)
        except SignVLAError as exc:
            if args.suite != "all":
                raise  # asked for a real suite by name: the error says how to install it
            info(f"real LIBERO suites ({', '.join(LIBERO_SUITES)}): not available. {exc}")
            out["libero"] = {"available": False, "unavailable": str(exc)}
            break
        out["suites"][s] = [{**t.to_dict(), "scripted_expert": covered(s, t.task_id)} for t in specs]
        out["libero"] = {"available": True}
        n_cov = sum(t["scripted_expert"] for t in out["suites"][s])
        info(f"suite {s} (real LIBERO): {len(specs)} tasks, max_steps {LIBERO_MAX_STEPS[s]}, "
             f"{specs[0].num_init_states} init states each; the scripted expert covers {n_cov}")
        if args.suite == "all" and len(specs) > 10:
            info(f"  (list them with --suite {s})")
            continue
        for t, d in zip(specs, out["suites"][s], strict=True):
            note = "" if d["scripted_expert"] else "   (no scripted expert)"
            info(f"  {t.task_id:2d}  {t.instruction}{note}")
    return out


def _render(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from signvla._optional import require
    from signvla.sim.envs import check_tasks, make_env
    from signvla.sim.tabletop import SimConfig

    check_tasks(args.suite, [args.task])
    if Path(args.out).suffix.lower() != ".png":
        raise InputError(f"--out is a file: a .png path, got {args.out!r}")
    iio = require("imageio.v3", extra="sim")
    env = make_env(args.suite, args.task, SimConfig(image_size=args.size, render=True))
    try:
        obs = env.reset(args.init_state)
        imgs = [obs[k] for k in ("agentview_image", "robot0_eye_in_hand_image")]
    finally:
        env.close()
    if not args.raw:
        from signvla.policy.orientation import to_upright

        imgs = [to_upright(im) for im in imgs]
    out = Path(args.out)
    with atomic_path(out) as tmp:
        iio.imwrite(tmp, np.concatenate(imgs, axis=1))
    info(f"wrote {out}: agent view | eye in hand, {'raw LIBERO arrays' if args.raw else 'upright'}; "
         f"task: {env.task.instruction}")
    return {"png": str(out), "task": env.task.to_dict(), "raw": bool(args.raw)}


def _init_states(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.sim.init_states import NUM_INIT_STATES
    from signvla.sim.layout import DEFAULT_SEED
    from signvla.sim.layout_states import generate_suite

    paths = {}
    for s in args.suite:
        path = generate_suite(s, n=args.num or NUM_INIT_STATES, seed=DEFAULT_SEED if args.seed is None else args.seed,
                              directory=None if args.in_package else Path(args.dir),
                              progress=lambda it, s=s: progress(it, desc=f"{s} tasks"))
        info(f"wrote {path}")
        paths[s] = str(path)
    return {"init_states": paths}
