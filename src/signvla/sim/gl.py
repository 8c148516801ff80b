"""One rule for the OpenGL contexts of off-screen rendering: release after use.

An EGL context can be current in one thread at a time, and ``mujoco.Renderer`` (like robosuite's
own renderer) leaves it current after rendering. An environment built and reset in one thread
(a server's loader) and stepped in another (its control loop) then fails with EGL_BAD_ACCESS on
the first render of the second thread. Every render in :mod:`signvla.sim` therefore releases the
thread's context when it is done, and makes its own current before it starts.
"""

from __future__ import annotations

import os


def release_gl_context() -> None:
    """Release the calling thread's current EGL context (no-op for other GL back-ends, which
    bind contexts per thread differently, and where PyOpenGL is absent)."""
    if os.environ.get("MUJOCO_GL", "").lower() != "egl":
        return
    try:
        from OpenGL import EGL
    except ImportError:  # pragma: no cover - mujoco's EGL back-end needs PyOpenGL
        return
    EGL.eglReleaseThread()


__all__ = ["release_gl_context"]
