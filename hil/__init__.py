"""The runtime: safety limiter, backends (twin, Dynamixel), tracker feeds, policy runner, CLI."""

import os

# Without a display MuJoCo's default GL backend (GLFW) cannot render; Mesa's EGL renders
# offscreen (the eval report's contact sheet). This must run before mujoco is imported.
if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
