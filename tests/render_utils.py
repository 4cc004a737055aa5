"""``requires_gl``: skip a rendering test, with the reason, when no OpenGL backend can start.

The suite renders with ``MUJOCO_GL`` (conftest sets ``osmesa`` unless the user chose one). Where
that backend cannot render (a fresh machine without libosmesa6), the rendering tests skip and
say what to install; with ``CI`` set in the environment they run anyway and fail, so CI (which
installs libosmesa6) never skips them silently.
"""

from __future__ import annotations

import functools
import os

import pytest

from scripts._gl import NO_GL_MESSAGE, backend_works


@functools.cache
def gl_works() -> bool:
    """Whether MuJoCo renders a frame with this process's ``MUJOCO_GL`` (probed once)."""
    return backend_works(os.environ.get("MUJOCO_GL", ""))


requires_gl = pytest.mark.skipif(
    not os.environ.get("CI") and not gl_works(),
    reason=f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} cannot render: {NO_GL_MESSAGE}",
)
