"""The network options of every command that opens a Zenoh session, and the `SessionSpec` they make.

After zenoh-python's examples/common/common.py (`add_config_arguments` / `get_config_from_args`):
`add_network_arguments(parser, ...)` adds one option group (`--mode`, `--listen`, `--connect`,
`--config`/`--zenoh-config`, and for routers `--multicast`, `--allow-any-interface`), with the
command's defaults; `session_spec_from_args(args)` turns the parsed options into a
`uavsearch.transport.session.SessionSpec`, whose `build_config` applies the precedence and safety
rules (config file first, then the options; explicit listeners; multicast scouting off).

Rules shared by every command: an option given overrides the config file; an option left out
takes the command's default, except that with `file_endpoints` and a config file the file's
endpoints stand; a client listens nowhere.

This module does not import zenoh (`session` does, when a spec is built), so that registering the
commands keeps `uavsearch --help` fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import ValidationError

if TYPE_CHECKING:
    from uavsearch.transport.session import SessionSpec

DEFAULT_LISTEN = "tcp/127.0.0.1:0"  # session.DEFAULT_LISTEN, which is not imported here (zenoh)

Mode = Literal["peer", "client", "router"]

_MODE_HELP = {
    "peer": "listens and connects explicitly",
    "client": "connects only, e.g. behind a router on another host",
    "router": "routes for its clients and peers",
}


@dataclass(frozen=True)
class NetworkDefaults:
    """What `session_spec_from_args` uses for the options a command left out (or does not offer)."""

    mode: Mode = "peer"
    listen: tuple[str, ...] | None = (DEFAULT_LISTEN,)
    connect: tuple[str, ...] | None = ()
    file_endpoints: bool = False


def add_network_arguments(
    parser: argparse.ArgumentParser,
    *,
    modes: Sequence[Mode] = ("peer", "client"),
    listen: Sequence[str] | None = (DEFAULT_LISTEN,),
    connect: Sequence[str] | None = (),
    config: bool = True,
    router: bool = False,
    file_endpoints: bool = False,
    title: str = "network",
) -> argparse._ArgumentGroup:
    """Add the network option group to `parser` and return it (a command may add its own to it).

    - `modes`: the session modes offered, the first the default (`--mode` only with two or more);
    - `listen`: the default listen endpoints; None: no `--listen` option (then the config file's
      endpoints, else tcp/127.0.0.1:0; a client listens nowhere in any case);
    - `connect`: the default connect endpoints; None: the config file's, else none;
    - `config`: offer `--config` (alias `--zenoh-config`);
    - `router`: offer `--multicast` and `--allow-any-interface`;
    - `file_endpoints`: with a config file, the endpoints left out are the file's, not the defaults.
    """
    defaults = NetworkDefaults(
        mode=modes[0],
        listen=tuple(listen) if listen is not None else None,
        connect=tuple(connect) if connect is not None else None,
        file_endpoints=file_endpoints and config,
    )
    parser.set_defaults(network_defaults=defaults)
    g = parser.add_argument_group(title)
    if len(modes) > 1:
        g.add_argument(
            "--mode",
            choices=tuple(modes),
            default=modes[0],
            help=" or ".join(
                f"{m} ({'default; ' if i == 0 else ''}{_MODE_HELP[m]})" for i, m in enumerate(modes)
            ),
        )
    _add_endpoint_options(g, defaults, in_peer_mode="client" in modes, router=router)
    if config:
        g.add_argument(
            "--config",
            "--zenoh-config",
            dest="zenoh_config",
            type=Path,
            metavar="FILE",
            help="json5 Zenoh config loaded first (TLS, ACL; see deploy/zenoh/); these options override it",
        )
    if router:
        g.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
        g.add_argument(
            "--allow-any-interface",
            action="store_true",
            help="allow listening on [::] / 0.0.0.0 (refused by default)",
        )
    return g


def _add_endpoint_options(
    g: argparse._ArgumentGroup, d: NetworkDefaults, *, in_peer_mode: bool, router: bool
) -> None:
    """`--listen` (unless `d.listen` is None) and `--connect`, their help naming the defaults."""
    from_file = "; with --config, the file's" if d.file_endpoints else ""
    if d.listen is not None:
        g.add_argument(
            "--listen",
            action="append",
            metavar="ENDPOINT",
            help=f"endpoint to listen on{' in peer mode' if in_peer_mode else ''} (repeatable; "
            f"default {', '.join(d.listen)}{from_file}; never tcp/[::]:0"
            f"{' unless --allow-any-interface' if router else ''})",
        )
    connect = ", ".join(d.connect or ()) or "none"
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default {connect}{from_file})",
    )


def session_spec_from_args(args: argparse.Namespace, **overrides: Any) -> SessionSpec:
    """The `SessionSpec` of the options `add_network_arguments` added; `overrides` are SessionSpec
    fields set last. Raises `SessionError` naming a bad endpoint."""
    from uavsearch.transport.session import SessionError, SessionSpec

    d: NetworkDefaults = getattr(args, "network_defaults", None) or NetworkDefaults()
    mode = getattr(args, "mode", None) or d.mode
    config_file = getattr(args, "zenoh_config", None)
    keep_file = d.file_endpoints and config_file is not None
    listen = _endpoints(getattr(args, "listen", None), None if keep_file else d.listen)
    connect = _endpoints(getattr(args, "connect", None), None if keep_file else d.connect)
    fields: dict[str, Any] = {
        "mode": mode,
        "listen": () if mode == "client" else listen,
        "connect": connect,
        "config_file": config_file,
        "multicast_scouting": bool(getattr(args, "multicast", False)),
        "allow_any_interface": bool(getattr(args, "allow_any_interface", False)),
    }
    fields.update(overrides)
    try:
        return SessionSpec(**fields)
    except ValidationError as exc:
        raise SessionError(
            "; ".join(str(e["msg"]).removeprefix("Value error, ") for e in exc.errors())
        ) from None


def _endpoints(given: Sequence[str] | None, default: tuple[str, ...] | None) -> tuple[str, ...] | None:
    return tuple(given) if given else default
