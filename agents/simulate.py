"""Deterministic simulation of the asynchronous runtime (`uavsearch simulate --runtime async`).

The real code on a simulated network and clock, as FoundationDB tests itself: K unchanged `Agent`s
(search loop, intake, beacons, neighbour tracking, DSF forwarding, negotiation, telemetry, crash
journal) and the unchanged `Monitor` run in one process, on one `VirtualClockLoop`, talking through
sessions of a loop-scheduled `MemoryNetwork` and through the same receiving `Bus` with the same
fault shim and profiles as over Zenoh. Only the `Host` differs (`uavsearch.agents.config.Host`):
the virtual clock instead of the real one, in-memory sessions instead of Zenoh, the scene object
instead of a file.

Every sleep, timeout, beacon period, sensing and flight duration and shim delay advances simulated
time, never wall time; there is no thread; so one (scene, method, profile, run seed, faults) gives
one bit-identical mission. Mission time runs at speed 1 (one simulated second is one mission second).

`run_seed` seeds everything random of a run that the scene does not: the fault profile's streams.
`faults` are process faults (`uavsearch.agents.process_faults`: kill, kill and restart from the
journal, freeze past or under the session lease, a step of the time of day), done to the agents'
simulated processes by `uavsearch.agents.processes`. `heal_s` ends every network fault at that
mission time (the profile's `heal_s`) and stops the mission then, and `hold_s` keeps the team
draining that long after the heal before the final reports: the phases of a campaign
(`uavsearch swarm`). `attack` adds an outsider on the same network forging messages under real UAVs'
keys (`uavsearch.agents.tools.attack`), and with `replay` re-sending real envelopes it overheard;
with a `mission_key` the agents tag and check every message, the outsider has no key, and the
attacked mission must equal the unattacked one.
"""

from __future__ import annotations

import asyncio
import gc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.sim.scenes import Scene
from uavsearch.transport.clock import Stopwatch
from uavsearch.transport.faults import Profile, load_profile
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import run_virtual

from .process_faults import ProcessFault, check_schedule
from .processes import Observer, Team


@dataclass(frozen=True)
class SimulatedMission:
    """One asynchronous mission to simulate; everything that decides its outcome."""

    scene: Scene
    method: str = "proposed"
    profile: str = "ideal"  # a shipped profile's name or a TOML path (ignored with `profile_model`)
    run_seed: int = 0
    params: dict[str, Any] = field(default_factory=dict)  # SearchParams overrides
    mission_timeout_s: float = 3000.0  # simulated seconds from the start to the stop command
    flight_time_scale: float = 1.0  # ablation: 0 = instant flights, as in the lockstep cycle
    mission_key: str | None = None  # hex; None: messages are not tagged
    attack: tuple[str, ...] = ()  # forgeries of `uavsearch.agents.tools.attack.KINDS`, and "replay"
    attack_every: int = 2  # one round of forgeries per this many pose beacons overheard
    profile_model: Profile | None = None  # a profile object (a campaign's drawn one) instead of a name
    faults: tuple[ProcessFault, ...] = ()  # process faults, in mission seconds
    heal_s: float | None = None  # the network heals and the mission stops at this mission time
    hold_s: float = 0.0  # mission seconds after the heal before the final reports
    record: Path | None = None  # a Rerun recording of what the simulated monitor saw (uavsearch view)

    def __post_init__(self) -> None:
        check_schedule(self.faults, len(self.scene.starts))
        for f in self.faults:
            if self.heal_s is not None and f.end_s > self.heal_s:
                raise ValueError(f"process fault {f.text()!r} lasts past the heal at {self.heal_s:g} s")

    def load_profile(self) -> Profile:
        """The profile with its streams seeded by `run_seed` (its own TOML seed is replaced), healed
        at `heal_s`."""
        base = self.profile_model if self.profile_model is not None else load_profile(self.profile)
        update: dict[str, Any] = {"seed": self.run_seed}
        if self.heal_s is not None:
            update["heal_s"] = self.heal_s
        return base.model_copy(update=update)


_heap_frozen = False


def freeze_heap_once() -> None:
    """Before this process's first simulated mission: collect, then move every object alive into
    the permanent generation (`gc.freeze`), once.

    What is alive then is the process's set-up: the imported modules (numba's, pydantic's, Zenoh's,
    numpy's), compiled kernels, caches. A mission allocates many short-lived containers, and
    without this every full collection they trigger walks that whole heap again: about one per
    three panel A missions, the largest single cost after the messages themselves (measured in
    docs/benchmarks.md). Frozen objects are never collected; they live as long as the process
    anyway. Nothing a mission does depends on when collections run: results are the same."""
    global _heap_frozen
    if not _heap_frozen:
        _heap_frozen = True
        gc.collect()
        gc.freeze()


def simulate_mission(run: SimulatedMission, observer: Observer | None = None) -> dict[str, Any]:
    """Simulate one mission; the monitor's metrics document plus `cpu_s` and `sim_wall_s`. An
    `observer` (a campaign's checkers, `uavsearch.agents.swarm.checks`) is told of every step."""
    freeze_heap_once()
    watch = Stopwatch()
    doc = run_virtual(_mission(run, observer), processes=bool(run.faults))
    doc["runtime"] = "async"
    doc["run_seed"] = run.run_seed
    doc["sim_wall_s"] = round(watch.wall_s(), 4)
    doc["cpu_s"] = round(watch.cpu_s(), 4)
    return doc


async def _mission(run: SimulatedMission, observer: Observer | None) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    net = MemoryNetwork(loop=loop, processes=bool(run.faults))
    team = Team(run, loop, net, observer)
    doc = await team.fly()
    if run.attack:
        doc["attack"] = {"kinds": list(run.attack), "sent": team.forged}
    if run.faults:
        doc["process_faults"] = [f.text() for f in run.faults]
    return doc
