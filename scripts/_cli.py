"""Small argument types shared by the command-line scripts."""

from __future__ import annotations

import argparse
import json


def json_dict(text: str) -> dict:
    """An ``argparse`` type: a JSON object (e.g. ``'{"K_rep": 0.0}'``) -> dict."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON: {text!r} ({exc})") from exc
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value
