"""An outside observer: a raw Zenoh session (no Bus, no shim, no codec) that connects to a mission's
endpoint and counts what it sees per channel and source, from the key expressions alone. It is how
a user checks from another terminal (or host) that agents really talk over Zenoh."""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

import zenoh

from uavsearch.transport.clock import Clock
from uavsearch.transport.keys import parse_data_key
from uavsearch.transport.session import SessionSpec, close_session, open_session


class WatchError(RuntimeError):
    """No mission endpoint could be reached within the watch time."""


def _open_when_reachable(connect: list[str], deadline: float, clock: Clock | None = None) -> zenoh.Session:
    """A client session to `connect`, retried until `deadline` of `clock`'s monotonic time (default:
    the real clock; the mission may not be up yet)."""
    clock = Clock() if clock is None else clock
    spec = SessionSpec(mode="client", listen=(), connect=tuple(connect))
    delay = 0.05
    while True:
        try:
            return open_session(spec)
        except zenoh.ZError as exc:
            if clock.monotonic() + delay > deadline:
                raise WatchError(
                    f"no Zenoh router or peer answered at {', '.join(connect)} "
                    f"(is a mission running there?): {str(exc).split(' at ')[0]}"
                ) from None
            clock.sleep(delay)  # a back-off between connection attempts, not a synchronisation
            delay = min(0.5, delay * 2)


def watch(
    connect: list[str], seconds: float, *, key: str = "uavsearch/**", until_pose_sources: int = 0
) -> dict[str, Any]:
    """Listen for `seconds` (or until `until_pose_sources` pose sources and one DSF message were seen)."""
    lock = threading.Lock()
    by_channel: Counter[str] = Counter()
    sources: dict[str, set[int]] = {}
    samples = 0
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        nonlocal samples
        parts = parse_data_key(str(sample.key_expr))
        with lock:
            samples += 1
            if parts is None:
                return
            by_channel[parts.channel] += 1
            sources.setdefault(parts.channel, set()).add(parts.src)
            if (
                until_pose_sources
                and len(sources.get("pose", ())) >= until_pose_sources
                and by_channel["dsf"] > 0
            ):
                done.set()

    clock = Clock()
    t0 = clock.monotonic()
    session = _open_when_reachable(list(connect), t0 + seconds, clock)
    try:
        sub = session.declare_subscriber(key, on_sample)
        done.wait(max(0.0, seconds - (clock.monotonic() - t0)))
        sub.undeclare()
    finally:
        close_session(session)
    with lock:
        return {
            "connect": list(connect),
            "key": key,
            "seconds": round(clock.monotonic() - t0, 3),
            "samples": samples,
            "by_channel": dict(by_channel),
            "sources": {ch: sorted(s) for ch, s in sorted(sources.items())},
        }
