"""The runtime's two error types: a bad input value (names its field) and an unusable model directory."""

from __future__ import annotations

__all__ = ["InputError", "ModelError"]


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
