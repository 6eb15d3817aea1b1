"""The outsider of a simulated mission: a session of its own on the mission's network, with no
mission key, that forges messages under real UAVs' keys (`uavsearch.agents.tools.attack`) and, with
the kind "replay", puts real envelopes it overheard again, verbatim, a while later.

It answers every `attack_every`-th pose beacon it overhears with one round of forgeries stamped with
the simulation's time of day, and every `attack_every`-th brain message it overhears with the replay
of one it heard `REPLAY_LAG` brain messages before. Driven by the traffic, it adds no timer to the
simulated schedule, so an attack that changes nothing leaves the mission bit-identical.
"""

from __future__ import annotations

import asyncio
from collections import deque
from typing import TYPE_CHECKING, Any

from uavsearch.transport import keys
from uavsearch.transport.clock import Clock
from uavsearch.transport.memory import MemoryNetwork

from .tools.attack import KINDS, forged_messages

if TYPE_CHECKING:
    from .simulate import SimulatedMission

ATTACKS = (*KINDS, "replay")
REPLAY_LAG = 8  # a replayed envelope is the one overheard this many brain messages before
BRAIN_CHANNELS = (keys.DSF, keys.REGION_REQUEST, keys.REGION_GRANT, keys.SUCCESSION)


async def outsider(net: MemoryNetwork, run: SimulatedMission, sent: dict[str, int], clock: Clock) -> None:
    """Run the outsider until cancelled with the mission (see the module docstring)."""
    bad = sorted(set(run.attack) - set(ATTACKS))
    if bad:
        raise ValueError(f"attack {bad[0]!r}: choose from {', '.join(ATTACKS)}")
    session = net.session()
    m, n = run.scene.grid_size
    forgeries = tuple(k for k in run.attack if k in KINDS)
    heard = [0, 0]  # pose beacons, brain messages
    echoes: set[bytes] = set()  # what it put itself comes back on the same keys
    captured: deque[tuple[str, bytes]] = deque(maxlen=REPLAY_LAG)

    def put(expr: str, data: bytes) -> None:
        session.put(expr, data)
        echoes.add(data)
        channel = expr.split("/")[2]
        sent[channel] = sent.get(channel, 0) + 1

    def on_pose(sample: Any) -> None:
        data = sample.payload.to_bytes()
        if data in echoes:
            echoes.discard(data)
            return
        heard[0] += 1
        if not forgeries or heard[0] % run.attack_every:
            return
        i = heard[0] // run.attack_every
        for expr, raw in forged_messages(
            "sim", len(run.scene.starts), 1, (m - 1, n - 1), i, forgeries, clock.wall_ns()
        ):
            put(expr, raw)

    def on_brain(sample: Any) -> None:
        data = sample.payload.to_bytes()
        if data in echoes:
            echoes.discard(data)
            return
        heard[1] += 1
        if len(captured) == REPLAY_LAG and heard[1] % run.attack_every == 0:
            expr, raw = captured[0]
            put(expr, raw)
            sent["replayed"] = sent.get("replayed", 0) + 1
        captured.append((str(sample.key_expr), data))

    subs = [session.declare_subscriber(keys.broadcast_selector("sim", keys.POSE), on_pose)]
    if "replay" in run.attack:
        subs += [session.declare_subscriber(f"uavsearch/sim/{ch}/**", on_brain) for ch in BRAIN_CHANNELS]
    try:
        await asyncio.Event().wait()  # until cancelled with the mission
    finally:
        for s in subs:
            s.undeclare()
