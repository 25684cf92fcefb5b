"""Errors a user can cause, and how they show: one line on stderr and exit status 2.

``nsrl``'s main, :class:`OneLineParser` and :func:`run_script` are the one way every command and
script (nsrl's CLI, the demo, ``studies/``) reports a bad input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any, NoReturn


class UsageError(ValueError):
    """A bad input: unknown name, bad number, malformed file, missing folder, ..."""


class SeedFailed(RuntimeError):
    """A run (one seed, alone or in a pack) cannot go on: its losses stopped being finite, its env
    crashed. The run ends with this reason; the other seeds of its pack go on."""


class RunsFailed(RuntimeError):
    """Training ended with runs that failed (each with its reason); the CLI says so in one line
    and exits 1."""


class OneLineParser(argparse.ArgumentParser):
    """The one ArgumentParser of nsrl's commands and scripts: an error (a parse error, or
    ``parser.error(...)``) raises :class:`UsageError`, which ``nsrl``'s main and :func:`run_script`
    print as one line, ``prog: error: message``, with exit status 2."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def run_script(prog: str, main: Callable[[], Any]) -> None:
    """Run a script's ``main()``; a :class:`UsageError` ends it in one line on stderr and exit 2."""
    try:
        main()
    except UsageError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
