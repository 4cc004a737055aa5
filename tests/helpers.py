"""Helpers that several test modules share (import them as ``from helpers import ...``; pytest
puts ``tests/`` on the path). No test module imports another one, nor ``scripts/``: a script is
tested as the command a user types."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_command(module: str, *args: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    """``python -m <module> <args>`` from the repository root, as a user runs it; the completed
    process with its text output (``stdout``, ``stderr``, ``returncode``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("MUJOCO_GL", "osmesa")
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def check_command(module: str, *args: str, timeout: float = 600.0) -> str:
    """:func:`run_command`, which must succeed; its standard output."""
    r = run_command(module, *args, timeout=timeout)
    if r.returncode != 0:
        raise AssertionError(
            f"python -m {module} {' '.join(args)} exited with {r.returncode}:\n{r.stderr[-4000:]}"
        )
    return r.stdout
