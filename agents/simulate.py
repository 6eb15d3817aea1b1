"""Deterministic simulation of the asynchronous runtime (`uavsearch simulate --runtime async`).

The real code on a simulated network and clock, as FoundationDB tests itself: K unchanged `Agent`s
(search loop, intake, beacons, neighbour tracking, DSF forwarding, negotiation, telemetry) and the
unchanged `Monitor` run in one process, on one `VirtualClockLoop`, talking through sessions of a
loop-scheduled `MemoryNetwork` and through the same receiving `Bus` with the same fault shim and
profiles as over Zenoh. Only the `Host` differs (`uavsearch.agents.config.Host`): the virtual clock
instead of `time.monotonic`, in-memory sessions instead of Zenoh, the scene object instead of a file.

Every sleep, timeout, beacon period, sensing and flight duration and shim delay advances simulated
time, never wall time; there is no thread; so one (scene, method, profile, run seed) gives one
bit-identical mission. Mission time runs at speed 1 (one simulated second is one mission second).

`run_seed` seeds everything random of a run that the scene does not: the fault profile's streams.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.sim.scenes import Scene
from uavsearch.transport.faults import Profile, load_profile
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import run_virtual

from .agent import Agent, AgentConfig
from .config import Host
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

    def load_profile(self) -> Profile:
        """The profile with its streams seeded by `run_seed` (its own TOML seed is replaced)."""
        return load_profile(self.profile).model_copy(update={"seed": self.run_seed})


def simulate_mission(run: SimulatedMission) -> dict[str, Any]:
    """Simulate one mission; the monitor's metrics document plus `cpu_s` and `sim_wall_s`."""
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    doc = run_virtual(_mission(run))
    doc["runtime"] = "async"
    doc["run_seed"] = run.run_seed
    doc["sim_wall_s"] = round(time.perf_counter() - t_wall, 4)
    doc["cpu_s"] = round(time.process_time() - t_cpu, 4)
    return doc


async def _mission(run: SimulatedMission) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    net = MemoryNetwork(loop=loop)
    host = Host(
        clock=loop.time,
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
    try:
        doc = await monitor.run()
        codes = await asyncio.gather(*tasks)
    finally:
        for t in tasks:
            t.cancel()
    doc["agent_exit_codes"] = list(codes)
    return doc
