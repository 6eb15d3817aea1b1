"""Starting the view server for a person, and keeping it up after the mission (`mission --view`,
`uavsearch view`)."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any

from uavsearch.transport.clock import Clock

from .adapter import ViewServer, ViewUnavailable

_CLOCK = Clock()  # real time: a person watches


def start_view(command: str) -> ViewServer | None:
    """The loopback view server with its URL printed, or None (the reason printed: exit 2)."""
    try:
        server = ViewServer()
    except ViewUnavailable as exc:
        print(f"uavsearch {command}: {exc}", file=sys.stderr)
        return None
    print(f"view: open {server.url}", file=sys.stderr, flush=True)
    return server


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def keep_up(server: ViewServer, seconds: float | None) -> bool:
    """Serve for `seconds` more (None: until Ctrl-C or SIGTERM), then stop the server; False if it
    was interrupted."""
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, _interrupt) if main else None
    try:
        if seconds is None:
            print(f"view: still at {server.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        deadline = None if seconds is None else _CLOCK.monotonic() + seconds
        while server.proc.poll() is None and (deadline is None or _CLOCK.monotonic() < deadline):
            _CLOCK.sleep(0.5 if deadline is None else min(0.5, max(0.0, deadline - _CLOCK.monotonic())))
        return True
    except KeyboardInterrupt:
        return False
    finally:
        if main:
            signal.signal(signal.SIGTERM, old)
        server.stop()
