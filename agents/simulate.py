"""Deterministic simulation of the asynchronous runtime (`uavsearch simulate --runtime async`).

The real code on a simulated network and clock, as FoundationDB tests itself: K unchanged `Agent`s
(search loop, intake, beacons, neighbour tracking, DSF forwarding, negotiation, telemetry) and the
unchanged `Monitor` run in one process, on one `VirtualClockLoop`, talking through sessions of a
loop-scheduled `MemoryNetwork` and through the same receiving `Bus` with the same fault shim and
profiles as over Zenoh. Only the `Host` differs (`uavsearch.agents.config.Host`): the virtual clock
instead of the real one, in-memory sessions instead of Zenoh, the scene object instead of a file.

Every sleep, timeout, beacon period, sensing and flight duration and shim delay advances simulated
time, never wall time; there is no thread; so one (scene, method, profile, run seed) gives one
bit-identical mission. Mission time runs at speed 1 (one simulated second is one mission second).

`run_seed` seeds everything random of a run that the scene does not: the fault profile's streams.
`attack` adds an outsider on the same network forging messages under real UAVs' keys
(`uavsearch.agents.tools.attack`); with a `mission_key` the agents tag and check every message, the
outsider has no key, and the attacked mission must equal the unattacked one.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.sim.scenes import Scene
from uavsearch.transport.clock import Clock, Stopwatch, virtual_clock
from uavsearch.transport.faults import Profile, load_profile
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import run_virtual

from .agent import Agent
from .config import AgentConfig, Host
from .monitor import Monitor, MonitorConfig

SIM_SCENE = Path("<simulated>")  # agents and monitor get the scene object, not a file


@dataclass(frozen=True)
class SimulatedMission:
    """One asynchronous mission to simulate; everything that decides its outcome."""

    scene: Scene
    method: str = "proposed"
    profile: str = "ideal"  # a shipped profile's name or a TOML path
    run_seed: int = 0
    params: dict[str, Any] = field(default_factory=dict)  # SearchParams overrides
    mission_timeout_s: float = 3000.0  # simulated seconds from the start to the stop command
    flight_time_scale: float = 1.0  # ablation: 0 = instant flights, as in the lockstep cycle
    mission_key: str | None = None  # hex; None: messages are not tagged
    attack: tuple[str, ...] = ()  # forgeries of `uavsearch.agents.tools.attack.KINDS`, none by default
    attack_every: int = 2  # one round of forgeries per this many pose beacons overheard

    def load_profile(self) -> Profile:
        """The profile with its streams seeded by `run_seed` (its own TOML seed is replaced)."""
        return load_profile(self.profile).model_copy(update={"seed": self.run_seed})


def simulate_mission(run: SimulatedMission) -> dict[str, Any]:
    """Simulate one mission; the monitor's metrics document plus `cpu_s` and `sim_wall_s`."""
    watch = Stopwatch()
    doc = run_virtual(_mission(run))
    doc["runtime"] = "async"
    doc["run_seed"] = run.run_seed
    doc["sim_wall_s"] = round(watch.wall_s(), 4)
    doc["cpu_s"] = round(watch.cpu_s(), 4)
    return doc


async def _mission(run: SimulatedMission) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    net = MemoryNetwork(loop=loop)
    host = Host(
        clock=virtual_clock(loop),
        open_session=net.session,
        scene=run.scene,
        epoch=1,
        profile=run.load_profile(),
    )
    common: dict[str, Any] = dict(
        scene=SIM_SCENE,
        mission="sim",
        method=run.method,
        profile=run.profile,
        speed=1.0,
        params_json=json.dumps(run.params) if run.params else None,
        mission_key=run.mission_key,
    )
    k = len(run.scene.starts)
    monitor = Monitor(
        MonitorConfig(
            agents=k, figures=False, progress=False, mission_timeout_s=run.mission_timeout_s, **common
        ),
        host,
    )
    agents = [
        Agent(AgentConfig(uav=u, warm_up=False, flight_time_scale=run.flight_time_scale, **common), host)
        for u in range(k)
    ]
    tasks = [asyncio.create_task(a.run(), name=f"agent {u}") for u, a in enumerate(agents)]
    sent: dict[str, int] = {}
    forger = asyncio.create_task(_forge(net, run, sent, host.clock)) if run.attack else None
    try:
        doc = await monitor.run()
        codes = await asyncio.gather(*tasks)
    finally:
        for t in [*tasks, *([forger] if forger else [])]:
            t.cancel()
    doc["agent_exit_codes"] = list(codes)
    if run.attack:
        doc["attack"] = {"kinds": list(run.attack), "sent": sent}
    return doc


async def _forge(net: MemoryNetwork, run: SimulatedMission, sent: dict[str, int], clock: Clock) -> None:
    """The outsider: a session of its own that answers every `run.attack_every`-th pose beacon it
    overhears with one round of `run.attack` forgeries, stamped with the simulation's time of day.
    Driven by the traffic, it adds no timer to the simulated schedule, so an attack that changes
    nothing leaves the mission bit-identical."""
    from uavsearch.transport import keys

    from .tools.attack import forged_messages

    session = net.session()
    m, n = run.scene.grid_size
    heard = [0]
    echoes: set[bytes] = set()  # its own forged beacons come back on the same channel

    def overheard(sample: Any) -> None:
        data = sample.payload.to_bytes()
        if data in echoes:
            echoes.discard(data)
            return
        heard[0] += 1
        if heard[0] % run.attack_every:
            return
        i = heard[0] // run.attack_every
        rounds = forged_messages(
            "sim", len(run.scene.starts), 1, (m - 1, n - 1), i, run.attack, clock.wall_ns()
        )
        for expr, data in rounds:
            session.put(expr, data)
            channel = expr.split("/")[2]
            if channel == keys.POSE:
                echoes.add(data)
            sent[channel] = sent.get(channel, 0) + 1

    sub = session.declare_subscriber(keys.broadcast_selector("sim", keys.POSE), overheard)
    try:
        await asyncio.Event().wait()  # until cancelled with the mission
    finally:
        sub.undeclare()
