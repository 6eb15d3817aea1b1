"""An agent's pose beacons: its position, heading and speed, from which its peers dead-reckon it
(`uavsearch.agents.neighbourhood`), and the tick that refreshes its own neighbour set.

A beacon goes when a flight starts or ends (`Agent.motion_changed`: the search's arrivals, and a
landing at `stop`), so between two beacons a UAV hovers or flies a straight line at v_max, and its
peers' dead reckoning is exact. The tick (every `neighbour_refresh_s` mission s) refreshes the
neighbour set, looks for the monitor, and sends the keep-alive beacon when the next tick would
leave more than `beacon_period_s` since the last one, so the peers hear a UAV at least every
`beacon_s + tick_s / 2` (1.25 s by default). No beacon goes less than `beacon_gap` wall s after
the one before ((K - 1) / `beacon_budget_per_s`): no agent receives more than
`beacon_budget_per_s` beacons a wall second, whatever the team size.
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
    """A pose beacon now (speed v_max in flight, else 0; a deferred one is then not needed); False
    once the Bus is closed."""
    if agent.pose_pending is not None:
        agent.pose_pending.cancel()
        agent.pose_pending = None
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


def motion_beacon(agent: Agent) -> None:
    """A flight started or ended: a beacon now, or, when one went less than `beacon_gap` ago (an
    arrival and the next flight's start at one instant), one beacon as soon as the gap allows,
    with the motion as it is then."""
    if not agent.started.is_set():
        return
    wait = agent.beacon_gap - (agent.clock.monotonic() - agent.pose_sent)
    if wait <= 0:
        send_pose(agent)
    elif agent.pose_pending is None:
        agent.pose_pending = asyncio.get_running_loop().call_later(wait, _deferred, agent)


def _deferred(agent: Agent) -> None:
    agent.pose_pending = None
    send_pose(agent)


async def beacon_loop(agent: Agent) -> None:
    """The ticks (see the module docstring), until the Bus closes."""
    bus = agent.bus
    assert bus is not None
    tick, due = agent.tick_s, agent.beacon_s - agent.tick_s / 2
    while True:
        agent.check_monitor()
        since = agent.clock.monotonic() - agent.pose_sent
        if since >= due and since >= agent.beacon_gap:
            if not send_pose(agent):
                return
        elif bus.closed:
            return
        agent.refresh_neighbours()  # expire the unheard, take up the neighbours' newer positions
        await asyncio.sleep(tick)
