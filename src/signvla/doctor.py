"""``signvla doctor``: what is installed and actually working, and how to fix what is not.

Each check does the real thing where it is cheap: MediaPipe's bundled hand model is loaded and
run on a blank frame and on a synthetic drawn hand; MuJoCo renders one tiny frame with the
configured ``MUJOCO_GL`` backend (in a subprocess, so a broken GL driver cannot take the doctor
down with it). A failed *required* check (python, numpy, mediapipe, opencv) makes the command
exit 1; optional parts (torch, simulation, remote protocols, browser) are reported as missing
with the extra to install.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from signvla.console import info

FIX_SETUP = "run ./run doctor (sets up .venv with every extra) or pip install -e '.[all,dev]'"


@dataclass
class Check:
    """One line of the doctor's report."""

    name: str  # what was checked
    ok: bool  # whether it works
    detail: str  # version / what was observed
    fix: str = ""  # what to do when it does not work
    required: bool = False  # True: the core pipeline cannot run without it
    seconds: float = 0.0  # how long the check took


def _version(mod: str) -> str:
    try:
        from importlib.metadata import version

        return version(mod)
    except Exception:
        m = importlib.import_module(mod)
        return str(getattr(m, "__version__", "?"))


def _import_check(name: str, module: str, dist: str, extra: str, required: bool = False) -> Check:
    from signvla.sources import quiet_stderr

    try:
        with quiet_stderr():  # robosuite & co log set-up advice at import; the report says enough
            importlib.import_module(module)
    except Exception as exc:
        return Check(name, False, f"not importable: {type(exc).__name__}: {exc}",
                     f"pip install 'signvla[{extra}]' ({FIX_SETUP})", required)
    return Check(name, True, _version(dist), required=required)


def check_python() -> Check:
    v = sys.version_info
    ok = (3, 10) <= (v.major, v.minor) < (3, 13)
    return Check("python", ok, f"{platform.python_version()} ({sys.executable})",
                 "" if ok else "use CPython 3.10-3.12 (3.11 for the pinned CPU torch wheel)", True)


def check_numpy() -> Check:
    c = _import_check("numpy", "numpy", "numpy", "vision", True)
    if c.ok and not c.detail.startswith("1."):
        c.ok = False
        c.fix = "mediapipe 0.10.21 needs numpy<2: pip install 'numpy>=1.24,<2'"
    return c


def check_mediapipe() -> list[Check]:
    c = _import_check("mediapipe", "mediapipe", "mediapipe", "vision", True)
    if not c.ok:
        return [c]
    out = [c]
    t0 = time.perf_counter()
    try:
        import numpy as np

        from signvla.landmarks.drawn_hand import draw_hands
        from signvla.landmarks.extractors import ExtractorConfig, make_extractor

        ex = make_extractor(ExtractorConfig(static_image_mode=True))
        try:
            blank = ex.process(np.zeros((240, 320, 3), np.uint8))
            img, _ = draw_hands()
            drawn = ex.process(img)
        finally:
            ex.close()
        ok = not blank.present.any()
        detail = (f"bundled hand model loads and runs: blank frame -> {int(blank.present.sum())} "
                  f"hands; synthetic drawn left hand -> "
                  f"{'found in slot 0 (left)' if drawn.present[0] else 'not found'}")
        out.append(Check("mediapipe hand model", ok, detail,
                         "" if ok else "reinstall mediapipe==0.10.21", True,
                         time.perf_counter() - t0))
    except Exception as exc:
        out.append(Check("mediapipe hand model", False, f"{type(exc).__name__}: {exc}",
                         "pip install --force-reinstall mediapipe==0.10.21 (the last release "
                         "with the legacy bundled hand/holistic models)", True,
                         time.perf_counter() - t0))
    return out


def check_opencv() -> Check:
    c = _import_check("opencv", "cv2", "opencv-contrib-python", "vision", True)
    if not c.ok:
        return c
    try:
        import tempfile

        import cv2
        import numpy as np

        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "t.mp4")
            w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 10, (32, 32))
            for _ in range(3):
                w.write(np.zeros((32, 32, 3), np.uint8))
            w.release()
            cap = cv2.VideoCapture(path)
            ok, _ = cap.read()
            cap.release()
        c.detail = f"{cv2.__version__}; mp4 write+read {'works' if ok else 'FAILS'}"
        if not ok:
            c.ok = False
            c.fix = "OpenCV cannot decode mp4 here: reinstall opencv-contrib-python (with FFmpeg)"
    except Exception as exc:
        c.ok, c.detail = False, f"video I/O failed: {exc}"
        c.fix = "reinstall opencv-contrib-python"
    return c


_RENDER_SNIPPET = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 1"/><geom type="sphere" size=".1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 16, 16)
r.update_scene(d)
img = r.render()
print(img.shape, int(img.max()))
"""


def check_mujoco() -> list[Check]:
    # Installed? (without importing: the import itself fails on a bad MUJOCO_GL, which is the
    # rendering check's business)
    import importlib.util

    if importlib.util.find_spec("mujoco") is None:
        return [Check("mujoco", False, "not installed", f"pip install 'signvla[sim]' ({FIX_SETUP})")]
    c = Check("mujoco", True, _version("mujoco"))
    backend = os.environ.get("MUJOCO_GL", "")
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"] if env["MUJOCO_GL"] != "glfw" else "")
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-c", _RENDER_SNIPPET], env=env, capture_output=True,
                           text=True, timeout=60)
        ok = r.returncode == 0
        tail = (r.stdout.strip() or r.stderr.strip().splitlines()[-1:] or [""])
        detail = (f"MUJOCO_GL={env['MUJOCO_GL']}{'' if backend else ' (default)'}: "
                  f"{'rendered a 16x16 frame ' + str(tail) if ok else 'render failed: ' + str(tail)}")
    except subprocess.TimeoutExpired:
        ok, detail = False, f"MUJOCO_GL={env['MUJOCO_GL']}: render timed out after 60 s"
    fix = "" if ok else ("headless: export MUJOCO_GL=egl (needs libEGL, e.g. apt-get install "
                         "libegl1) or MUJOCO_GL=osmesa (apt-get install libosmesa6); with a "
                         "display: MUJOCO_GL=glfw")
    return [c, Check("mujoco rendering", ok, detail, fix, False, time.perf_counter() - t0)]


def check_chromium() -> Check:
    """A headless Chromium for the browser tests (the web app's own tests drive one)."""
    cands = [os.environ.get("SIGNVLA_CHROMIUM"), "/usr/bin/chromium"]
    cands += [shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome",
                                        "google-chrome-stable", "headless_shell")]
    path = next((c for c in cands if c and os.path.isfile(c) and os.access(c, os.X_OK)), None)
    import importlib.util

    driver = importlib.util.find_spec("playwright") is not None
    script = Path(__file__).resolve().parents[2] / "scripts" / "install_browser.sh"
    fix = (f"bash {script} (installs Chromium and its driver)" if script.is_file() else
           "apt-get install chromium; pip install playwright") + \
        "; only the browser tests and web-app checks need it"
    if path and driver:
        return Check("chromium (browser tests)", True, f"{path}; playwright driver installed")
    missing = [m for m, ok in (("Chromium (or set SIGNVLA_CHROMIUM)", path), ("playwright", driver))
               if not ok]
    return Check("chromium (browser tests)", False,
                 f"missing: {', '.join(missing)}{f'; found {path}' if path else ''}", fix)


def check_checkpoints() -> Check:
    """The embedded recognizer checkpoints the demo runs on: present, and loadable."""
    try:
        from signvla.recognition.predict import EMBEDDED, embedded_dir, load_recognizer
    except Exception as exc:
        return Check("embedded checkpoints", False, f"recognition package unavailable: {exc}",
                     FIX_SETUP)
    d = embedded_dir()
    files = sorted(set(EMBEDDED.values()))
    have = [f for f in files if (d / f).is_file()]
    missing = [f for f in files if f not in have]
    if not have:
        return Check("embedded checkpoints", False, f"none of {', '.join(files)} in {d}",
                     "create them with signvla recipe commands / alphabet / signs (trains on "
                     "the synthetic signer); the demo needs them")
    name = next(k for k, v in EMBEDDED.items() if v == have[0])
    try:
        from signvla.sources import quiet_stderr

        with quiet_stderr():
            rec = load_recognizer(name)
        loaded = f"; '{name}' loads ({len(rec.vocab)} classes)"
    except Exception as exc:
        return Check("embedded checkpoints", False, f"{have[0]} does not load: {exc}",
                     "recreate it with signvla recipe NAME (commands, alphabet, signs)")
    detail = f"{', '.join(have)} in {d}{loaded}"
    if missing:
        return Check("embedded checkpoints", False, detail + f"; missing {', '.join(missing)}",
                     "create the missing ones with signvla recipe NAME (commands, alphabet, signs)")
    return Check("embedded checkpoints", True, detail)


_LIBERO_BUILD_SNIPPET = """
import time
t = time.perf_counter()
from signvla.sim.libero import LiberoConfig, LiberoEnv
env = LiberoEnv("libero_object", 0, LiberoConfig(render=False))
env.reset(0)
env.step([0, 0, 0, 0, 0, 0, -1.0])
print(f"libero_object/0 ({len(env.flat_state())}-d state) built, reset and stepped in "
      f"{time.perf_counter() - t:.1f} s")
env.close()
"""


def check_libero(build: bool = True) -> list[Check]:
    """Real LIBERO, part by part: packages and versions, config inside the venv, the asset
    link, the compatibility shims, and (in a subprocess, like the render check) one env."""
    from signvla.sim.libero import compat

    fix_install = f"pip install 'signvla[libero]' ({FIX_SETUP})"
    vers = compat.versions()
    want = {compat.LIBERO_DIST: compat.LIBERO_VERSION,
            **{d: compat.ASSET_VERSION for d in compat.ASSET_DISTS}}
    missing = [d for d, v in vers.items() if v is None]
    off = [f"{d} {vers[d]} (want {v})" for d, v in want.items() if vers[d] not in (None, v)]
    detail = f"{compat.LIBERO_DIST} {vers[compat.LIBERO_DIST]}, assets " + \
        ", ".join(str(vers[d]) for d in compat.ASSET_DISTS)
    if missing:
        return [Check("libero packages", False, f"not installed: {', '.join(missing)}",
                      fix_install + "; without it only the project's own suites run")]
    out = [Check("libero packages", not off, detail + (f"; other versions: {'; '.join(off)}"
                                                       if off else ""),
                 "" if not off else fix_install + " (the pinned versions are the tested ones)")]
    target, source = compat.assets_dir(), compat.asset_source_dir()
    linked = compat.assets_present(target)
    how = (f"{target} -> {target.resolve()}" if target is not None and target.is_symlink()
           else str(target))
    out.append(Check("libero assets", linked, how if linked else f"{how}: no scenes there",
                     "" if linked else f"{sys.executable} -m signvla.sim.libero.install (links "
                                       f"{source} there)"))
    cfg = compat.config_dir() / "config.yaml"
    home = Path.home() / ".libero"
    out.append(Check("libero config", True,
                     f"{cfg} ({'present' if cfg.is_file() else 'written on first use'}); "
                     f"LIBERO_CONFIG_PATH {'set by the user' if os.environ.get('LIBERO_CONFIG_PATH') else 'defaults into the venv'}"
                     + (f"; note: {home} exists (from another LIBERO install, unused)"
                        if home.exists() else "")))
    t0 = time.perf_counter()
    try:
        compat.import_libero()
    except Exception as exc:
        out.append(Check("libero import", False, str(exc), fix_install, False,
                         time.perf_counter() - t0))
        return out
    shims = "; ".join(f"{k}: {v}" for k, v in compat.APPLIED.items()) or \
        "none needed (upstream fixed them: the shims in signvla/sim/libero/compat.py can go)"
    out.append(Check("libero import + shims", True, f"applied: {shims}", "", False,
                     time.perf_counter() - t0))
    if not build or not linked:
        return out
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"])
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-c", _LIBERO_BUILD_SNIPPET], env=env,
                           capture_output=True, text=True, timeout=300)
        ok = r.returncode == 0
        lines = (r.stdout.strip() or r.stderr.strip()).splitlines()
        detail = lines[-1] if lines else f"exit {r.returncode}"
    except subprocess.TimeoutExpired:
        ok, detail = False, "building libero_object/0 timed out after 300 s"
    out.append(Check("libero env builds", ok, detail,
                     "" if ok else "see the error above; reinstall with "
                                   "pip install --force-reinstall 'signvla[libero]' and run "
                                   f"{sys.executable} -m signvla.sim.libero.install",
                     False, time.perf_counter() - t0))
    return out


CHECKS: dict[str, Callable[[], Check | list[Check]]] = {
    "python": check_python,
    "numpy": check_numpy,
    "opencv": check_opencv,
    "mediapipe": check_mediapipe,
    "torch": lambda: _import_check("torch", "torch", "torch", "torch"),
    "mujoco": check_mujoco,
    "robosuite": lambda: _import_check("robosuite", "robosuite", "robosuite", "sim"),
    "libero": check_libero,
    "pyarrow": lambda: _import_check("pyarrow (GISLR parquet)", "pyarrow", "pyarrow", "sim"),
    "zmq": lambda: _import_check("pyzmq (GR00T protocol)", "zmq", "pyzmq", "remote"),
    "websockets": lambda: _import_check("websockets (openpi protocol, web app)", "websockets",
                                        "websockets", "remote"),
    "pose-format": lambda: _import_check("pose-format (interop tests)", "pose_format",
                                         "pose-format", "dev"),
    "chromium": check_chromium,
    "checkpoints": check_checkpoints,
}


def run_checks(only: list[str] | None = None) -> list[Check]:
    out: list[Check] = []
    for name, fn in CHECKS.items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        try:
            r = fn()
        except Exception as exc:  # a check must never crash the doctor
            r = Check(name, False, f"check crashed: {type(exc).__name__}: {exc}", FIX_SETUP)
        for c in r if isinstance(r, list) else [r]:
            if not c.seconds:
                c.seconds = time.perf_counter() - t0
            out.append(c)
    return out


def add_doctor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", nargs="+", metavar="CHECK",
                   help=f"run only these checks: {', '.join(CHECKS)}")


def cmd_doctor(args: argparse.Namespace) -> dict:
    if args.only:
        bad = [c for c in args.only if c not in CHECKS]
        if bad:
            from signvla.errors import InputError

            raise InputError(f"unknown check(s) {bad}; choose from: {', '.join(CHECKS)}")
    checks = run_checks(args.only)
    width = max(len(c.name) for c in checks)
    for c in checks:
        mark = "ok  " if c.ok else ("FAIL" if c.required else "miss")
        info(f"{mark} {c.name:<{width}}  {c.detail}")
        if not c.ok and c.fix:
            info(f"     {'':<{width}}  fix: {c.fix}")
    failed_required = [c.name for c in checks if c.required and not c.ok]
    res = {"ok": not failed_required, "checks": [asdict(c) for c in checks],
           "failed_required": failed_required,
           "missing_optional": [c.name for c in checks if not c.required and not c.ok]}
    if failed_required:
        res["_exit_code"] = 1
    return res
