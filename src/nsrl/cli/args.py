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
