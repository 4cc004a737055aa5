"""Bad input on the command line: one clear line on stderr, exit code 2, no traceback.

``Parser`` is an ``argparse.ArgumentParser`` whose errors are that one line (argparse's own print
the usage first). A script raises :class:`UsageError` for a bad value it finds after parsing (a
path that does not exist, an unknown scenario, a filter setting out of range), before it writes
anything, and wraps its ``main`` with :func:`exit_on_usage_error`.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable
from typing import Any, NoReturn

__all__ = ["Parser", "UsageError", "exit_on_usage_error"]


class UsageError(Exception):
    """A user's bad input; its message is the one line printed."""


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` printing ``prog: error: message`` alone (no usage) on a bad
    argument, exit code 2 as argparse's."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (--help for the options)\n")


def exit_on_usage_error(prog: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a script's ``main``: a :class:`UsageError` becomes ``prog: error: message`` on
    stderr and ``SystemExit(2)``; anything else propagates (a bug keeps its traceback)."""

    def decorate(main: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(main)
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            try:
                return main(*args, **kwargs)
            except UsageError as exc:
                print(f"{prog}: error: {exc}", file=sys.stderr)
                raise SystemExit(2) from None

        return wrapped

    return decorate
