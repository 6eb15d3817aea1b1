"""An outside observer: a raw Zenoh session (no Bus, no shim, no codec) that connects to a mission's
endpoint and counts what it sees per channel and source, from the key expressions alone. It is how
a user checks from another terminal (or host) that agents really talk over Zenoh."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from typing import Any

import zenoh
from uavsearch.transport.keys import parse_data_key


def watch(connect: list[str], seconds: float, *, key: str = "uavsearch/**", until_pose_sources: int = 0) -> dict[str, Any]:
    """Listen for `seconds` (or until `until_pose_sources` pose sources and one DSF message were seen)."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("client"))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("listen/endpoints", json.dumps([]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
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
            if until_pose_sources and len(sources.get("pose", ())) >= until_pose_sources and by_channel["dsf"] > 0:
                done.set()

    t0 = time.monotonic()
    session = zenoh.open(cfg)
    try:
        sub = session.declare_subscriber(key, on_sample)
        done.wait(seconds)
        sub.undeclare()
    finally:
        session.close()
    with lock:
        return {
            "connect": list(connect),
            "key": key,
            "seconds": round(time.monotonic() - t0, 3),
            "samples": samples,
            "by_channel": dict(by_channel),
            "sources": {ch: sorted(s) for ch, s in sorted(sources.items())},
        }
