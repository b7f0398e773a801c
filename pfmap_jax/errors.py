"""The one exception every layer raises for bad input: ``DataError``, and its check helper.

It lives in its own module so that the core (kernels, model, methods) can raise it without
importing the pandas file readers. ``str(err)`` is a single line; the CLI turns it into
exit status 2 without a traceback. Every configuration checks its string options against
their allowed values at construction with ``check_choice``.
"""
from __future__ import annotations


class DataError(ValueError):
    """A malformed or missing input, or a bad option value. ``str(err)`` is a single line."""


def check_choice(name: str, value, allowed) -> None:
    """Raise a one-line ``DataError`` unless ``value`` is one of ``allowed`` (a config option)."""
    if value not in allowed:
        raise DataError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
