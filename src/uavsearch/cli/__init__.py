"""The `uavsearch` command line: thin shells over the library's functions, and their output helpers.

Not part of the pure core: `app` (the entry point) registers the runtime commands of
`uavsearch.transport` and `uavsearch.agents` lazily, so `uavsearch --help` never imports Zenoh.
"""

from __future__ import annotations

from uavsearch.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
