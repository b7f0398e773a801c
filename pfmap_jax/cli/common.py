"""What the subcommands share: list and KEY=VALUE option parsing."""
from __future__ import annotations

import click

from pfmap_jax.errors import DataError


def split_list(value: str, allowed, what: str) -> list:
    """``all`` or a comma list of names from ``allowed`` -> list (one-line error naming the bad ones)."""
    items = [v.strip() for v in value.split(",") if v.strip()]
    if value == "all":
        return list(allowed)
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise DataError(f"unknown {what} {', '.join(bad) or repr(value)}; choose from {', '.join(allowed)}")
    return items


def parse_settings(items) -> tuple:
    """Repeated ``--set KEY=VALUE`` -> ((key, value), ...) for ``methods.Context.options``
    (checked against ``methods.options`` by the command)."""
    out = []
    for item in items:
        if "=" not in item:
            raise click.BadParameter(f"expected KEY=VALUE, got {item!r}", param_hint="--set")
        k, v = item.split("=", 1)
        out.append((k.strip(), v.strip()))
    return tuple(out)
