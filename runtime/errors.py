"""The runtime's error types: a bad input value (names its field), an unusable model directory, a CLI usage error."""

from __future__ import annotations

__all__ = ["CliError", "InputError", "ModelError"]


class InputError(ValueError):
    """A bad input value. ``field`` names the argument at fault (``fx``, ``height_m``, ``goal_xy``, ``image``,
    ``previous_path``, ``dist``, ``noise``...); ``str(exc)`` is the whole message, which quotes the value.

    A ``ValueError`` subclass, so ``except ValueError`` keeps working; a service maps ``field`` to its own
    request field instead of parsing the message.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class ModelError(RuntimeError):
    """A model directory that cannot be used: missing, corrupted, or of an unknown schema."""


class CliError(Exception):
    """A command-line user error, reported by the ``canonnav`` front door as ``canonnav: error: <message>``
    with exit status 2. Every package's subcommands raise it (or InputError / ModelError / OSError)."""
