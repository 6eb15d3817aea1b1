"""An agent's control plane: the monitor's commands, the liveliness tokens of its team and of the
monitor, and the `ready` notice it announces (`uavsearch.agents.agent` runs them as tasks)."""

from __future__ import annotations

import asyncio
import os
import socket
from typing import TYPE_CHECKING, Any

from uavsearch.transport.clock import Stopwatch
from uavsearch.transport.wire_kinds import Control

from . import telemetry as tm
from .config import REAL_HOST, AgentConfig

if TYPE_CHECKING:
    from uavsearch.brain import Brain

    from .agent import Agent

_STARTUP = Stopwatch()  # made at the import of the agent module: the agent's start-up begins about here


async def watch_liveliness(agent: Agent, q: asyncio.Queue[tuple[int, bool]]) -> None:
    """The liveliness tokens of the team and of the monitor, as they come and go."""
    while True:
        uav, alive = await q.get()
        agent.check_gap()  # woken from a freeze: suspend before acting on what it missed
        if uav == tm.MONITOR_ID:
            agent.monitor_alive = alive
        if uav == tm.MONITOR_ID and not alive and agent.report.is_set():
            agent.exit.set()  # the monitor finished before its `exit` reached us
            continue
        if uav == tm.MONITOR_ID and not alive and agent.started.is_set():
            # the monitor may be gone (crashed host, Ctrl-C on it): unless its token comes back
            # within `monitor_grace_s` (this process was frozen, a link blinked), nobody will
            # stop or read us
            agent.watch.monitor_token(False, agent.clock.monotonic())
            continue
        if uav == tm.MONITOR_ID and alive:
            agent.watch.monitor_token(True, agent.clock.monotonic())
            continue
        if uav == agent.cfg.uav or uav >= len(agent.scene.starts):
            continue
        agent.watch.token(uav, alive, agent.clock.monotonic())
        if alive and agent.started.is_set():
            agent.apply(agent.brain.peer_back(uav, agent.clock.mission()))
        elif not alive:
            agent.hood.forget(uav)
            agent.refresh_neighbours()


async def obey_control(agent: Agent, sub: Any) -> None:
    """The monitor's commands (`start`, `stop`, `report`, `exit`)."""
    async for msg in sub:
        agent.check_gap()
        body = msg.body
        if not isinstance(body, Control) or msg.src != tm.MONITOR_ID:
            continue
        if body.dst is not None and body.dst != agent.cfg.uav:
            continue
        if body.command == tm.CMD_START and agent.team_start is not None:
            continue  # this team starts by itself
        if body.command == tm.CMD_START and not agent.started.is_set():
            # a restarted agent joins a running mission: its clock starts at the mission's time
            elapsed = float(body.args.get("mission_t", 0.0)) if agent.restored else 0.0
            agent.clock.start(elapsed, start_lag(body.args, agent.clock.wall(), agent.cfg.max_start_lag_s))
            if agent.restored and agent.bus is not None:
                agent.bus.not_before_t = agent.clock.mission() - agent.cfg.incarnation_margin_s
            agent.started.set()
            agent.tele(tm.EV_STARTED)
        elif body.command == tm.CMD_START:
            agent.tele(tm.EV_STARTED)  # the monitor missed our first answer
        elif body.command == tm.CMD_STOP:
            if not agent.stopping.is_set():  # a team decision it stopped on stays its reason
                agent.stop_reason = str(body.args.get("reason", ""))
            agent.stopping.set()
        elif body.command == tm.CMD_REPORT:
            agent.stopping.set()
            agent.report.set()
        elif body.command == tm.CMD_EXIT:
            # the mission is over: an agent that missed `stop` and `report` (frozen or cut off
            # when they were sent) stops, reports and leaves too, instead of searching for ever
            agent.stopping.set()
            agent.report.set()
            agent.exit.set()


def start_lag(args: dict[str, Any], wall_now: float, max_lag_s: float) -> float:
    """Seconds since the monitor started the mission (the `start` carries its time of day), so that
    every agent's mission clock reads the same: on a loaded host an agent may take the command
    seconds after another, which at --speed 20 would skew its clock by a minute of mission time and
    put its telemetry out of order with the team's. 0 when the clocks cannot be compared (no time
    sent, or a lag that is negative or over `max_lag_s`)."""
    sent = args.get("wall")
    if not isinstance(sent, (int, float)):
        return 0.0
    lag = wall_now - float(sent)
    return lag if 0.0 <= lag <= max_lag_s else 0.0


def ready_data(agent: Agent) -> dict[str, Any]:
    """The `ready` notice of this agent (a simulated one names its simulated process)."""
    ready = ready_notice(
        agent.brain, agent.cfg, agent.profile.name, agent.restored, real=agent.host is REAL_HOST
    )
    if agent.host.pid is not None:  # a simulated process: one OS process runs them all, and its
        ready.update(pid=agent.host.pid, host="simulated", netns=None)  # run is the same anywhere
    return ready


def ready_notice(brain: Brain, cfg: AgentConfig, profile: str, restored: int, real: bool) -> dict[str, Any]:
    """The `ready` telemetry's data: who and where this agent is (`real`: a process of its own)."""
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "position": list(brain.position),
        "heading": brain.heading,
        "method": cfg.method,
        "profile": profile,
        "netns": _netns_id(),
        "restored": restored,
        # wall seconds from the start of the process (None on a simulated clock)
        "startup_s": round(_STARTUP.wall_s(), 3) if real else None,
        "region": tm.region_to_hex(brain.region),
    }


def _netns_id() -> int | None:
    """The inode of this process's network namespace (distinct per virtual host of the test bed)."""
    try:
        return os.stat("/proc/self/ns/net").st_ino
    except OSError:
        return None
