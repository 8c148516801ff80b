"""The main job: a synthetic signer's video commands the simulated robot, end to end.

Real parts all the way: the signer is rendered to RGB video, the real MediaPipe Hands reads it,
the trained Attn-LSTM recognizes signs on a sliding window, the paper's buffer commits them, the
grammar + YES confirmation produce the instruction, and the policy drives the Panda in the
tabletop suite. Only the signer is synthetic (and labelled so in the video and the report).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signvla.console import bar_factory, info, progress_bar
from signvla.errors import InputError
from signvla.files import atomic_path, atomic_write_text
from signvla.recognition.predict import DEFAULT_CHECKPOINT


@dataclass(frozen=True)
class DemoConfig:
    """One demo run."""

    # glosses the synthetic signer signs: the paper's butter task in real LIBERO-Object
    # (signable with command signs alone), where the shipped learned policy was trained
    command: str = "PICK BUTTER PUT IN BASKET"
    confirm_sign: str = "YES"  # appended confirmation sign ("" = none, and no confirmation rule)
    suite: str = "object"  # tabletop suite (object, goal)
    task_id: int | None = None  # scene task; None = the task the command names
    # any policy name: local (the shipped learned VLA), scripted, local:PATH, gr00t://HOST:PORT, ...
    policy: str = "local"
    checkpoint: str = DEFAULT_CHECKPOINT  # recognizer: embedded name or checkpoint path
    source: str = "synthetic"  # "synthetic" (rendered signer) or a video file / folder / webcam:N
    # frame rate of a video / image-folder source whose own is missing or wrong (None: its own:
    # a video's timestamps, 30 fps for a folder)
    fps: float | None = None
    signer: int = 100  # synthetic signer id (>= 100: never seen in training)
    seed: int = 0  # synthetic signer seed
    # fixed initial state of the task; None: 0, or for a shipped learned policy the first of the
    # evaluation init states it succeeded from on this task (measured, not hoped; the report says
    # how often it succeeded there)
    init_state: int | None = None
    out: str = "runs/demo"  # output folder
    view_size: int = 256  # robot camera size in the video
    preset: str = "live"  # stability buffer preset (the paper's buffer + a same-gloss repeat gap)
    max_steps: int | None = None  # control steps per instruction (None: suite's LIBERO max)
    record_video: bool = True  # write the side-by-side MP4 (False: faster, for evaluations)
    quiet: bool = False  # no progress bars (the CLI's --quiet)
    # MediaPipe reads the next frames on its own thread while the rest of the sign side and the
    # robot run (lossless: the same result as False, only sooner); False: one thread.
    pipelined: bool = True

    def __post_init__(self) -> None:
        if not self.command.strip():
            raise ValueError("DemoConfig.command must name at least one gloss")
        if self.task_id is not None and self.task_id < 0:
            raise ValueError(f"DemoConfig.task_id must be >= 0, got {self.task_id!r}")
        if self.init_state is not None and self.init_state < 0:
            raise ValueError(f"DemoConfig.init_state must be >= 0, got {self.init_state!r}")
        if not 64 <= self.view_size <= 1024:
            raise ValueError(f"DemoConfig.view_size must be in 64..1024, got {self.view_size!r}")
        if self.fps is not None and not 1 <= self.fps <= 240:
            raise ValueError(f"DemoConfig.fps must be in 1..240, got {self.fps!r}")


#: seconds the final frame (SUCCESS or the failure) stays on screen at the end of the video
HOLD_RESULT_S = 2.0


def fit_text(img: np.ndarray, text: str, org: tuple[int, int], scale: float,
             col=(255, 255, 255), thick: int = 1, right: int | None = None) -> None:
    """``put_text``, shrunk until it ends before ``right`` (default: the image's right edge
    less a margin), so no line of the video runs off its panel."""
    cv2 = __import__("cv2")
    from signvla.stream.overlay import put_text

    limit = (img.shape[1] if right is None else right) - org[0] - 8
    while scale > 0.3:
        (w, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        if w <= limit:
            break
        scale *= 0.92
    put_text(img, text, org, scale, col, thick)


class Compositor:
    """Side-by-side frames: the annotated signer | the robot's agent-view camera.

    Layout of the signer half, so nothing overlaps: the top-3 probabilities (top left), the
    SYNTHETIC label (top right), "signing finished" in the middle, then from the bottom up the
    current instruction or a pending command, the "sign YES / NO" prompt, the committed signs."""

    def __init__(self, writer, env, pipeline, policy_name: str, task_text: str,
                 view_size: int, synthetic: bool, control_hz: float = 20.0) -> None:
        self.writer = writer
        self.env = env
        self.pipeline = pipeline
        self.policy_name = policy_name
        self.task_text = task_text
        self.view_size = view_size
        self.synthetic = synthetic
        self.control_hz = control_hz
        self.signer: np.ndarray | None = None
        self.signing_done = False
        self.instruction = ""
        self.pending = ""
        self.status = ""
        self.snapshots: dict[str, np.ndarray] = {}

    def on_frame(self, frame, out) -> None:
        from signvla.stream.live import event_to_dict
        from signvla.stream.overlay import draw_hands, draw_panel

        for ev in out.events:
            d = event_to_dict(ev)
            if d["event"] == "InstructionConfirmed":
                self.instruction, self.pending, self.status = d["instruction"], "", ""
            elif d["event"] == "CommandPending":
                self.pending, self.status = d["instruction"], ""
            elif d["event"] == "Stop":
                self.instruction, self.pending, self.status = "", "", "STOP"
            elif d["event"] in ("Discarded", "Expired"):
                self.pending = ""
            elif d["event"] == "Rejected":
                self.status = f"rejected: {d.get('reason', '')}"
        img = frame.image.copy()
        h, w = img.shape[:2]
        draw_hands(img, out.hands.landmarks, out.hands.present)
        draw_panel(img, self.pipeline.top(3), [c.gloss for c in self.pipeline.commits])
        scale = max(0.45, w / 1100)
        if self.pending:
            fit_text(img, "pending - sign YES to run it, NO to discard:", (10, h - 70),
                     scale, (255, 220, 120))
            fit_text(img, self.pending, (10, h - 10), scale, (255, 220, 120))
        elif self.instruction:
            fit_text(img, f"instruction: {self.instruction}", (10, h - 10), scale, (120, 255, 120))
        elif self.status:
            fit_text(img, self.status, (10, h - 10), scale, (255, 160, 160))
        self.signer = img

    def _left(self, h: int) -> np.ndarray:
        from signvla.stream.overlay import put_text

        left = (self.signer.copy() if self.signer is not None
                else np.zeros((h, int(h * 4 / 3), 3), np.uint8))
        w = left.shape[1]
        if self.signing_done:
            left = (left * 0.55).astype(np.uint8)
            put_text(left, "signing finished", (int(w * 0.3), h // 2), 0.8, (255, 255, 255), 2)
        put_text(left, "SYNTHETIC SIGNER" if self.synthetic else "SIGNER", (w - 170, 22), 0.55,
                 (255, 200, 120), 1)
        return left

    def on_step(self, rec, obs) -> None:
        cv2 = __import__("cv2")
        from signvla.policy.orientation import to_upright
        from signvla.stream.overlay import put_text

        # people see the upright view (as sim render and the web page show it), not the
        # mirrored orientation a policy gets
        view = to_upright(self.env.render(("agentview",), self.view_size)["agentview_image"])
        h = self.signer.shape[0] if self.signer is not None else 480
        robot = cv2.resize(np.ascontiguousarray(view), (h, h), interpolation=cv2.INTER_LINEAR)
        left = self._left(h)
        mode = {"act": "acting", "stop-hold": "STOPPED (holding)", "fault-hold":
                "POLICY FAULT (holding)", "wait": "settling", "idle": "waiting for a command"}
        put_text(robot, f"robot: {mode.get(rec.mode, rec.mode)}  step {rec.index}", (10, 24), 0.55)
        fit_text(robot, f"policy: {self.policy_name}", (10, 48), 0.5)
        if rec.instruction:
            fit_text(robot, rec.instruction, (10, h - 14), 0.5, (120, 255, 120))
        if rec.success:
            put_text(robot, "SUCCESS", (10, h - 44), 0.9, (80, 255, 80), 2)
        frame = np.concatenate([left, robot], axis=1)
        self.writer.write(frame)
        self.snapshots.setdefault("start", frame)
        if self.pending and "pending" not in self.snapshots:
            self.snapshots["pending"] = frame
        if rec.mode == "act" and "first_action" not in self.snapshots:
            self.snapshots["first_action"] = frame
        if rec.success and "success" not in self.snapshots:
            self.snapshots["success"] = frame
        self.snapshots["last"] = frame

    def hold_result(self, success: bool, why: str = "") -> None:
        """The last frame with the result written large, for :data:`HOLD_RESULT_S` seconds, so
        the video does not end the instant the task succeeds (or fails)."""
        from signvla.stream.overlay import put_text

        last = self.snapshots.get("last")
        if last is None:
            return
        frame = last.copy()
        h, w = frame.shape[:2]
        x0 = w - h  # the robot half
        band = frame[h // 2 - 50:h // 2 + 40, x0:]
        band[:] = (band * 0.35).astype(np.uint8)
        text, col = ("SUCCESS", (80, 255, 80)) if success else ("NOT DONE", (255, 110, 110))
        put_text(frame, text, (x0 + 20, h // 2 + 5), 1.6, col, 3)
        if why:
            fit_text(frame, why, (x0 + 20, h // 2 + 32), 0.5, (255, 255, 255))
        for _ in range(int(round(HOLD_RESULT_S * self.control_hz))):
            self.writer.write(frame)
        self.snapshots["result_held"] = frame


def _frames_for(cfg: DemoConfig, out: Path):
    """The signer's frames (and ground truth when synthetic)."""
    from signvla.sources import Frame

    if cfg.source == "synthetic":
        from signvla.data.synth import generate_stream, write_mp4

        text = f"{cfg.command} {cfg.confirm_sign}".strip()
        info(f"rendering the synthetic signer signing: {text} (the slowest stage)")
        t0 = time.perf_counter()
        stream = generate_stream(text, signer=cfg.signer, seed=cfg.seed, render=True,
                                 progress=bar_factory("rendering the signer", quiet=cfg.quiet))
        fps = float(stream.truth.fps)
        write_mp4(stream.frames, out / "signer.mp4", fps)
        info(f"  {len(stream.frames)} frames ({len(stream.frames) / fps:.1f} s of video) in "
             f"{time.perf_counter() - t0:.1f} s -> {out / 'signer.mp4'}")
        frames = [Frame(f, i / fps, i) for i, f in enumerate(stream.frames)]
        truth = {"glosses": list(stream.glosses), "segments": stream.sign_segments()}
        return frames, fps, (stream.frames.shape[2], stream.frames.shape[1]), truth
    from signvla.sources import open_source

    # The source itself, read frame by frame as the run goes: a phone video decoded into a
    # list first would hold every frame in memory (a minute of 1080p: over 10 GB).
    src = open_source(cfg.source, fps=cfg.fps)
    return src, float(src.fps), tuple(src.size), None


def demo_init_state(requested: int | None, meta, task_id: int) -> tuple[int, str]:
    """(the init state, why): the one asked for, else for a shipped learned policy the first
    evaluation init state it succeeded from on this task, else 0."""
    if requested is not None:
        return int(requested), "asked for (--init-state)"
    head = (meta.extra or {}).get("shipped") if isinstance(meta.extra, dict) else None
    if head:
        m = head["measured"]
        won = m.get("succeeded", {}).get(str(task_id), [])
        n = m["episodes"] // max(1, len(m["per_task"]))
        if won:
            return int(won[0]), (f"the first evaluation init state the learned policy succeeded "
                                 f"from on this task ({len(won)}/{n} did)")
        return 0, f"the learned policy succeeded from none of this task's {n} evaluation init states"
    return 0, "the default"


def policy_label(name: str, meta, task_id: int) -> tuple[str, str]:
    """(the video's one-line policy label, the report's description). A learned policy says so,
    with what it measured on this task; the scripted expert says it reads simulator state."""
    extra = meta.extra if isinstance(meta.extra, dict) else {}
    head = extra.get("shipped")
    if head:
        m = head["measured"]
        per = m["per_task"]
        here = (f"{per[task_id]}/{m['episodes'] // len(per)} this task, " if task_id < len(per)
                else "")
        where = ("LIBERO-trained" if str(head.get("suite", "")).startswith("libero_")
                 else "tabletop-trained")
        return (f"{name}: learned VLA, cameras only, {where} ({here}"
                f"{m['success_rate']:.0%} suite)", str(extra.get("description")))
    if name == "scripted":
        return name, "scripted expert (reads the simulator's object poses; sees no camera)"
    return name, str(extra.get("description") or name)


def run_demo(cfg: DemoConfig) -> dict[str, Any]:
    from signvla.app.checks import check_app_names
    from signvla.app.pipeline import build_pipeline
    from signvla.app.runtime import InstructionSlot, RobotController, RuntimeConfig, run_lockstep
    from signvla.app.scenario import command_task
    from signvla.app.video import VideoWriter
    from signvla.recognition.predict import load_recognizer
    from signvla.rollout.episode import sim_config_for
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env

    t_start = time.perf_counter()
    # every name first: rendering the signer takes a minute, a typo must not wait for it
    check_app_names(suite=cfg.suite, task=cfg.task_id, policy=cfg.policy,
                    checkpoint=cfg.checkpoint, source=cfg.source, synthetic_ok=True)
    glosses = cfg.command.upper().split()
    task_id = cfg.task_id if cfg.task_id is not None else command_task(cfg.suite, glosses)
    rcfg = RuntimeConfig(view_size=cfg.view_size, max_steps=cfg.max_steps)
    # what can fail on a user's mistake (an unreadable checkpoint, an init state the task does
    # not have) is loaded before the signer is rendered or the source opened
    load_recognizer(cfg.checkpoint, threads=1)
    policy = make_policy(cfg.policy)
    env = make_env(cfg.suite, task_id, sim_config_for(policy.metadata))
    init_state, init_why = demo_init_state(cfg.init_state, policy.metadata, task_id)
    n_states = env.num_init_states
    if not 0 <= init_state < n_states:
        env.close()
        raise InputError(f"--init-state {init_state}: task {task_id} of {cfg.suite!r} has "
                         f"{n_states} init states (0..{n_states - 1})")
    info(f"loaded the {cfg.checkpoint!r} recognizer, policy {cfg.policy!r} and suite "
         f"{cfg.suite!r} task {task_id}")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    frames, fps, size, truth = _frames_for(cfg, out)
    total = len(frames) if isinstance(frames, list) else getattr(frames, "num_frames", None)
    if total == 0:
        raise InputError(f"source {cfg.source!r} gave no frames")
    pipeline = build_pipeline(cfg.checkpoint, cfg.suite, cfg.preset,
                              "yes" if cfg.confirm_sign else "none",
                              aspect=size[0] / size[1] if size[1] else 1.0)
    slot = InstructionSlot()
    writer = VideoWriter(out / "demo.mp4", fps=rcfg.control_hz) if cfg.record_video else None
    label, described = policy_label(cfg.policy, policy.metadata, task_id)
    comp = Compositor(writer, env, pipeline, label, env.task.instruction, cfg.view_size,
                      cfg.source == "synthetic", control_hz=rcfg.control_hz)
    controller = RobotController(env, policy, slot, rcfg,
                                 on_step=comp.on_step if writer is not None else None)
    bar = progress_bar(total, desc="signing -> robot", quiet=cfg.quiet)
    try:
        result = run_lockstep(frames, pipeline, controller, fps, init_state,
                              on_frame=comp.on_frame if writer is not None else None,
                              progress=bar.update,
                              on_signing_done=lambda: setattr(comp, "signing_done", True),
                              pipelined=cfg.pipelined)
        bar.close()  # before any summary line: nothing is printed onto the bar's line
        if writer is not None:
            why = "" if result.success else (
                "no instruction was confirmed" if not result.instructions
                else "the task was not done within the step budget")
            comp.hold_result(result.success, why)
        video = writer.close() if writer is not None else None
    except BaseException:
        bar.close()
        if writer is not None:
            writer.abort()
        raise
    finally:
        env.close()
        if pipeline.extractor is not None:
            pipeline.extractor.close()
        if hasattr(frames, "close"):  # a video file: its decoder
            frames.close()
    snaps = {}
    cv2 = __import__("cv2")
    for name, img in comp.snapshots.items():
        p = out / f"frame_{name}.png"
        with atomic_path(p) as tmp:
            cv2.imwrite(str(tmp), img[:, :, ::-1])
        snaps[name] = str(p)
    wall = time.perf_counter() - t_start
    instr = [i["instruction"] for i in result.instructions]
    report = {
        "ok": True,
        "synthetic_signer": cfg.source == "synthetic",
        "config": asdict(cfg),
        "suite": cfg.suite, "task_id": task_id, "task_instruction": env.task.instruction,
        "init_state": init_state, "init_state_why": init_why,
        "signed": truth["glosses"] if truth else None,
        "truth_segments": truth["segments"] if truth else None,
        "recognized_glosses": result.glosses,
        "commits": result.commits,
        "instruction": instr[-1] if instr else None,
        "instruction_correct": bool(instr) and instr[-1] == env.task.instruction,
        "success": result.success,
        "success_step": result.success_step,
        "control_steps": result.control_steps,
        "control_hz": rcfg.control_hz,
        "wait_steps": rcfg.wait_steps,
        "frames": result.frames,
        "policy_faults": result.faults[:20],
        "policy_label": label,
        "policy_description": described,
        "latency": result.latency,
        "timing_ms": result.timing,
        "video": str(video) if video else None,
        "video_frames": writer.frames if writer is not None else 0,
        "video_hold_s": HOLD_RESULT_S if writer is not None else 0.0,
        "signer_video": str(out / "signer.mp4") if cfg.source == "synthetic" else None,
        "snapshots": snaps,
        "wall_s": wall,
    }
    atomic_write_text(out / "report.json", json.dumps(report, indent=2, default=str))
    atomic_write_text(out / "report.md", markdown_report(report))
    return report


def _success_text(r: dict[str, Any]) -> str:
    """Success and when, with what the step counts from (a bare "step 415" said nothing)."""
    step = r["success_step"]
    if not r["success"] or step is None:
        return f"{r['success']} (not within {r['control_steps']} control steps)"
    hz = r.get("control_hz") or 20.0
    return (f"True at control step {step}: steps count from the robot's first control step "
            f"(the {r.get('wait_steps', 10)} settling steps included), {hz:g} steps per "
            f"second, so {step / hz:.1f} s into the video")


def markdown_report(r: dict[str, Any]) -> str:
    sign = r["timing_ms"].get("sign", {})
    ctrl = r["timing_ms"].get("control", {})
    rows = "\n".join(f"| {k} | {v['p50_ms']:.1f} | {v['p95_ms']:.1f} | {v['count']} |"
                     for k, v in [*sign.items(), *((f"control/{k}", v) for k, v in ctrl.items())])
    lat = r["latency"].get("confirm_to_action_steps", {})
    return f"""# SignVLA demo report

{'**Synthetic signer** (rendered; not a real person, not real ASL data).' if r['synthetic_signer'] else ''}

| | |
|---|---|
| suite / task | {r['suite']} / {r['task_id']}: "{r['task_instruction']}" |
| init state | {r.get('init_state')} ({r.get('init_state_why')}) |
| signed | {' '.join(r['signed'] or []) or '(video)'} |
| recognised glosses | {' '.join(r['recognized_glosses']) or '(none)'} |
| instruction | {r['instruction']!s} |
| instruction correct | {r['instruction_correct']} |
| task success | {_success_text(r)} |
| policy | {r['config']['policy']}: {r.get('policy_description') or r['config']['policy']} |
| confirm -> first action | {lat.get('p50', 'n/a')} control steps |
| wall time | {r['wall_s']:.1f} s |

## Per-stage latency (ms)

| stage | p50 | p95 | count |
|---|---|---|---|
{rows}

Video: `{r['video']}`
"""
