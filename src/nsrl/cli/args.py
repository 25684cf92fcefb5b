"""Argument helpers shared by the ``nsrl`` commands and the scripts beside the package."""

from __future__ import annotations

import tomllib
from typing import Any

from nsrl.errors import UsageError


def parse_value(text: str) -> Any:
    """``--env-kwarg``/``--set`` values: a TOML literal (number, bool, list, string) or bare text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def key_value(text: str, flag: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> ``(key, parsed value)``; a one-line :class:`UsageError` naming ``flag`` otherwise."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"bad {flag} {text!r}: expected KEY=VALUE")
    return key.strip(), parse_value(value.strip())


def key_values(items: list[str] | None, flag: str) -> dict[str, Any]:
    """Every ``KEY=VALUE`` of a repeatable flag, as a dict (later keys win)."""
    return dict(key_value(text, flag) for text in items or [])


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: ``100-109``, ``1,4,7`` or both (``0-2,9``) -> distinct seeds in the order given."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if sep else int(lo)
            if last < first:
                raise ValueError
            seeds += range(first, last + 1)
    except ValueError:
        raise UsageError(f"bad --seeds {text!r}: expected a range or a list, e.g. 100-109 or 1,4,7") from None
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds {text!r} names a seed twice")
    return seeds
