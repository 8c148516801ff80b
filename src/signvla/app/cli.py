"""App commands: `signvla demo`, `signvla run`, `signvla evaluate-e2e`.

(`signvla serve` is in :mod:`signvla.app.web.cli`, `signvla stream` in
:mod:`signvla.app.stream_cli`.)
"""

from __future__ import annotations

import argparse

from signvla.app.checks import FPS_HELP
from signvla.argtypes import float_above
from signvla.recognition.handedness import LEFT_HANDED_HELP
from signvla.recognition.predict import DEFAULT_CHECKPOINT, checkpoint_help

#: the scene every command puts on the table by default: object task 6, the butter, which the
#: demo's default command (PICK BUTTER PUT IN BASKET) names
DEFAULT_TASK = 6


def policy_help() -> str:
    from signvla.rollout.policies import policy_help as help_text

    return help_text()


def suite_help() -> str:
    from signvla.app.checks import scene_suites

    return "suite whose scene is on the table: " + ", ".join(scene_suites())


def resolve_demo_suite(suite: str, policy: str = "scripted") -> tuple[str, str]:
    """(suite, policy) for the demo. ``auto``: the suite a policy was trained for where it says
    (the shipped ``local`` VLA's header: real LIBERO-Object); else real LIBERO-Object, the
    paper's benchmark, where LIBERO is installed (the set-up installs it); else the project's
    tabletop ``object`` suite, saying why. Without LIBERO the shipped learned policy cannot run
    (it knows only LIBERO-Object's pictures), so ``auto`` then runs the scripted expert in the
    tabletop suite, saying so."""
    if suite != "auto":
        return suite, policy
    from signvla.console import warn
    from signvla.rollout.policies import check_policy_name, policy_suites
    from signvla.sim.libero import INSTALL_HELP, libero_available

    check_policy_name(policy)
    trained = policy_suites(policy)
    if trained:
        if trained[0].startswith("libero_") and not libero_available():
            warn(f"real LIBERO is not available ({INSTALL_HELP}), and policy {policy!r} was "
                 f"trained in {trained[0]} only: the demo runs the scripted expert in the "
                 f"project's tabletop 'object' suite instead")
            return "object", "scripted"
        return trained[0], policy
    if libero_available():
        return "libero_object", policy
    warn(f"real LIBERO is not available, so the demo runs in the project's tabletop 'object' "
         f"suite ({INSTALL_HELP})")
    return "object", policy


def add_demo_args(p: argparse.ArgumentParser) -> None:
    from signvla.app.demo import DemoConfig as DemoDefaults  # one place for the defaults

    p.add_argument("--command", default=DemoDefaults.command,
                   help=f"glosses the synthetic signer signs (default: {DemoDefaults.command})")
    p.add_argument("--confirm-sign", default="YES",
                   help="confirmation sign appended to the command ('' = execute without YES)")
    p.add_argument("--suite", default="auto",
                   help="auto (the suite the policy was trained in, for the shipped learned one "
                        "real LIBERO-Object; else real LIBERO-Object where installed, else the "
                        "tabletop 'object' suite) or a " + suite_help())
    p.add_argument("--task", type=int, default=None,
                   help="task id of the scene (default: the task the command names)")
    p.add_argument("--policy", default=DemoDefaults.policy,
                   help=policy_help() + f" (default {DemoDefaults.policy}: the shipped learned "
                   "VLA, trained in real LIBERO-Object; scripted: the privileged expert, which "
                   "with --suite auto runs in real LIBERO-Object too)")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help=checkpoint_help())
    p.add_argument("--source", default="synthetic",
                   help="'synthetic' (rendered signer) or a video file / image folder")
    p.add_argument("--fps", type=float, default=None, help=FPS_HELP.format(extra=""))
    p.add_argument("--signer", type=int, default=100, help="synthetic signer id (>= 100: never seen in training)")
    p.add_argument("--seed", type=int, default=0, help="synthetic signer seed")
    p.add_argument("--init-state", type=int, default=None,
                   help="fixed initial state of the task (default 0; for the shipped learned "
                        "policy the first evaluation init state it succeeded from on the task)")
    p.add_argument("--out", default="runs/demo", metavar="DIR",
                   help="output folder: demo.mp4, signer.mp4, report.md/json, frame_*.png")
    p.add_argument("--view-size", type=int, default=256, help="robot camera size in the video")
    p.add_argument("--max-steps", type=int, default=None,
                   help="control steps per instruction (default: the suite's LIBERO maximum)")


def cmd_demo(args: argparse.Namespace) -> dict:
    from signvla.app.checks import check_dir_out, check_fps
    from signvla.app.demo import DemoConfig, run_demo
    from signvla.console import info

    check_dir_out("--out", args.out, "demo.mp4")
    check_fps(args.fps, args.source)
    suite, policy = resolve_demo_suite(args.suite, args.policy)
    cfg = DemoConfig(command=args.command, confirm_sign=args.confirm_sign, suite=suite,
                     task_id=args.task, policy=policy, checkpoint=args.checkpoint,
                     source=args.source, fps=args.fps, signer=args.signer, seed=args.seed,
                     init_state=args.init_state, out=args.out, view_size=args.view_size,
                     max_steps=args.max_steps, quiet=args.quiet)
    r = run_demo(cfg)
    info(f"recognised: {' '.join(r['recognized_glosses']) or '(none)'}")
    info(f"instruction: {r['instruction']!r} (correct: {r['instruction_correct']})")
    info(f"task success: {r['success']}  |  video: {r['video']}  |  report: "
         f"{cfg.out}/report.md  |  {r['wall_s']:.0f} s")
    if not r["success"]:
        from signvla.console import warn

        warn("the episode did not succeed; see the report for which stage failed "
             "(recognised glosses, instruction, task success)")
    return r


def add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--source", default="webcam:0", help="webcam:N, a video file or an image folder")
    p.add_argument("--fps", type=float, default=None, help=FPS_HELP.format(extra=""))
    p.add_argument("--policy", default="scripted", help=policy_help())
    p.add_argument("--suite", default="object", help=suite_help())
    p.add_argument("--task", type=int, default=DEFAULT_TASK,
                   help=f"task of the suite whose scene is on the table (default {DEFAULT_TASK})")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help=checkpoint_help())
    p.add_argument("--confirm", choices=("yes", "none"), default="yes",
                   help="'yes': commands wait for the YES sign")
    p.add_argument("--mirrored", action="store_true", help="frames are selfie-mirrored")
    p.add_argument("--left-handed", action="store_true",
                   help=LEFT_HANDED_HELP)
    p.add_argument("--headless", action="store_true", help="no window; write --out instead")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the side-by-side MP4 to this file (.mp4)")
    p.add_argument("--realtime", action="store_true",
                   help="threads and wall clock (default for webcams); else lockstep with the video")
    p.add_argument("--max-seconds", type=float_above(0), default=None, help="stop after this long")


def cmd_run(args: argparse.Namespace) -> dict:
    from signvla.app.checks import check_app_names, check_file_out, check_fps
    from signvla.app.live import run_live

    check_file_out("--out", args.out, (".mp4",))
    check_fps(args.fps, args.source)
    check_app_names(suite=args.suite, task=args.task, policy=args.policy,
                    checkpoint=args.checkpoint, source=args.source)
    return run_live(args)


def add_evaluate_e2e_args(p: argparse.ArgumentParser) -> None:
    from signvla.sim.cli import csv_ints

    p.add_argument("--suite", default="object", help=suite_help())
    p.add_argument("--episodes", type=int, default=2, help="episodes per task")
    p.add_argument("--tasks", type=csv_ints, default=None,
                   help="task ids and ranges, e.g. 0,2,5-7 (default: every signable task)")
    p.add_argument("--policy", default="scripted", help=policy_help())
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help=checkpoint_help())
    p.add_argument("--out", default="runs/e2e", metavar="DIR",
                   help="output folder: e2e.json, e2e.md, one folder per episode")
    p.add_argument("--signer-base", type=int, default=100,
                   help="synthetic signers are drawn from this id upward (held out from training)")


def cmd_evaluate_e2e(args: argparse.Namespace) -> dict:
    from signvla.app.checks import check_app_names, check_dir_out
    from signvla.app.e2e import evaluate_e2e

    check_dir_out("--out", args.out, "e2e.json")
    check_app_names(suite=args.suite, tasks=args.tasks, policy=args.policy,
                    checkpoint=args.checkpoint)
    if args.episodes < 1:
        from signvla.errors import InputError

        raise InputError(f"--episodes must be >= 1, got {args.episodes}")
    from signvla.recognition.predict import load_recognizer

    load_recognizer(args.checkpoint, threads=1)  # unreadable: say so before any episode renders
    return evaluate_e2e(args)

