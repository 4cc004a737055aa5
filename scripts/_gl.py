"""Headless OpenGL for MuJoCo's offscreen renderer: choose ``MUJOCO_GL`` before mujoco loads.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is imported: ``glfw`` (its default) needs a
display, ``egl`` a GPU driver or Mesa's EGL (``libegl1``), ``osmesa`` Mesa's software renderer
(``libosmesa6``). :func:`select_gl` leaves a user's ``MUJOCO_GL`` and a machine with a display
alone; on a Linux machine without one it tries ``egl``, then ``osmesa``, each in a short-lived
subprocess that renders one frame, and sets the first that works.
"""

from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["HEADLESS_BACKENDS", "NO_GL_MESSAGE", "backend_works", "headless", "select_gl"]

HEADLESS_BACKENDS = ("egl", "osmesa")

NO_GL_MESSAGE = (
    "no OpenGL backend can render offscreen here: install Mesa's OSMesa "
    "(apt-get install libosmesa6) or EGL (apt-get install libegl1), or set MUJOCO_GL"
)

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 8, 8)
r.update_scene(d)
r.render()
r.close()
print("ok")
"""


def headless() -> bool:
    """Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY`` (elsewhere a window system is assumed)."""
    if not sys.platform.startswith("linux"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def backend_works(backend: str, timeout: float = 60.0) -> bool:
    """Whether MuJoCo renders one frame with ``MUJOCO_GL=backend`` (in a subprocess)."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        out = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and out.stdout.strip().endswith("ok")


def select_gl(backends: tuple[str, ...] = HEADLESS_BACKENDS) -> str | None:
    """Set ``MUJOCO_GL`` for offscreen rendering if the user has not; return the backend in use.

    Returns the user's ``MUJOCO_GL`` if set; ``""`` (MuJoCo's default, glfw) with a display; on a
    headless machine the first of ``backends`` that renders (now set in ``os.environ``), or None
    if none does. Call it before anything imports mujoco: once mujoco is loaded its choice is
    made, and this returns ``MUJOCO_GL`` as it is (None when unset on a headless machine).
    """
    current = os.environ.get("MUJOCO_GL")
    if current:
        return current
    if not headless():
        return ""
    if "mujoco" in sys.modules:
        return None
    for backend in backends:
        if backend_works(backend):
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None
