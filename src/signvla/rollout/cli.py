"""The commands that join a policy and a simulator: ``signvla sim`` (eval and collect here; list,
render and init-states from :mod:`signvla.sim.cli`), ``train-policy`` (the local VLA with the
expert's simulator-side labels) and ``serve-policy`` (any policy name, the scripted expert too).
"""

from __future__ import annotations

import argparse
from typing import Any

from signvla.console import bar_factory, info
from signvla.errors import InputError
from signvla.files import check_output_kind
from signvla.policy import cli as policy_cli
from signvla.policy.base import PolicyError
from signvla.policy.local_vla import cli as local_vla_cli
from signvla.sim import cli as sim_cli
from signvla.sim.base import RENDER_QUALITIES


def _policy_help() -> str:
    from signvla.rollout.policies import policy_help

    return policy_help()


def policy_name(text: str) -> str:
    """``--policy``, checked at parse time: a typo fails before any environment is built."""
    from signvla.rollout.policies import check_policy_name

    try:
        check_policy_name(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def check_suite_tasks(suites, tasks) -> None:
    """Every ``--tasks`` id exists in every ``--suite`` (before any episode runs)."""
    from signvla.sim.envs import check_tasks

    if tasks is not None:
        for s in suites:
            check_tasks(s, tasks)


class PolicyUnreachable(PolicyError):
    """No episode of an evaluation got an action from its policy."""


# -- signvla sim -----------------------------------------------------------------------------
def add_sim_args(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="sim_command", metavar="{list,eval,collect,render,init-states}")
    sub.required = True
    env_parsers = sim_cli.add_env_subcommands(sub)

    ev = sub.add_parser("eval", help="evaluate a policy with LIBERO's loop; Table III layout",
                        description="Evaluate a policy with LIBERO's episode loop and print the "
                                    "per-task and per-suite success tables (Table III layout). "
                                    "Exits 1 when no episode could reach the policy.")
    ev.add_argument("--suite", default="object", type=sim_cli.suite_list,
                    help="object, goal, a comma list, or all")
    ev.add_argument("--policy", default="scripted", type=policy_name, help=_policy_help())
    ev.add_argument("--episodes", type=int, default=20, help="episodes per task (init states 0..N-1)")
    ev.add_argument("--tasks", type=sim_cli.csv_ints, default=None,
                    help="task ids and ranges, e.g. 0,2,5-7 (default all)")
    ev.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    ev.add_argument("--ray", default=None, metavar="auto|local|ADDRESS",
                    help="shard episodes over a Ray cluster: auto (the one this machine joined), "
                         "local (a private instance with --workers CPUs) or HOST:PORT; same "
                         "results files and resume as --workers")
    ev.add_argument("--max-steps", type=int, default=None, help="override LIBERO's per-suite budget")
    ev.add_argument("--wait-steps", type=int, default=None, help="no-op steps first (default 10)")
    ev.add_argument("--image-size", type=int, default=None,
                    help="camera size for image policies (default: the size the policy was trained "
                         "at where it says so, e.g. 64 for local; else 128)")
    ev.add_argument("--replan-steps", type=int, default=None, help="actions executed per chunk")
    ev.add_argument("--render-quality", choices=RENDER_QUALITIES, default=None,
                    help="camera render settings: fast (no shadows, reflections, multisampling) or full; default: "
                         "the simulator's own (tabletop fast, real LIBERO full: LIBERO's renderer)")
    ev.add_argument("--video", metavar="DIR", default=None, help="write one MP4 per episode")
    ev.add_argument("--out", metavar="DIR", default=None,
                    help="episodes.jsonl + results.json here; rerun to resume")

    co = sub.add_parser("collect", help="record demos as a LeRobot dataset (expert, DART, DAgger)",
                        description="Record demonstrations as a LeRobot dataset: the scripted "
                                    "expert, DART noise injection, or a DAgger round.")
    co.add_argument("--suite", default="object", type=sim_cli.suite_list,
                    help="object, goal, a comma list, or all")
    co.add_argument("--episodes", type=int, default=None,
                    help="init states per task (default 10; or give --last)")
    co.add_argument("--first", type=int, default=0,
                    help="first init state (evaluation uses 0..episodes-1: start past them to "
                         "hold them out)")
    co.add_argument("--last", type=int, default=None,
                    help="last init state, inclusive; past 49 (the stored states) further layouts "
                         "are drawn from the same seed, for training data only")
    co.add_argument("--tasks", type=sim_cli.csv_ints, default=None,
                    help="task ids and ranges, e.g. 0,2,5-7 (default all)")
    co.add_argument("--out", required=True, metavar="DIR",
                    help="LeRobot dataset folder (created or resumed)")
    co.add_argument("--policy", default="scripted", type=policy_name,
                    help="demonstrator (labels every step); " + _policy_help())
    co.add_argument("--image-size", type=int, default=128, help="recorded camera size (LeRobot LIBERO: 256)")
    co.add_argument("--render-quality", choices=RENDER_QUALITIES, default=None,
                    help="camera render settings: fast (no shadows, reflections, multisampling) or full; default: "
                         "the simulator's own (tabletop fast, real LIBERO full: LIBERO's renderer)")
    co.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    co.add_argument("--ray", default=None, metavar="auto|local|ADDRESS",
                    help="shard episodes over a Ray cluster (as for sim eval)")
    co.add_argument("--keep-failures", action="store_true", help="also keep unsuccessful episodes")
    co.add_argument("--noise", type=float, default=0.0,
                    help="DART: std of Gaussian noise on the executed position actions (labels stay "
                         "clean); 0.3 keeps the expert at 16/16 successes on a sample")
    co.add_argument("--learner", default=None,
                    help="DAgger round: this policy (local:PATH, or a checkpoint folder) drives, "
                         "the demonstrator labels; failures are kept")
    co.add_argument("--beta", type=float, default=0.0,
                    help="DAgger: probability that the demonstrator's own action runs at a step")
    co.add_argument("--replan-steps", type=int, default=None,
                    help="DAgger: learner actions executed per chunk (default: the learner's advice)")

    for sp in (*env_parsers, ev, co):  # accept the common flags after the sub-command too
        sp.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                        help="print one machine-readable JSON object on stdout")
        sp.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress bars or status lines")


def cmd_sim(args: argparse.Namespace) -> dict[str, Any] | None:
    if args.sim_command == "eval":
        return _eval(args)
    if args.sim_command == "collect":
        return _collect(args)
    return sim_cli.run_env_subcommand(args)


def _eval(args: argparse.Namespace) -> dict[str, Any]:
    import os

    from signvla.rollout.evaluate import EvalConfig, evaluate, format_tables
    from signvla.sim.base import NUM_WAIT_STEPS

    os.environ.setdefault("MUJOCO_GL", "egl")
    check_suite_tasks(args.suite, args.tasks)
    check_output_kind(args.out, "--out", own=("episodes.jsonl", "config.json"))
    cfg = EvalConfig(suites=args.suite, policy=args.policy, episodes=args.episodes, tasks=args.tasks,
                     workers=args.workers, ray=args.ray, max_steps=args.max_steps,
                     num_wait_steps=NUM_WAIT_STEPS if args.wait_steps is None else args.wait_steps,
                     image_size=args.image_size, replan_steps=args.replan_steps,
                     video_dir=args.video, out_dir=args.out, render_quality=args.render_quality)
    result = evaluate(cfg, progress=bar_factory("episodes", args.quiet))
    info(format_tables(result))
    info(f"wall time {result.wall_s:.1f} s ({len(result.episodes)} episodes, {cfg.pool.describe()})")
    out = {"ok": True, **result.to_dict()}
    g = result.gave_out
    if g is not None:
        kept = (f"; the {len(result.episodes)} finished episode(s) are kept in {cfg.out_dir} "
                f"(rerun to go on)" if cfg.out_dir else
                f"; {len(result.episodes)} episode(s) had finished")
        how = "stopped answering" if result.episodes else "gave no action"
        raise PolicyUnreachable(f"policy {cfg.policy!r} {how} in {g['suite']} task "
                                f"{g['task_id']} (init state {g['init_state']}): {g['error']}"
                                f"{kept}")
    unreached = result.unreached_policy()
    if unreached:
        # every episode failed at the policy (refused, timed out): a 0% that says nothing about
        # the policy, so it is an error, not a result
        raise PolicyUnreachable(f"no episode reached policy {cfg.policy!r}: {unreached}")
    return out


def _collect(args: argparse.Namespace) -> dict[str, Any]:
    import os

    from signvla.rollout.collect import CollectConfig, collect, learner_name

    os.environ.setdefault("MUJOCO_GL", "egl")
    check_suite_tasks(args.suite, args.tasks)
    check_output_kind(args.out, "--out", own=("meta/info.json",))
    if args.beta and not args.learner:
        raise InputError(f"--beta {args.beta} is DAgger's mixing probability; it needs --learner")
    if args.last is not None and args.episodes is not None:
        raise InputError("give --episodes or --last, not both")
    if args.last is not None:
        if args.last < args.first:
            raise InputError(f"--last {args.last} is before --first {args.first}")
        episodes = args.last - args.first + 1
    else:
        episodes = 10 if args.episodes is None else args.episodes
    cfg = CollectConfig(suites=args.suite, out=args.out, episodes=episodes, first=args.first,
                        tasks=args.tasks, policy=args.policy, image_size=args.image_size,
                        workers=args.workers, ray=args.ray, keep_failures=args.keep_failures,
                        noise=args.noise,
                        learner=learner_name(args.learner) if args.learner else None,
                        beta=args.beta, replan_steps=args.replan_steps,
                        render_quality=args.render_quality)
    res = collect(cfg, progress=bar_factory("demos", args.quiet))
    info(f"recorded {res.recorded} episodes ({res.failed} failed, {res.skipped_existing} "
         f"already there); dataset now {res.total_episodes} episodes, {res.total_frames} frames "
         f"in {res.out} ({res.wall_s:.1f} s)")
    return res.to_dict()


# -- signvla train-policy --------------------------------------------------------------------
add_train_policy_args = local_vla_cli.add_train_policy_args


def cmd_train_policy(args: argparse.Namespace) -> dict[str, Any]:
    """The local VLA's training run, with the scripted expert's labels where asked for: the
    yaw-window filter (``--match-expert-yaw``) and the grasp-rotation targets (presets with
    ``aux_rotation``) are computed in the simulator."""
    from signvla.sim import expert_labels

    cfg = local_vla_cli.resolve_config(args)  # a bad preset or value fails before any work
    return local_vla_cli.train_policy(
        args, skip=expert_labels.skip_outside_yaw_window() if args.match_expert_yaw else None,
        grasp_rotation=expert_labels.grasp_rotation_targets if cfg.aux_rotation else None)


# -- signvla serve-policy --------------------------------------------------------------------
add_serve_policy_args = policy_cli.add_serve_policy_args


def cmd_serve_policy(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.rollout.policies import make_policy

    policy_cli.check_serve_policy_args(args)
    try:
        policy = make_policy(args.policy)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    return policy_cli.serve_policy(args, policy)
