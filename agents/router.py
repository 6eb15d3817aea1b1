"""A Zenoh router in a Python process (`mode: router`) for the launcher and for multi-host runs that
have no zenohd: it listens on explicit endpoints only and routes until SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from uavsearch.transport.session import SessionSpec, close_session, locators, open_session

from . import common as C


def run_router(
    listen: tuple[str, ...], connect: tuple[str, ...] = (), config_file: Path | None = None, *, quiet: bool = False
) -> int:
    C.die_with_parent()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(SessionSpec(mode="router", listen=listen, connect=connect, config_file=config_file))
    try:
        if not quiet:
            print(f"router listening on {', '.join(locators(session)) or ', '.join(listen)}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        close_session(session)
    return 0
