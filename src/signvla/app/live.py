"""`signvla run`: the sign-to-robot loop on a live source (threads) or a video (lockstep)."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

from signvla.console import info, warn


def run_live(args: argparse.Namespace) -> dict[str, Any]:
    from signvla._optional import require
    from signvla.app.pipeline import build_pipeline
    from signvla.app.runtime import InstructionSlot, LiveRuntime, RobotController, RuntimeConfig
    from signvla.rollout.episode import sim_config_for
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env
    from signvla.sources import open_source
    from signvla.stream.overlay import draw_hands, draw_panel, put_text

    is_camera = str(args.source).startswith("webcam:")
    if not (args.realtime or is_camera):
        # A recorded video: the deterministic lockstep driver of the demo.
        from signvla.app.demo import DemoConfig, run_demo

        # --out is the MP4 file here too; the report and frames go beside it
        folder = (os.path.dirname(args.out) or ".") if args.out else "runs/run"
        cfg = DemoConfig(source=args.source, suite=args.suite, task_id=args.task,
                         policy=args.policy, checkpoint=args.checkpoint, fps=args.fps,
                         confirm_sign="YES" if args.confirm == "yes" else "",
                         out=folder)
        r = run_demo(cfg)
        if args.out and r.get("video") and os.path.abspath(r["video"]) != os.path.abspath(args.out):
            os.replace(r["video"], args.out)
            r["video"] = args.out
        return r
    cv2 = require("cv2")
    src = open_source(args.source, fps=args.fps)
    w, h = src.size
    pipeline = build_pipeline(args.checkpoint, args.suite, "live", args.confirm,
                              mirrored=args.mirrored, aspect=w / h if w and h else 1.0,
                              left_handed=args.left_handed)
    policy = make_policy(args.policy)
    env = make_env(args.suite, args.task, sim_config_for(policy.metadata))
    controller = RobotController(env, policy, InstructionSlot(), RuntimeConfig())
    rt = LiveRuntime(pipeline, controller)
    show = not args.headless and bool(os.environ.get("DISPLAY"))
    if not args.headless and not show:
        warn("no DISPLAY: running headless")
    writer = None
    if args.out:
        from signvla.app.video import VideoWriter

        writer = VideoWriter(args.out, fps=src.fps or 30.0)
    info(f"live: {src.name} -> {args.checkpoint} -> {args.policy} on {args.suite} task "
         f"{args.task}; press q to quit")
    rt.start_control()
    t0 = time.monotonic()
    # The camera is read and MediaPipe runs on threads of their own (the oldest waiting frame
    # is dropped when the sign side falls behind a camera); the rest of the sign side and the
    # slot hand-over run here, frame by frame in order.
    try:
        with pipeline.run(src, consume=rt.process_landmarks) as run:
            for frame, out in run:
                for c in ([out.commit] if out.commit else []):
                    info(f"commit {c.gloss} (p={c.confidence:.2f})")
                if show or writer is not None:
                    img = frame.image.copy()
                    draw_hands(img, out.hands.landmarks, out.hands.present)
                    cur = rt.slot.get().instruction or ""
                    draw_panel(img, pipeline.top(3), [c.gloss for c in pipeline.commits], "", cur)
                    view = rt.latest_view
                    if view is not None:
                        robot = cv2.resize(np.ascontiguousarray(view), (img.shape[0], img.shape[0]))
                        step = rt.latest_step
                        if step is not None:
                            put_text(robot, f"{step.mode} step {step.index}", (10, 24), 0.55)
                        img = np.concatenate([img, robot], axis=1)
                    if writer is not None:
                        writer.write(img)
                    if show:
                        cv2.imshow("SignVLA", img[:, :, ::-1])
                        if cv2.waitKey(1) & 0xFF in (27, ord("q")):
                            break
                if args.max_seconds and time.monotonic() - t0 > args.max_seconds:
                    break
    finally:
        src.close()
        result = rt.close()
        env.close()
        pipeline.extractor.close()
        if writer is not None:
            writer.close()
        if show:
            cv2.destroyAllWindows()
    d = result.to_dict()
    d["ok"] = True
    d["video"] = args.out
    return d
