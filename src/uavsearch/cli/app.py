"""The `uavsearch` command: one entry point, one subcommand per job; each is a thin shell over a function.

Core subcommands live here. Runtime subcommands (router, transport, agent, monitor, mission) are
registered by the runtime packages through `register(subparsers)` in the modules named in
`_PLUGINS`, imported lazily so that the core never imports Zenoh.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

_PLUGINS = ("uavsearch.transport.cli", "uavsearch.agents.cli")


def build_parser() -> argparse.ArgumentParser:
    from uavsearch.cli.options import Parser

    parser = Parser(
        prog="uavsearch",
        description="Distributed event-driven Bayesian multi-UAV search: lockstep simulator, "
        "Zenoh transport and agent runtime.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    from uavsearch.cli import commands

    commands.register(sub)
    for name in _PLUGINS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a runtime package that is not installed
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a path the command cannot make, read or write: one line, not a traceback
        if exc.filename is None:
            raise
        print(f"uavsearch {args.command}: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
