"""A Zenoh router hosted in a Python process (`uavsearch router`), stopped cleanly by signals."""

from __future__ import annotations

import asyncio
import sys

import structlog

from uavsearch.transport.process import run
from uavsearch.transport.session import SessionSpec, close_session, open_session

log = structlog.get_logger("uavsearch.transport")


async def serve_router(spec: SessionSpec, duration: float | None = None, *, quiet: bool = False) -> None:
    """Open a router session and keep it until cancelled (or `duration` seconds)."""
    if spec.mode != "router":
        spec = spec.model_copy(update={"mode": "router"})
    session = open_session(spec)
    try:
        zid = str(session.zid())
        log.info("router_started", zid=zid, listen=list(spec.listen or ()))
        if not quiet:
            print(
                f"router {zid} listening on {', '.join(spec.listen or ('(config file)',))}",
                flush=True,
            )
        if duration is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(duration)
    finally:
        close_session(session)
        log.info("router_stopped")


def run_router(spec: SessionSpec, duration: float | None = None, *, quiet: bool = False) -> int:
    """Route until SIGINT/SIGTERM (or `duration` seconds); the launcher's router and `uavsearch router`."""
    try:
        run(lambda: serve_router(spec, duration, quiet=quiet))
    except asyncio.CancelledError:  # SIGINT / SIGTERM
        if not quiet:
            print("router stopped", file=sys.stderr)
    return 0
