"""The one exception every layer raises for bad input: ``DataError``.

It lives in its own module so that the core (kernels, model, methods) can raise it without
importing the pandas file readers. ``str(err)`` is a single line; the CLI turns it into
exit status 2 without a traceback.
"""
from __future__ import annotations


class DataError(ValueError):
    """A malformed or missing input, or a bad option value. ``str(err)`` is a single line."""
