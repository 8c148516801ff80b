"""`signvla serve`: arguments, the configuration they make, and the foreground server."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import threading
import time

from signvla.app.web.auth import MIN_TOKEN_LEN, TOKEN_ENV, is_loopback
from signvla.app.web.config import ServeConfig
from signvla.app.web.server import WebServer
from signvla.app.web.state import WebApp
from signvla.console import info, warn
from signvla.errors import InputError, SignVLAError
from signvla.recognition.handedness import LEFT_HANDED_HELP


def add_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1",
                   help="bind address (default 127.0.0.1; anything else needs --token)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 = any)")
    p.add_argument("--token", default=None,
                   help=f"shared secret every connection must present (>= {MIN_TOKEN_LEN} "
                        f"characters; default: ${TOKEN_ENV}); open the page as /?token=T")
    from signvla.app.cli import DEFAULT_TASK, policy_help, suite_help
    from signvla.recognition.predict import DEFAULT_CHECKPOINT, checkpoint_help

    p.add_argument("--suite", default="object", help=suite_help() + " (default object)")
    p.add_argument("--task", type=int, default=DEFAULT_TASK,
                   help=f"task of the suite whose scene is on the table (default {DEFAULT_TASK}: "
                        f"the butter)")
    p.add_argument("--init-state", type=int, default=0, help="fixed init state of the task")
    p.add_argument("--policy", default="scripted", help=policy_help() + " (default scripted)")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help=checkpoint_help())
    p.add_argument("--left-handed", action="store_true",
                   help=LEFT_HANDED_HELP)
    p.add_argument("--preset", default="live",
                   help="stability buffer preset (default live: the paper's + no double commits)")
    p.add_argument("--confirm", choices=("yes", "none"), default="yes",
                   help="'yes': commands wait for YES; 'none': execute at once")
    p.add_argument("--view-fps", type=float, default=4.0,
                   help="robot camera frames per second sent to the page (default 4)")
    p.add_argument("--view-size", type=int, default=224, help="robot camera size (default 224)")
    p.add_argument("--max-in-flight", type=int, default=3,
                   help="camera frames the page may have unanswered before it drops (default 3)")
    p.add_argument("--sequential", action="store_true",
                   help="the whole sign side on one thread, one frame after another (default: "
                        "decoding and MediaPipe of the next frame overlap the rest of this one)")


def config_from_args(args: argparse.Namespace) -> ServeConfig:
    token = args.token if args.token is not None else (os.environ.get(TOKEN_ENV) or None)
    try:
        return ServeConfig(host=args.host, port=args.port, token=token, suite=args.suite,
                           task=args.task, init_state=args.init_state, policy=args.policy,
                           checkpoint=args.checkpoint, left_handed=args.left_handed,
                           preset=args.preset, confirm=args.confirm,
                           view_fps=args.view_fps, view_size=args.view_size,
                           max_in_flight=args.max_in_flight, pipelined=not args.sequential)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def summary_lines(result: dict) -> list[str]:
    """What Ctrl-C prints (docs/webapp.md): how long, who, how many frames, signs, the
    instructions run and whether the task was done."""
    run = result.get("run") or {}
    lines = [f"served {result['uptime_s']:.0f} s: {result['connections']} connection(s), "
             f"{result['frames']} camera frames, {result['stops']} STOP(s)"]
    if result.get("error"):
        lines.append(f"the runtime did not start: {result['error']}")
    elif result.get("started") is False:
        lines.append("stopped while the runtime was still starting (nothing ran)")
    if run:
        glosses = " ".join(run.get("glosses") or []) or "(none)"
        lines.append(f"signs read: {glosses}")
        scenes = run.get("scenes") or [run]
        for k, scene in enumerate(scenes, 1):
            head = f"scene {k} of {len(scenes)}: " if len(scenes) > 1 else ""
            for ins in scene.get("instructions") or []:
                lines.append(f"{head}instruction at step {ins.get('step')}: "
                             f"{ins.get('instruction')}")
            done = (f"yes (control step {scene.get('success_step')})" if scene.get("success")
                    else "no")
            lines.append(f"{head}task done: {done}; {scene.get('control_steps') or 0} control "
                         f"steps")
    return lines


def cmd_serve(args: argparse.Namespace) -> dict:
    from signvla.app.checks import check_app_names

    config = config_from_args(args)
    # a bad name ends the command here, before the page exists (it used to serve a broken page)
    check_app_names(suite=config.suite, task=config.task, policy=config.policy,
                    checkpoint=config.checkpoint, preset=config.preset)
    from signvla.sim.envs import check_init_state

    check_init_state(config.suite, config.task, config.init_state)
    from signvla._optional import require

    require("websockets", extra="web", purpose="signvla serve")
    app = WebApp(config)
    web = WebServer(app)

    async def main() -> None:
        # Ctrl-C / SIGTERM end the server through this event, on the loop, so shutdown takes
        # one ordered path (close the listener and the pages, then the runtime) instead of
        # depending on where a KeyboardInterrupt lands.
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, stop.set)
        await web.start()
        shown = "127.0.0.1" if config.host in ("0.0.0.0", "::") else config.host
        url = f"http://{shown}:{web.port}/" + (f"?token={config.token}" if config.token else "")
        info(f"SignVLA web app on {url}  (suite {config.suite}, task {config.task}, policy "
             f"{config.policy}; Ctrl-C stops)")
        if not is_loopback(config.host):
            warn(f"listening on {config.host}: anyone who can reach this port and has the token "
                 f"can drive the robot")
        threading.Thread(target=app.load, name="signvla-load", daemon=True).start()
        await stop.wait()
        info("stopping (Ctrl-C): closing the page and the robot")
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(web.stop(), 10)

    t0 = time.monotonic()
    try:
        asyncio.run(main())
    except KeyboardInterrupt:  # where the loop could not take the signal itself
        info("stopping")
    except OSError as exc:
        raise SignVLAError(f"cannot listen on {config.host}:{config.port}: {exc}") from None
    # Closing the robot is bounded (the load: 60 s at most; the control thread: 5 s): a second
    # Ctrl-C stops waiting for a runtime still loading, and the summary is still printed; a
    # third leaves at once.
    hurry = threading.Event()

    def _again(signum, frame) -> None:
        if hurry.is_set():
            raise KeyboardInterrupt
        hurry.set()
        warn("stopping: closing the robot first, then the summary (Ctrl-C again to leave now)")

    prev = None
    with contextlib.suppress(ValueError):  # not the main thread: no handler of our own
        prev = signal.signal(signal.SIGINT, _again)
    try:
        end = time.monotonic() + 60
        while not app.ready.wait(0.1) and not hurry.is_set() and time.monotonic() < end:
            pass
        loaded = app.ready.is_set()
        result = app.close() or {}
    finally:
        if prev is not None:
            signal.signal(signal.SIGINT, prev)
    summary = {"ok": app.load_error is None, "host": config.host, "port": web.port,
               "uptime_s": round(time.monotonic() - t0, 1), "connections": app.connections,
               "frames": app.stats["frames"], "stops": app.stats["stops"],
               "error": app.load_error, "run": result, "started": loaded}
    for line in summary_lines(summary):
        info(line)
    if app.load_error is not None:  # the page said so while it ran; the exit says it too
        summary["_exit_code"] = 1
    return summary


__all__ = ["add_serve_args", "cmd_serve", "config_from_args", "summary_lines"]
