"""The ``nsrl`` command line: ``main`` parses and dispatches; one module per command family."""

from nsrl.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
