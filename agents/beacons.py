"""An agent's pose beacons: its position, heading and speed, from which its peers dead-reckon it
(`uavsearch.agents.neighbourhood`).

A beacon goes when a flight starts or ends (`Agent.motion_changed`), so between two beacons a UAV
either hovers or flies a straight line at v_max, and its peers' dead reckoning is exact. The
periodic beacon (every `beacon_s`: the mission's `beacon_period_s`, stretched for big teams) is the
keep-alive, and what a peer that lost a beacon catches up from; a tick within half a period of
another beacon sends none, so the peers hear a UAV at least every 1.5 periods. Each tick refreshes
the agent's own neighbour set.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING

from uavsearch.transport import keys
from uavsearch.transport.wire_kinds import PoseBeacon

if TYPE_CHECKING:
    from .agent import Agent


def send_pose(agent: Agent) -> bool:
    """A pose beacon now (speed v_max in flight, else 0); False once the Bus is closed."""
    bus = agent.bus
    if bus is None or bus.closed:
        return False
    f = agent.search.flight
    heading = f.heading if f else agent.brain.heading
    speed = agent.params.v_max if f else 0.0
    try:
        bus.send(keys.POSE, PoseBeacon.outgoing(agent.position(), heading % (2 * math.pi), speed))
    except ConnectionError:
        return False
    agent.pose_sent = agent.clock.monotonic()
    return True


async def beacon_loop(agent: Agent) -> None:
    """The periodic beacons and neighbour refreshes, until the Bus closes."""
    bus = agent.bus
    assert bus is not None
    while True:
        agent.check_monitor()
        if agent.clock.monotonic() - agent.pose_sent >= agent.beacon_s / 2:
            if not send_pose(agent):
                return
        elif bus.closed:
            return
        agent.refresh_neighbours()  # expire the unheard, take up the neighbours' newer positions
        await asyncio.sleep(agent.beacon_s)
