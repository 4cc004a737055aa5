"""The one error family of the filter package.

Every error the filter raises on purpose derives from :class:`FilterError`. The ones about a
bad value also derive from :class:`ValueError`, so ``except ValueError`` keeps working for
callers that do not know this package.
"""

from __future__ import annotations

__all__ = ["FilterConfigError", "FilterError", "FilterInputError"]


class FilterError(Exception):
    """Base class of every error raised on purpose by :mod:`filters`."""


class FilterConfigError(FilterError, ValueError):
    """A configuration value is invalid; the message names the parameter and its value."""


class FilterInputError(FilterError, ValueError):
    """A state record or a nominal command passed to the filter is malformed (shape, NaN, ...)."""
