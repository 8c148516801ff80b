"""Simulation speed: environment steps/s with and without cameras, versus raw MuJoCo.

Rows (all on the same task model, in one run, so the ratios are side by side):
  raw mujoco         mj_step x substeps per control step on a copy of the model (no controller)
  env, no cameras    TabletopEnv.step: OSC controller, observables, success predicate
  env + 2 cams N px  the same plus agentview + eye-in-hand renders (mujoco.Renderer), fast/full
  robosuite cams     robosuite's own camera observables (what LIBERO uses), same cameras/size
  libero ...         real LIBERO (``--libero SUITE --libero-task I``, when installed): raw MuJoCo
                     stepping of the LIBERO task's model, LiberoEnv.step (our adapter) without
                     cameras and with two cameras at 128 and 256 px, and LIBERO's own
                     OffScreenRenderEnv.step at the same sizes (the adapter's overhead)

Usage: .venv/bin/python benchmarks/bench_sim.py [--quick] [--steps N] [--suite S --task I]
       [--libero libero_object --libero-task 6 | --no-libero]
Prints a table (stderr) and one JSON line (stdout).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402


def _rate(fn, steps: int) -> float:
    fn()  # warm-up (first render allocates the GL context)
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few steps (smoke run)")
    ap.add_argument("--steps", type=int, default=None, help="steps per row (default 200; quick 20)")
    ap.add_argument("--suite", default="object")
    ap.add_argument("--task", type=int, default=7)
    ap.add_argument("--libero", default="libero_object", help="real LIBERO suite for its rows")
    ap.add_argument("--libero-task", type=int, default=6, help="its task id (6: the butter)")
    ap.add_argument("--no-libero", action="store_true", help="leave out the real-LIBERO rows")
    args = ap.parse_args()
    steps = args.steps or (20 if args.quick else 200)

    import mujoco

    from signvla.sim.suites import get_sim_task
    from signvla.sim.tabletop import CAMERAS, SimConfig, TabletopEnv, _controller_config, _env_class

    action = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    rows: list[dict] = []

    env = TabletopEnv(args.suite, args.task, SimConfig(render=False))
    env.reset(0)
    substeps = int(round(env._env.control_timestep / env._model.opt.timestep))
    model = env._model
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    data.qpos[:] = env._data.qpos
    mujoco.mj_forward(model, data)

    def raw() -> None:
        for _ in range(substeps):
            mujoco.mj_step(model, data)

    rows.append({"row": "raw mujoco", "steps_per_s": _rate(raw, steps)})

    def step_env(e):
        def f() -> None:
            e.step(action)
        return f

    rows.append({"row": "env, no cameras", "steps_per_s": _rate(step_env(env), steps)})
    # robosuite's own step on the same model: separates robosuite's per-substep OSC controller
    # and observables from this wrapper's observation + success predicate
    rows.append({"row": "robosuite step, no cameras",
                 "steps_per_s": _rate(lambda: env._env.step(action), steps)})
    env.close()

    for quality in ("fast", "full"):
        for size in (128, 256):
            e = TabletopEnv(args.suite, args.task, SimConfig(image_size=size, render=True,
                                                              render_quality=quality))
            e.reset(0)
            rows.append({"row": f"env + 2 cams {size} px ({quality})",
                         "steps_per_s": _rate(step_env(e), max(5, steps // 4))})
            e.close()

    for size in (128, 256):
        cls = _env_class()
        rs = cls(get_sim_task(args.suite, args.task), robots="Panda",
                 controller_configs=_controller_config(), initialization_noise=None,
                 use_camera_obs=True, has_renderer=False, has_offscreen_renderer=True,
                 camera_names=list(CAMERAS), camera_heights=size, camera_widths=size,
                 control_freq=20, horizon=100000, ignore_done=True, hard_reset=False)
        rs.reset()
        rows.append({"row": f"robosuite camera obs, 2 cams {size} px",
                     "steps_per_s": _rate(lambda rs=rs: rs.step(action), max(5, steps // 4))})
        rs.close()

    libero_note = None
    if not args.no_libero:
        libero_note = _libero_rows(rows, args.libero, args.libero_task, steps, action)

    raw_rate = {"tabletop": rows[0]["steps_per_s"]}
    for r in rows:
        if r["row"] == "libero raw mujoco":
            raw_rate["libero"] = r["steps_per_s"]
    for r in rows:
        base = raw_rate["libero" if r["row"].startswith("libero") else "tabletop"]
        r["steps_per_s"] = round(r["steps_per_s"], 1)
        r["vs_raw"] = round(base / r["steps_per_s"], 2)  # times slower than raw (same model)
    print(f"{'row':<50s} {'steps/s':>9s} {'x slower than raw':>18s}", file=sys.stderr)
    for r in rows:
        print(f"{r['row']:<50s} {r['steps_per_s']:>9.1f} {r['vs_raw']:>18.2f}", file=sys.stderr)
    if libero_note:
        print(f"real LIBERO rows left out: {libero_note}", file=sys.stderr)
    print(json.dumps({"bench": "sim", "suite": args.suite, "task": args.task, "steps": steps,
                      "substeps": substeps, "cpu_count": os.cpu_count(), "rows": rows,
                      "libero": {"suite": args.libero, "task": args.libero_task,
                                 "skipped": libero_note}}))
    return 0


def _libero_rows(rows: list[dict], suite: str, task: int, steps: int, action) -> str | None:
    """Real LIBERO's rows (appended to ``rows``); returns why they were left out, or None."""
    import mujoco

    from signvla.sim.libero import LiberoConfig, LiberoEnv, libero_available

    if not libero_available():
        return "real LIBERO is not installed (extra 'libero'; ./run doctor)"
    cam_steps = max(5, steps // 4)
    env = LiberoEnv(suite, task, LiberoConfig(render=False))
    env.reset(0)
    model, src = env.sim.model._model, env.sim.data._data
    substeps = int(round(env.raw.env.control_timestep / model.opt.timestep))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = src.qpos, src.qvel
    mujoco.mj_forward(model, data)

    def raw() -> None:
        for _ in range(substeps):
            mujoco.mj_step(model, data)

    rows.append({"row": "libero raw mujoco", "steps_per_s": _rate(raw, steps)})
    rows.append({"row": "libero env, no cameras", "steps_per_s": _rate(lambda: env.step(action), steps)})
    rows.append({"row": "libero ControlEnv.step, no cameras",
                 "steps_per_s": _rate(lambda: env.raw.step(action), steps)})
    env.close()
    for size in (128, 256):
        e = LiberoEnv(suite, task, LiberoConfig(image_size=size))
        e.reset(0)
        rows.append({"row": f"libero env + 2 cams {size} px",
                     "steps_per_s": _rate(lambda e=e: e.step(action), cam_steps)})
        rows.append({"row": f"libero OffScreenRenderEnv.step, 2 cams {size} px",
                     "steps_per_s": _rate(lambda e=e: e.raw.step(action), cam_steps)})
        e.close()
    # render_quality "fast" (mujoco.Renderer: no multisampling, reflections, shadows), the
    # setting for recording the local VLA's demos: two cameras, and the agent view alone at 64 px
    for size, cams in ((128, ("agentview", "robot0_eye_in_hand")), (64, ("agentview",))):
        e = LiberoEnv(suite, task, LiberoConfig(image_size=size, cameras=cams, render_quality="fast"))
        e.reset(0)
        rows.append({"row": f"libero env fast render, {len(cams)} cam{'s' if len(cams) > 1 else ''} {size} px",
                     "steps_per_s": _rate(lambda e=e: e.step(action), cam_steps)})
        e.close()
    return None


if __name__ == "__main__":
    raise SystemExit(main())
