import os

# Offscreen MuJoCo rendering on CPU; progress bars off in test logs.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("SIGNVLA_NO_PROGRESS", "1")

try:  # CI draws the same property-test examples every run (a found case becomes an @example)
    from hypothesis import settings as _hypothesis_settings

    _hypothesis_settings.register_profile("ci", derandomize=True)
    if os.environ.get("CI"):
        _hypothesis_settings.load_profile("ci")
except ImportError:  # hypothesis is a dev dependency; tests that need it import it themselves
    pass
