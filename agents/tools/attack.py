"""An outside attacker: a raw Zenoh session on a mission's router that puts well-formed, forged
messages under real UAVs' key expressions, to check what the mission's defences refuse.

What it forges, each `rate` times per second per target for `seconds`:
- `dsf`: a DSF record "from" UAV `as_uav` claiming a positive at `cell` (a phantom target), sent to
  every other UAV with a plausible epoch and a sequence number far ahead;
- `grant`: a region grant "from" UAV `as_uav` yielding `cell` to every other UAV, never asked for;
- `epoch`: a pose beacon under every UAV's key with an epoch far in the future, which a receiver
  that believed it would then take that UAV's real traffic for stale.
By default the attacker has no mission key (`uavsearch.transport.wire`), so with one every message
is refused as `unauthenticated`; without one, the brains' and the replay guard's own checks must
hold. Given the key and a session with agent k's certificate (`spec`, a compromised agent), it plays
an authenticated but wrong identity: on a `--secure` mission the router's access policy must refuse
every put whose `src` is not k.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

from uavsearch.protocols.messages import DsfMessage, Record, RegionGrant
from uavsearch.transport import keys, wire
from uavsearch.transport.clock import Clock
from uavsearch.transport.session import SessionSpec, open_session
from uavsearch.transport.wire_kinds import PoseBeacon

from .watch import _open_when_reachable

KINDS = ("dsf", "grant", "epoch")
FORGED_SEQ0 = 900_000  # forged records' sequence numbers start here (no real UAV gets that far)


def forged_messages(
    mission: str,
    uavs: int,
    as_uav: int,
    cell: tuple[int, int],
    i: int,
    kinds: tuple[str, ...],
    now: int,
    key: bytes | None = None,
) -> list[tuple[str, bytes]]:
    """The i-th round of forged (key expression, wire bytes) pairs at time of day `now` (ns): the
    records' epoch a second before it (an incarnation newer than the real one), the beacons' far
    ahead of it."""
    plausible = max(0, now - 10**9)
    out: list[tuple[str, bytes]] = []
    for dst in range(uavs):
        if dst == as_uav:
            continue
        if "dsf" in kinds:
            rec = Record(origin=as_uav, seq=FORGED_SEQ0 + i, cell=cell, z=1, pd=0.99, pf=0.03)
            body = DsfMessage(src=as_uav, dst=dst, hop=1, records=(rec,))
            out.append(_put(mission, keys.DSF, as_uav, dst, 10**9 + i, plausible, body, key))
        if "grant" in kinds:
            grant = RegionGrant(src=as_uav, dst=dst, nonce=i, yielded=(cell,), records=())
            out.append(_put(mission, keys.REGION_GRANT, as_uav, dst, 10**9 + i, plausible, grant, key))
    if "epoch" in kinds:
        for src in range(uavs):
            pose = PoseBeacon(src=src, position=(float(cell[0]), float(cell[1])), heading=0.0)
            out.append(_put(mission, keys.POSE, src, None, i, now + 10**15, pose, key))  # ~11 days ahead
    return out


def _put(
    mission: str, channel: str, src: int, dst: int | None, seq: int, epoch: int, body: Any, key: bytes | None
) -> tuple[str, bytes]:
    data = wire.encode_message(
        key=key, mission=mission, channel=channel, src=src, dst=dst, seq=seq, epoch=epoch, body=body
    )
    return keys.data_key(mission, channel, src, dst), data


def attack(
    connect: list[str],
    mission: str,
    *,
    uavs: int = 4,
    seconds: float = 10.0,
    rate: float = 20.0,
    as_uav: int = 1,
    cell: tuple[int, int] = (39, 39),
    kinds: tuple[str, ...] = KINDS,
    stop: threading.Event | None = None,
    key: bytes | None = None,
    spec: SessionSpec | None = None,
) -> dict[str, Any]:
    """Forge for `seconds` (or until `stop` is set); what was put, per channel. `spec`: the session
    to attack from (default: a plain client of `connect`)."""
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"unknown attack {bad[0]!r}; choose from {', '.join(KINDS)}")
    clock = Clock()
    deadline = clock.monotonic() + seconds
    session = _open_when_reachable(connect, deadline, clock) if spec is None else open_session(spec)
    sent: Counter[str] = Counter()
    try:
        i = 0
        while clock.monotonic() < deadline and not (stop is not None and stop.is_set()):
            for expr, data in forged_messages(mission, uavs, as_uav, cell, i, kinds, clock.wall_ns(), key):
                session.put(expr, data)
                sent[expr.split("/")[2]] += 1
            i += 1
            clock.sleep(1.0 / rate)  # the attack's pace, not a synchronisation
    finally:
        session.close()
    return {"sent": dict(sent), "rounds": i, "forged_record_seq0": FORGED_SEQ0, "as_uav": as_uav}
