"""Every name an app command takes, checked before any slow work starts.

The demo used to render its signer for 80 s before a bad ``--policy`` ended in a ``KeyError``,
and ``serve`` kept serving a broken page after a bad ``--task``. The commands of the app layer
(demo, run, evaluate-e2e, serve, stream) call :func:`check_app_names` first: each bad value
fails at once with one line that names it and the choices (an :class:`InputError`).
"""

from __future__ import annotations

import os
from pathlib import Path

from signvla.errors import InputError
from signvla.recognition.predict import DEFAULT_CHECKPOINT, checkpoint_help

#: what ``--fps`` means on every command that reads a recorded source (``{extra}``: what else
#: that command reads, e.g. stream's landmark files)
FPS_HELP = ("the frame rate of a file whose own is missing or wrong (an image folder is read as "
            "30 fps, a video by its frames' timestamps{extra}); not for a webcam, whose frames "
            "carry their capture times. Frames reach the model on its 30 Hz grid either way")


def check_fps(fps: float | None, source: str) -> None:
    """``--fps`` is a plausible rate, for a source that can be told one."""
    if fps is None:
        return
    from signvla.sources import is_webcam

    if not 1 <= fps <= 240:
        raise InputError(f"--fps {fps:g}: a frame rate must lie in 1..240")
    if is_webcam(source):
        raise InputError(f"--fps is for files; {source}'s frames carry their capture times "
                         f"(leave --fps off)")
    if source == "synthetic":
        raise InputError("--fps is for a video or image-folder --source; the synthetic signer "
                         "is rendered at 30 fps (leave --fps off)")


def scene_suites() -> tuple[str, ...]:
    """Suites the sign side can command: a simulator suite with a language scene of the same
    name (its objects and tasks are what signed commands are validated against)."""
    from signvla.language.scenes import SCENES
    from signvla.sim.envs import suite_names

    return tuple(s for s in suite_names() if s in SCENES)


def check_scene_suite(suite: str) -> str:
    """``suite`` if signs can command it, else an error listing those that can."""
    if suite not in scene_suites():
        raise InputError(f"unknown suite {suite!r}; choose one of: {', '.join(scene_suites())}")
    return suite


def check_scene(scene: str) -> str:
    """A language scene name (``stream --scene``)."""
    from signvla.language.scenes import SCENES

    if scene not in SCENES:
        raise InputError(f"unknown scene {scene!r}; choose one of: {', '.join(SCENES)}")
    return scene


def check_preset(preset: str, threshold: float | None = None) -> str:
    """A stability buffer preset name (and a ``--threshold`` override, which must be a
    probability)."""
    from signvla.stream.stabilizer import PRESETS

    if preset not in PRESETS:
        raise InputError(f"unknown stabilizer preset {preset!r}; choose one of: "
                         f"{', '.join(PRESETS)}")
    if threshold is not None and not 0.0 <= threshold <= 1.0:
        raise InputError(f"--threshold is a probability in [0, 1], got {threshold!r}")
    return preset


def check_source(source: str, synthetic_ok: bool = False) -> str:
    """``webcam:N``, an existing video file or image folder (or ``synthetic`` where the demo
    renders its own signer)."""
    s = str(source)
    if synthetic_ok and s == "synthetic":
        return s
    if s.startswith("webcam"):
        rest = s.partition(":")[2]
        if not rest.isdigit():
            raise InputError(f"bad webcam spec {s!r}; write webcam:INDEX, e.g. webcam:0")
        return s
    if not Path(s).exists():
        choices = "'synthetic', " if synthetic_ok else ""
        raise InputError(f"input not found: {s} (choose {choices}a video file, an image folder "
                         f"or webcam:N)")
    return s


def check_file_out(flag: str, path: str | os.PathLike | None, suffixes: tuple[str, ...]) -> None:
    """An ``--out`` that names one file: refuse a folder (or a name without the suffix) with a
    message that says so, instead of a late failure of the video writer."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir() or p.suffix.lower() not in suffixes:
        raise InputError(f"{flag} is a file: give a path ending in {' or '.join(suffixes)}, "
                         f"got {os.fspath(path)!r}")


def check_dir_out(flag: str, path: str | os.PathLike | None, example: str) -> None:
    """An ``--out`` that names a folder: refuse an existing file, or a name that looks like one
    (``--out demo.mp4``), saying where the files go instead."""
    if path is None:
        return
    p = Path(path)
    if p.is_file() or (not p.exists() and p.suffix.lower() in (".mp4", ".json", ".md", ".png")):
        raise InputError(f"{flag} is a folder (files such as {example} are written into it), "
                         f"got the file name {os.fspath(path)!r}")


def check_app_names(*, suite: str | None = None, task: int | None = None,
                    tasks=None, policy: str | None = None, checkpoint: str | None = None,
                    preset: str | None = None, source: str | None = None,
                    synthetic_ok: bool = False) -> None:
    """Check each given name (cheap: no model, no simulator, no video is loaded)."""
    from signvla.recognition.predict import resolve_checkpoint
    from signvla.rollout.policies import check_policy_name, check_policy_suite
    from signvla.sim.envs import check_tasks

    if suite is not None:
        check_scene_suite(suite)
    if suite is not None and task is not None:
        check_tasks(suite, [task])
    if suite is not None and tasks is not None:
        check_tasks(suite, tasks)
    if policy is not None:
        check_policy_name(policy)
    if policy is not None and suite is not None:
        check_policy_suite(policy, suite)
    if checkpoint is not None:
        resolve_checkpoint(checkpoint)
    if preset is not None:
        check_preset(preset)
    if source is not None:
        check_source(source, synthetic_ok)


__all__ = ["DEFAULT_CHECKPOINT", "check_app_names", "check_dir_out", "checkpoint_help", "check_file_out", "check_preset",
           "check_fps", "check_scene", "check_scene_suite", "check_source", "scene_suites",
           "FPS_HELP"]
