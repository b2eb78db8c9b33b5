"""What the ``rllib`` subcommands share: the user-error type, JSON flag parsing and the
check for an optional extra's package.

Kept apart from ``cli.py`` so that subcommands defined elsewhere (``evaluation.py``)
need not import the CLI that imports them.
"""

from __future__ import annotations

import importlib
import json
from typing import Any, Dict, Optional


class CLIError(Exception):
    """A user error: printed as one message, exit status 2."""


def parse_json_object(text: Optional[str], flag: str, example: str = '{"key": 1}') -> Dict[str, Any]:
    """The JSON object a flag holds ({} when not given); CLIError naming the flag otherwise."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise CLIError(f"{flag} is not valid JSON ({e.msg} at position {e.pos}): {text!r}. "
                       f"Quote it for the shell, e.g. {flag} '{example}'.")
    if not isinstance(value, dict):
        raise CLIError(f"{flag} must be a JSON object, e.g. '{example}', got {text!r}.")
    return value


def importable(module: str) -> bool:
    """Whether ``module`` (the package of an optional extra) imports here."""
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True

