"""argparse helpers every package's command line shares: value types and the one way a parser is made.

The runtime's subcommands, ``canonnav serve`` and the front door use these; they import nothing of the project.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

__all__ = ["at_least", "new_parser", "provider_options"]


def new_parser(prog: str, description: str | None = None, **kwargs: Any) -> argparse.ArgumentParser:
    """An ArgumentParser that takes no abbreviations (``--pitch`` is an error, never ``--pitch-deg``) and keeps
    the description's line breaks; ``kwargs`` go to ArgumentParser."""
    kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
    return argparse.ArgumentParser(prog=prog, description=description, allow_abbrev=False, **kwargs)


def at_least(minimum: int) -> Callable[[str], int]:
    """argparse type: an int >= minimum."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def provider_options(text: str) -> list[dict[str, Any]]:
    """argparse type: a JSON list with one object of onnxruntime provider options per provider."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise argparse.ArgumentTypeError(f"expected a JSON list of objects, one per provider, got {text!r}")
    return value
